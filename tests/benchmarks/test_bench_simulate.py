"""Simulator speed and the full-length acceptance numbers (on demand: `make bench`).

Speed is compared with the issue's peer measured in the same process: the bare PyBullet loop
of the same robot (fixed base, default solver, numpy PD torques every 1 ms step), so the ratio
says what the walker costs on top of physics, whatever the machine.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from trajcheck.core.robot import urdf_text
from trajcheck.simulate import (
    JOINT_NAMES,
    CenterOfMass,
    load_scenario,
    record,
    run_seed,
    simulate_run,
    write_run,
)
from trajcheck.simulate.bullet import direct_client, pybullet
from trajcheck.simulate.controller import KD, KP
from trajcheck.simulate.feedforward import nominal
from trajcheck.simulate.gait_quality import gait_quality
from trajcheck.simulate.scenario import RecordingOptions
from trajcheck.simulate.world import DT


def _bare_loop(seconds: float) -> float:
    """Wall seconds of the issue's peer: the same robot on a fixed base (pelvis held at the
    standing height, feet on the ground), PyBullet's default solver, PD torques to the rest
    pose computed in numpy every 1 ms step, for `seconds` of simulation."""
    nom = nominal(load_scenario("normal").gait_params())
    c = direct_client()
    c.setGravity(0.0, 0.0, -9.81)
    c.setTimeStep(DT)
    c.createMultiBody(0.0, c.createCollisionShape(pybullet.GEOM_PLANE))
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / "robot.urdf"
        path.write_text(urdf_text(), encoding="utf-8")
        robot = c.loadURDF(
            str(path),
            [0.0, 0.0, nom.plan.params.pelvis_height],
            useFixedBase=True,
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        )
    by_name = {c.getJointInfo(robot, i)[1].decode(): i for i in range(c.getNumJoints(robot))}
    index = [by_name[n] for n in JOINT_NAMES]
    q_ref = nom.plan.q[0]
    for i, value in zip(index, q_ref, strict=True):
        c.resetJointState(robot, i, float(value))
    c.setJointMotorControlArray(robot, index, pybullet.VELOCITY_CONTROL, forces=[0.0] * len(index))
    cid = c._client
    try:
        start = time.perf_counter()
        for _ in range(round(seconds / DT)):
            states = pybullet.getJointStates(robot, index, physicsClientId=cid)
            q = np.array([s[0] for s in states])
            qd = np.array([s[1] for s in states])
            tau = KP * (q_ref - q) - KD * qd
            pybullet.setJointMotorControlArray(
                robot, index, pybullet.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=cid
            )
            pybullet.stepSimulation(physicsClientId=cid)
        return time.perf_counter() - start
    finally:
        c.disconnect()


def test_bench_walk_against_bare_physics(tmp_path):
    """A 10 s walk and the bare loop for the same 10 s, alternated in one process, best of
    several (the machine is shared): the ratio is what the controller, the balance loops, the
    sensors and the solver settings cost on top of physics (goal <= 1.5x)."""
    torch.set_num_threads(1)  # one core, as each worker of `--jobs` gets
    sc = load_scenario("normal")
    t0 = time.perf_counter()
    nominal(sc.gait_params())
    print(
        f"\nnominal plan + feed-forward pass (once, then cached): {time.perf_counter() - t0:.2f} s"
    )
    walks, bares = [], []
    run = None
    for _ in range(4):
        t0 = time.perf_counter()
        run = simulate_run(sc, run_seed(0, 0))
        walks.append(time.perf_counter() - t0)
        bares.append(_bare_loop(run.t[-1]))
    assert run is not None
    walk, bare = min(walks), min(bares)
    print(f"walk: {run.t[-1]:.2f} s simulated in {walk:.2f} s wall (best of {len(walks)})")
    print(f"bare loop, same robot, same {run.t[-1]:.2f} s: {bare:.2f} s")
    print(f"  ratio walk / bare {walk / bare:.2f} (goal <= 1.5); load {os.getloadavg()}")
    rec = record(run, None, np.random.default_rng(0))
    for fmt in ("parquet", "bag", "mcap", "db3"):
        t0 = time.perf_counter()
        write_run(rec, tmp_path, fmt)
        dt = time.perf_counter() - t0
        print(f"  record+write {fmt:7s}: {dt:.2f} s ({dt / walk:.2f} of the simulation)")


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def test_bench_full_length_acceptance():
    """The issue's acceptance numbers at full length (6 steps, 10 s runs)."""
    com = CenterOfMass()
    knee = JOINT_NAMES.index("l_leg_kny")
    normal = load_scenario("normal")
    planned = normal.gait_params().distance_m
    runs = {}
    print()
    for k in range(10):
        run = simulate_run(normal, run_seed(0, k))
        runs[k] = run
        advance = run.base_pos[-1, 0] - run.base_pos[0, 0]
        print(f"normal {k}: min pelvis z {run.base_pos[:, 2].min():.3f} m, advance "
              f"{advance:.3f} m (planned {planned:.2f}, error {advance - planned:+.3f}), "
              f"fell {run.fell}")  # fmt: skip
    for name in ("mass_x3", "knee_degraded"):
        sc = load_scenario(name)
        for k in range(3):
            run, ref = simulate_run(sc, run_seed(0, k)), runs[k]
            m = min(len(run.t), len(ref.t))
            advance = run.base_pos[-1, 0] - run.base_pos[0, 0]
            d_effort = run.effort[:m, knee] - ref.effort[:m, knee]
            d_angle = np.abs(run.q[:m, knee] - ref.q[:m, knee]).max() * 1e3
            track = _rms(run.q[:, knee] - run.q_ref[:, knee]) * 1e3
            track_ref = _rms(ref.q[:, knee] - ref.q_ref[:, knee]) * 1e3
            print(
                f"{name} {k}: fell {run.fell}, advance error {advance - planned:+.3f} m, "
                f"l_leg_kny effort RMS diff {_rms(d_effort):.1f} N m "
                f"(max {np.abs(d_effort).max():.0f}), knee angle max diff {d_angle:.1f} mrad, "
                f"tracking RMS {track:.2f} vs {track_ref:.2f} mrad"
            )
    trip = load_scenario("trip_fall")
    falls = 0
    for k in range(10):
        run = simulate_run(trip, run_seed(0, k))
        z = com.position(run.q, run.base_pos, run.base_quat).numpy()[:, 2]
        contact = run.truth["trip_contact_s"]
        i = round(contact / 0.001)
        low = z[i : i + 1501].min()
        falls += run.fell
        fall = run.truth["fall_start_s"]
        print(
            f"trip {k}: fell {run.fell}, contact {contact:.3f} s, fall start {fall:.3f} s, "
            f"CoM z {z[i]:.3f} -> {low:.3f} m within 1.5 s"
        )
    print(f"trip: {falls}/10 fell")
    assert falls == 10


