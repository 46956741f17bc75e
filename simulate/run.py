"""One simulated run: a scenario on the robot, seed-dependent variation, physics at 1 kHz.

Variation from seed to seed: a start delay (extra standing), step timing jitter (a smooth
time warp of the nominal plan, a few percent per step) and, in the trip scenario, the obstacle's
exact place. Sensor noise and logging artefacts are the recorder's job. Ground truth (the faults,
their onset, when a fall starts) comes back in seconds of simulation time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from trajcheck.simulate.balance import Balancer, lerp
from trajcheck.simulate.controller import pd_torque
from trajcheck.simulate.feedforward import nominal, pelvis_position
from trajcheck.simulate.gait import GaitParams, GaitPlan, footholds
from trajcheck.simulate.scenario import Fault, Scenario
from trajcheck.simulate.sensors import foot_wrench
from trajcheck.simulate.world import DT, World

__all__ = ["RunResult", "roll_pitch_yaw", "simulate_run"]

#: A fall is declared when the pelvis is this low (m) or pitched or rolled this far (rad).
FALL_HEIGHT_M = 0.6
FALL_PITCH_RAD = 0.6
#: The fall starts where the base last left this band around the plan (m, rad: pitch and roll).
FALL_ONSET_DZ_M = 0.02
FALL_ONSET_PITCH_RAD = 0.05
SENSOR_FAULTS = frozenset({"encoder_bias", "encoder_noise", "effort_gain"})


@dataclass
class RunResult:
    """A simulated run, sampled every 1 ms from t = 0.

    t: (T,) s; q, qd: (T, J) rad, rad/s (true values, JOINT_NAMES order); effort: (T, J) N m
    commanded (clamped) torques; q_ref: (T, J) rad the planned reference (before the balance
    loops); base_pos (T, 3) m, base_quat (T, 4) xyzw, base_lin_vel (T, 3) m/s, base_ang_vel
    (T, 3) rad/s: the pelvis link in the world. truth: ground truth in sim seconds.
    foot_wrench: (T, 2, 6) left, right: force (N) and torque (N m) of the ground (and any
    other body) on the foot, foot frame, about the ankle (`sensors.foot_wrench`), during the
    step before each sample; None for a run without sensors.
    """

    scenario: Scenario
    seed: int
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray
    q_ref: np.ndarray
    base_pos: np.ndarray
    base_quat: np.ndarray
    base_lin_vel: np.ndarray
    base_ang_vel: np.ndarray
    truth: dict[str, Any] = field(default_factory=dict)
    foot_wrench: np.ndarray | None = None

    @property
    def fell(self) -> bool:
        """Whether the robot fell."""
        return self.truth.get("fall_start_s") is not None


def _time_warp(
    plan: GaitPlan, rng: np.random.Generator, delay_s: float, jitter: float
) -> np.ndarray:
    """Plan time s (T_sim,) for each sim step: hold s = 0 for delay_s, then ds/dt = r(s) with
    rates r drawn per step (1 + N(0, jitter)), piecewise linear in s, so s(t) is smooth."""
    p = plan.params
    knots = np.concatenate([[0.0, p.stand_start_s], plan.step_starts, [plan.t[-1]]])
    rates = 1.0 + np.clip(rng.normal(0.0, jitter, len(knots)), -3 * jitter, 3 * jitter)
    rates[[0, 1, -1]] = 1.0  # standing phases keep real time
    r = np.interp(plan.t, knots, rates)
    # t(s) = delay + integral of ds / r(s): trapezoid rule on the plan grid.
    dt_of_s = np.concatenate([[0.0], np.cumsum(0.5 * (1 / r[1:] + 1 / r[:-1]) * p.dt)])
    t_of_s = delay_s + dt_of_s
    t_sim = np.arange(round(t_of_s[-1] / DT) + 1) * DT
    return np.interp(t_sim, t_of_s, plan.t, left=0.0, right=plan.t[-1])


def _trip_box(plan: GaitPlan, fault: Fault, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Centre (3,) and size (3,) m of the obstacle: just ahead of the toe where the chosen
    swing starts, in that foot's lane."""
    feet, targets = footholds(plan.params)
    f = feet[fault.step - 1]
    start = 0.0 if fault.step <= 2 else targets[fault.step - 3]
    toe = start + 0.178
    x = toe + 0.04 + fault.length_m / 2 + rng.uniform(-0.01, 0.01)
    y = 0.089 if f == 0 else -0.089
    size = np.array([fault.length_m, fault.width_m, fault.height_m])
    return np.array([x, y, fault.height_m / 2]), size


def _fall_start(
    t: np.ndarray, z: np.ndarray, tilt: np.ndarray, plan_z: float
) -> tuple[float | None, int]:
    """(fall start s or None, index where the fall is declared); z: (T,) pelvis height m,
    tilt: (T,) the larger of |roll| and |pitch| (rad)."""
    down = np.flatnonzero((z < FALL_HEIGHT_M) | (tilt > FALL_PITCH_RAD))
    if len(down) == 0:
        return None, -1
    k = int(down[0])
    calm = (np.abs(z[:k] - plan_z) < FALL_ONSET_DZ_M) & (tilt[:k] < FALL_ONSET_PITCH_RAD)
    start = int(np.flatnonzero(calm)[-1]) + 1 if calm.any() else 0
    return float(t[start]), k


