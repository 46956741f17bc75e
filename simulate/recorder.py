"""A logger that records a simulated run the way a real robot's does.

From the 1 kHz simulation it keeps samples at a nominal rate, starting late and stopping early
by random amounts, loses single samples and bursts of them, jitters header.stamp around the
true sample time, writes each message at a log time a little after its stamp, adds sensor
noise, and applies the scenario's sensor faults (encoder bias and noise, effort gain). The
ground truth moves onto the stamp clock here (all `_ns` values are header.stamp time).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from trajcheck.core.robot import JOINT_NAMES, ROBOT_NAME
from trajcheck.simulate.errors import RecordingError
from trajcheck.simulate.run import RunResult
from trajcheck.simulate.scenario import RecordingOptions
from trajcheck.simulate.sensors import Sensors, add_noise, imu_readings, interval_mean
from trajcheck.simulate.world import DT

__all__ = ["TRUTH_SCHEMA", "RecordedRun", "record"]

TRUTH_SCHEMA = "trajcheck.truth/1"


@dataclass
class RecordedRun:
    """The messages a logger wrote for one run, M samples, JOINT_NAMES column order.

    stamp_ns: (M,) int64 header.stamp; log_ns: (M,) int64 the bag's log time (>= stamp);
    position (M, J) rad, velocity (M, J) rad/s, effort (M, J) N m as reported; order: (M, J)
    int, the joint order of each message (indices into JOINT_NAMES); base_pos (M, 3) m,
    base_quat (M, 4) xyzw, base_lin_vel (M, 3) m/s, base_ang_vel (M, 3) rad/s in the world;
    truth: the ground-truth dict (schema trajcheck.truth/1); name: a file-name stem;
    sensors: the foot force/torque and IMU readings at the same M samples (noise and bias
    added), None when the run has none or the recording leaves them out.
    """

    name: str
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    order: np.ndarray
    base_pos: np.ndarray
    base_quat: np.ndarray
    base_lin_vel: np.ndarray
    base_ang_vel: np.ndarray
    truth: dict[str, Any]
    sensors: Sensors | None = None

    def truth_json(self) -> str:
        """The ground truth as compact, key-sorted JSON (the same bytes every time)."""
        return json.dumps(self.truth, sort_keys=True, separators=(",", ":"))


def _kept(n: int, opts: RecordingOptions, rng: np.random.Generator) -> np.ndarray:
    """(n,) bool: which nominal samples survive single losses and bursts."""
    keep = rng.random(n) >= opts.drop_prob
    starts = np.flatnonzero(rng.random(n) < opts.burst_prob)
    if len(starts) and opts.burst_mean >= 1:
        lengths = rng.geometric(1.0 / opts.burst_mean, len(starts))
        for s, length in zip(starts, lengths, strict=True):
            keep[s : s + length] = False
    return keep


def _ns(seconds: float | None, start_ns: int) -> int | None:
    return None if seconds is None else start_ns + round(seconds * 1e9)


def _sample_times(
    run: RunResult, opts: RecordingOptions, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(idx (M,) simulation steps kept, nominal (M,) s their nominal sample times)."""
    T = len(run.t)
    duration = run.t[-1]
    if opts.start_offset_max_s + opts.truncate_max_s >= duration:
        raise RecordingError(
            f"run of {duration:.2f} s is too short for start offset up to "
            f"{opts.start_offset_max_s:.2f} s plus truncation up to {opts.truncate_max_s:.2f} s"
        )
    start = rng.uniform(0.0, opts.start_offset_max_s)
    stop = duration - rng.uniform(0.0, opts.truncate_max_s)
    nominal = start + np.arange(int((stop - start) * opts.rate_hz) + 1) / opts.rate_hz
    idx = np.clip(np.round(nominal / DT).astype(np.int64), 0, T - 1)
    keep = _kept(len(idx), opts, rng)
    if not keep.any():
        raise RecordingError("every sample was dropped: lower drop_prob or burst_prob")
    return idx[keep], nominal[keep]


def _clocks(
    nominal: np.ndarray, opts: RecordingOptions, rng: np.random.Generator
) -> tuple[int, np.ndarray, np.ndarray]:
    """(sim_start_ns, stamp (M,) int64 ns, log (M,) int64 ns) for nominal times (M,) s."""
    M = len(nominal)
    sim_start_ns = int(opts.epoch_ns) + int(rng.integers(0, 1_000_000_000_000))
    # Offsets in float, the epoch in int64: 1.7e18 ns in float64 would lose 256 ns.
    offset_ns = np.round((nominal + rng.normal(0.0, opts.jitter_s, M)) * 1e9).astype(np.int64)
    stamp = np.int64(sim_start_ns) + offset_ns
    stamp = np.maximum(stamp, np.maximum.accumulate(stamp))  # a clock that never runs back
    stamp[1:] = np.maximum(stamp[1:], stamp[:-1] + 1)
    delay = opts.log_delay_s + np.abs(rng.normal(0.0, opts.log_delay_jitter_s, M))
    log = np.maximum.accumulate(stamp + np.round(delay * 1e9).astype(np.int64))
    return sim_start_ns, stamp, log


