"""Logs written by the simulator's own writers (all four formats) ingest exactly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from trajcheck.core.kinematics import CenterOfMass
from trajcheck.core.robot import JOINT_NAMES
from trajcheck.ingest import Lake, ingest_paths
from trajcheck.simulate.recorder import RecordedRun
from trajcheck.simulate.writers import write_run

J = len(JOINT_NAMES)


def _recorded(m: int = 60, seed: int = 4) -> RecordedRun:
    rng = np.random.default_rng(seed)
    start = 1_800_000_000_000_000_000
    stamp = start + np.cumsum(rng.integers(1_900_000, 2_100_000, m))
    log = stamp + 4_000_000 + rng.integers(0, 500_000, m)
    quat = rng.normal(size=(m, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    truth = {
        "schema": "trajcheck.truth/1", "robot": "atlas_like", "behavior": "walk",
        "scenario": "heavy_shank", "seed": seed, "steps": 4, "faults": [],
        "sim_start_ns": start, "fault_onset_ns": int(stamp[10]), "fall_start_ns": None,
        "anomalous_intervals_ns": [[int(stamp[10]), int(stamp[-1])]], "recording": {},
    }  # fmt: skip
    return RecordedRun(
        name="sim", stamp_ns=stamp, log_ns=np.maximum.accumulate(log),
        position=rng.normal(0, 0.3, (m, J)), velocity=rng.normal(0, 1, (m, J)),
        effort=rng.normal(0, 20, (m, J)), order=np.argsort(rng.random((m, J)), axis=1),
        base_pos=rng.normal(0, 1, (m, 3)), base_quat=quat,
        base_lin_vel=rng.normal(0, 0.3, (m, 3)), base_ang_vel=rng.normal(0, 0.3, (m, 3)),
        truth=truth,
    )  # fmt: skip


@pytest.mark.parametrize("fmt", ["bag", "mcap", "db3", "parquet"])
def test_simulator_output_round_trips(tmp_path: Path, fmt: str) -> None:
    rec = _recorded()
    path = write_run(rec, tmp_path / "out", fmt)
    report = ingest_paths([tmp_path / "out"], tmp_path / "lake")  # the folder, recursively
    assert report.ok
    assert len(report.added) == 1
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert row["source_path"] == str(path.resolve())
    assert json.loads(row["truth"]) == rec.truth
    assert row["scenario"] == "heavy_shank"
    assert row["fault_onset_s"] == pytest.approx((rec.stamp_ns[10] - rec.stamp_ns[0]) * 1e-9)
    assert row["com_frame"] == "world"
    df = lake.read_run(row["run_id"])
    np.testing.assert_array_equal(df["t_ns"].to_numpy(), rec.stamp_ns)
    for j in (0, 3, 27):
        name = JOINT_NAMES[j]
        np.testing.assert_array_equal(df[f"{name}.position"].to_numpy(), rec.position[:, j])
        np.testing.assert_array_equal(df[f"{name}.effort"].to_numpy(), rec.effort[:, j])
    com = CenterOfMass(exact=True)
    want_p = com.position(rec.position, rec.base_pos, rec.base_quat).numpy()
    want_v = com.velocity(rec.position, rec.velocity, rec.base_pos, rec.base_quat,
                          rec.base_lin_vel, rec.base_ang_vel).numpy()  # fmt: skip
    # Bags carry the twist in the pelvis frame (REP 105); ingest turns it back to the world.
    np.testing.assert_allclose(df[["com.x", "com.y", "com.z"]].to_numpy(), want_p, atol=1e-12)
    np.testing.assert_allclose(df[["com.vx", "com.vy", "com.vz"]].to_numpy(), want_v, atol=1e-9)