def roll_pitch_yaw(quat: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (T, 3) rad (z-y-x Tait-Bryan angles) of xyzw quaternions (T, 4)."""
    x, y, z, w = quat.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def simulate_run(
    scenario: Scenario,
    seed: int,
    *,
    params: GaitParams | None = None,
    delay_max_s: float = 0.25,
    tempo_jitter: float = 0.015,
) -> RunResult:
    """Simulate one run of `scenario` with `seed` (same seed, same result, bit for bit).

    params: walk parameters (default: `scenario.gait_params()`); delay_max_s: the
    largest start delay (s); tempo_jitter: std of the per-step tempo factor.
    """
    rng = np.random.default_rng([seed, 0])
    p = scenario.gait_params() if params is None else params
    nom = nominal(p)
    plan = nom.plan
    delay = float(rng.uniform(0.0, delay_max_s))
    s = _time_warp(plan, rng, delay, tempo_jitter)
    rate = np.gradient(s, DT)
    q_ref = lerp(plan.q, s, plan.params.dt)
    qd_ref = lerp(plan.qd, s, plan.params.dt) * rate[:, None]
    tau_ff = lerp(nom.tau_ff, s, plan.params.dt)
    T = len(s)
    balance = Balancer.for_plan(plan, s, DT)

    world = World(p.pelvis_height)
    try:
        world.reset(plan.q[0], pelvis_position(plan, 0))
        physical = sorted(
            (f for f in scenario.faults if f.kind not in SENSOR_FAULTS | {"trip", "push"}),
            key=lambda f: f.onset_s,
        )
        box = None
        trip = next((f for f in scenario.faults if f.kind == "trip"), None)
        if trip is not None:
            box = world.add_box(*_trip_box(plan, trip, rng))
        pushes = [(f, _push_force(f)) for f in scenario.faults if f.kind == "push"]
        q = np.empty((T, q_ref.shape[1]))
        qd = np.empty_like(q)
        effort = np.empty_like(q)
        # One row per step each (one numpy write, not one per quantity): the pelvis's
        # position, quaternion, linear and angular velocity (13); per foot the contact sums
        # (normal, force, moment about the origin: 2 x 7), then the ankles' positions (2 x 3)
        # and quaternions (2 x 4).
        base_rows = np.empty((T, 13))
        feet_rows = np.empty((T, 28))
        contact_s = None
        pending = list(physical)
        for k in range(T):
            t = k * DT
            while pending and pending[0].onset_s <= t + 1e-9:
                _apply(world, pending.pop(0))
            q[k], qd[k] = world.joints()
            pos, orn, lin, ang = world.base()
            base_rows[k] = pos + orn + lin + ang
            (left, right), (cl, cr), touched = world.foot_state()
            feet_rows[k] = cl + cr + left[0] + right[0] + left[1] + right[1]
            qr, tau_fb = balance.step(
                k, pos, orn, lin, (left[0], right[0]), (cl[0], cr[0]), q_ref[k], tau_ff[k], DT
            )
            if box is not None and contact_s is None and box in touched:
                contact_s = t - DT  # the contact arose during the last step
            effort[k] = pd_torque(q[k], qd[k], qr, qd_ref[k], tau_fb)
            world.torque_control(effort[k])
            for f, force in pushes:
                if f.onset_s <= t < f.onset_s + f.duration_s:
                    world.push(force)
            world.step()
    finally:
        world.close()

    bpos, bquat, blin, bang = map(np.ascontiguousarray, np.split(base_rows, [3, 7, 10], axis=1))
    contacts = feet_rows[:, :14].reshape(T, 2, 7)
    ankle_pos = feet_rows[:, 14:20].reshape(T, 2, 3)
    ankle_quat = feet_rows[:, 20:].reshape(T, 2, 4)
    t_arr = np.arange(T) * DT
    tilt = np.abs(roll_pitch_yaw(bquat)[:, :2]).max(axis=1)
    fall_s, _ = _fall_start(t_arr, bpos[:, 2], tilt, p.pelvis_height)
    truth = _truth(scenario, seed, p, fall_s, contact_s, t_arr[-1], delay)
    wrench = np.stack(
        [
            foot_wrench(contacts[:, f, 1:4], contacts[:, f, 4:7], ankle_pos[:, f], ankle_quat[:, f])
            for f in (0, 1)
        ],
        axis=1,
    )
    return RunResult(
        scenario, seed, t_arr, q, qd, effort, q_ref, bpos, bquat, blin, bang, truth, wrench
    )


def _push_force(fault: Fault) -> np.ndarray:
    """The push's force (3,) N in the world: `value` N along `direction_deg`."""
    a = np.deg2rad(fault.direction_deg)
    return np.array([fault.value * np.cos(a), fault.value * np.sin(a), 0.0])


def _apply(world: World, fault: Fault) -> None:
    if fault.kind == "link_mass_scale":
        world.scale_link_mass(fault.link, fault.value)
    elif fault.kind == "joint_damping":
        world.set_joint_damping(fault.joint, fault.value)
    elif fault.kind == "joint_friction":
        world.set_joint_friction(fault.joint, fault.value)


def _truth(
    scenario: Scenario,
    seed: int,
    p: GaitParams,
    fall_s: float | None,
    contact_s: float | None,
    end_s: float,
    delay_s: float,
) -> dict[str, Any]:
    """Ground truth in sim seconds; the recorder moves it onto the stamp clock."""
    onsets = []
    for f in scenario.faults:
        if f.kind == "trip":
            if contact_s is not None:
                onsets.append(contact_s)
        else:
            onsets.append(f.onset_s)
    onset = min(onsets) if onsets else None
    if fall_s is not None and (onset is None or fall_s < onset):
        onset = fall_s
    intervals = [[onset, end_s]] if onset is not None else []
    return {
        "steps": scenario.steps,
        "faults": [f.as_table() for f in scenario.faults],
        "fault_onset_s": onset,
        "fall_start_s": fall_s,
        "trip_contact_s": contact_s,
        "anomalous_intervals_s": intervals,
        "start_delay_s": delay_s,
        "gait": p.as_dict(),
        "planned_distance_m": p.distance_m,
    }