def _sensors(
    run: RunResult, idx: np.ndarray, opts: RecordingOptions, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, effort, order, base_pos) as reported: noise and sensor faults."""
    M, J = len(idx), len(JOINT_NAMES)
    t = run.t[idx]
    position = run.q[idx] + rng.normal(0.0, opts.position_noise, (M, J))
    velocity = run.qd[idx] + rng.normal(0.0, opts.velocity_noise, (M, J))
    effort = run.effort[idx] + rng.normal(0.0, opts.effort_noise, (M, J))
    for fault in run.scenario.faults:
        if fault.joint is None:
            continue
        j = JOINT_NAMES.index(fault.joint)
        on = t >= fault.onset_s
        if fault.kind == "encoder_bias":
            position[on, j] += fault.value
        elif fault.kind == "encoder_noise":
            position[on, j] += rng.normal(0.0, fault.value, int(on.sum()))
        elif fault.kind == "effort_gain":
            effort[on, j] *= fault.value
    if opts.permute_names:
        order = np.argsort(rng.random((M, J)), axis=1)
    else:
        order = np.broadcast_to(np.arange(J), (M, J)).copy()
    base_pos = run.base_pos[idx] + rng.normal(0.0, opts.base_noise, (M, 3))
    return position, velocity, effort, order, base_pos


def _sensor_readings(
    run: RunResult, idx: np.ndarray, opts: RecordingOptions, rng: np.random.Generator
) -> Sensors | None:
    """Foot wrenches and IMU at sim steps idx (M,), each the mean over its logging interval
    (`sensors`), with the options' noise and bias; None without sensors."""
    if not opts.sensors or run.foot_wrench is None:
        return None
    n = max(1, round(1.0 / (opts.rate_hz * DT)))
    truth = Sensors(
        interval_mean(run.foot_wrench, idx, n),
        *imu_readings(run.base_quat, run.base_lin_vel, run.base_ang_vel, idx, n, DT),
    )
    return add_noise(
        truth,
        rng,
        orientation=(opts.imu_orientation_noise, opts.imu_orientation_bias),
        gyro=(opts.imu_gyro_noise, opts.imu_gyro_bias),
        accel=(opts.imu_accel_noise, opts.imu_accel_bias),
        force=(opts.ft_force_noise, opts.ft_force_bias),
        torque=(opts.ft_torque_noise, opts.ft_torque_bias),
    )


def _truth(run: RunResult, opts: RecordingOptions, sim_start_ns: int) -> dict[str, Any]:
    """The ground truth on the stamp clock (schema TRUTH_SCHEMA)."""
    truth_s = run.truth
    return {
        "schema": TRUTH_SCHEMA,
        "robot": ROBOT_NAME,
        "behavior": run.scenario.behavior,
        "scenario": run.scenario.name,
        "seed": int(run.seed),
        "steps": int(run.scenario.steps),
        "faults": truth_s["faults"],
        "sim_start_ns": sim_start_ns,
        "fault_onset_ns": _ns(truth_s["fault_onset_s"], sim_start_ns),
        "fall_start_ns": _ns(truth_s["fall_start_s"], sim_start_ns),
        "anomalous_intervals_ns": [
            [_ns(a, sim_start_ns), _ns(b, sim_start_ns)]
            for a, b in truth_s["anomalous_intervals_s"]
        ],
        "trip_contact_ns": _ns(truth_s["trip_contact_s"], sim_start_ns),
        "start_delay_s": truth_s["start_delay_s"],
        "planned_distance_m": truth_s["planned_distance_m"],
        "gait": truth_s["gait"],
        "recording": opts.as_dict(),
    }


def record(
    run: RunResult, options: RecordingOptions | None, rng: np.random.Generator
) -> RecordedRun:
    """Record `run` with `options` (default: the scenario's), randomness from `rng`.

    The random draws come in a fixed order (sample times, clocks, joint and base sensors, then
    the foot and IMU sensors), so a seed gives the same recording every time.
    """
    opts = run.scenario.recording if options is None else options
    if not 0 < opts.rate_hz <= 1.0 / DT:
        raise RecordingError(f"recording rate_hz must be in (0, {1.0 / DT:g}], got {opts.rate_hz}")
    idx, nominal = _sample_times(run, opts, rng)
    sim_start_ns, stamp, log = _clocks(nominal, opts, rng)
    position, velocity, effort, order, base_pos = _sensors(run, idx, opts, rng)
    sensors = _sensor_readings(run, idx, opts, rng)
    return RecordedRun(
        f"{run.scenario.name}_seed{run.seed}",
        stamp,
        log,
        position,
        velocity,
        effort,
        order,
        base_pos,
        run.base_quat[idx].copy(),
        run.base_lin_vel[idx].copy(),
        run.base_ang_vel[idx].copy(),
        _truth(run, opts, sim_start_ns),
        sensors,
    )