def test_bench_3d_walk_acceptance_on_20_new_seeds():
    """Issue 12's acceptance of the 3D walker on 20 normal full-length runs with seeds no
    test uses (batch seed 1000): every run completes; the CoM sways toward the stance foot in
    every single-support phase, peak to peak >= 2 cm; pelvis roll and pitch within 0.1 rad;
    every joint's content above 20 Hz (RMS) below the position sensor's noise; advance
    within 5 % of planned."""
    normal = load_scenario("normal")
    noise = RecordingOptions().position_noise
    rows = []
    print()
    for k in range(20):
        run = simulate_run(normal, run_seed(1000, k))
        g = gait_quality(run)
        worst = int(np.argmax(g.chatter))
        ok = (
            not run.fell
            and g.sways_with_steps
            and g.sway_pp_m >= 0.02
            and max(g.max_roll_rad, g.max_pitch_rad) <= 0.1
            and g.chatter.max() < noise
            and abs(g.advance_error) <= 0.05
        )
        rows.append(ok)
        print(
            f"run {k:2d}: fell {run.fell}, CoM y p-p {g.sway_pp_m * 100:.1f} cm, stance sway "
            f"{len(g.stance_sway)} phases min |y| {np.abs(g.stance_sway[:, 1]).min() * 100:.1f}"
            f" cm, with steps {g.sways_with_steps}, roll {g.max_roll_rad:.3f} pitch "
            f"{g.max_pitch_rad:.3f} yaw {g.max_yaw_rad:.3f} rad, chatter max "
            f"{g.chatter.max() * 1e3:.3f} mrad ({JOINT_NAMES[worst]}; noise {noise * 1e3:.3f}), "
            f"advance {g.advance_m:.3f} m ({g.advance_error * 100:+.1f} %) -> {ok}"
        )
    print(f"accepted {sum(rows)}/20; load {os.getloadavg()}")
    assert all(rows)
