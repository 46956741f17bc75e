"""Bags of every format and Parquet files reach the lake with their values intact."""

from __future__ import annotations

import json
from pathlib import Path

import duckdb
import numpy as np
import pandas as pd
import pyarrow.dataset as ds
import pytest
from ingest_inputs import FORMATS, make_recording, write_bag, write_wide_parquet

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.ingest import LAKE_SCHEMA_VERSION, Lake, ingest_paths

TRUTH = {
    "schema": "trajcheck.truth/1",
    "robot": "atlas_like",
    "behavior": "walk",
    "scenario": "knee_damping",
    "seed": 11,
    "fault_onset_ns": None,
    "fall_start_ns": None,
}


def _truth_for(rec) -> dict:  # type: ignore[no-untyped-def]
    return TRUTH | {"fault_onset_ns": int(rec.t_ns[50]), "fall_start_ns": int(rec.t_ns[120])}


@pytest.mark.parametrize("fmt", FORMATS)
def test_bag_values_stamps_and_labels_reach_the_lake(tmp_path: Path, fmt: str) -> None:
    rec = make_recording(150)
    rec.truth = _truth_for(rec)
    bag = write_bag(tmp_path / "run", fmt, rec)
    report = ingest_paths([bag], tmp_path / "lake", com=False)
    assert report.ok
    assert len(report.added) == 1
    lake = Lake(tmp_path / "lake")
    runs = lake.runs()
    assert len(runs) == 1
    row = runs.iloc[0]
    assert row["format"] == fmt
    assert row["robot"] == "atlas_like"
    assert row["n_samples"] == 150
    assert row["n_dropped"] == 0
    assert row["timestamp_source"] == "header.stamp"
    assert row["scenario"] == "knee_damping"
    assert row["behavior"] == "walk"
    assert row["seed"] == 11
    assert json.loads(row["truth"]) == rec.truth
    assert row["fault_onset_s"] == pytest.approx((rec.t_ns[50] - rec.t_ns[0]) * 1e-9)
    assert row["fall_start_s"] == pytest.approx((rec.t_ns[120] - rec.t_ns[0]) * 1e-9)
    assert row["rate_hz_median"] == pytest.approx(500, rel=0.02)
    assert row["schema_version"] == LAKE_SCHEMA_VERSION
    assert row["run_id"] == "r" + row["source_sha256"][:16]
    df = lake.read_run(row["run_id"])
    np.testing.assert_array_equal(df["t_ns"].to_numpy(), rec.t_ns)
    np.testing.assert_allclose(df["t"].to_numpy(), (rec.t_ns - rec.t_ns[0]) * 1e-9)
    # The recorder shuffled the names in every message; the lake is in canonical order.
    for j, name in enumerate(JOINT_NAMES):
        np.testing.assert_array_equal(df[f"{name}.position"].to_numpy(), rec.pos[:, j])
        np.testing.assert_array_equal(df[f"{name}.effort"].to_numpy(), rec.eff[:, j])
    assert lake.channels() == [
        f"{j}.{f}" for j in JOINT_NAMES for f in ("position", "velocity", "effort")
    ]


def test_lake_reads_with_pandas_pyarrow_and_duckdb(tmp_path: Path) -> None:
    paths = [
        write_bag(tmp_path / f"run{i}", "ros1", make_recording(40 + i, seed=i)) for i in range(2)
    ]
    ingest_paths(paths, tmp_path / "lake", com=False)
    lake = Lake(tmp_path / "lake")
    df = pd.read_parquet(lake.samples_path)
    counts = df.groupby("run_id", observed=True).size()
    runs = lake.runs().sort_values("n_samples")
    assert runs["n_samples"].tolist() == [40, 41]
    assert counts.to_dict() == dict(zip(runs["run_id"], runs["n_samples"], strict=True))
    table = ds.dataset(lake.samples_path, partitioning="hive").to_table()
    assert table.num_rows == 81
    assert "run_id" in table.column_names
    glob = str(lake.samples_path / "**" / "*.parquet")
    got = duckdb.sql(
        f"SELECT run_id, count(*) AS n FROM read_parquet('{glob}', hive_partitioning=true) "
        "GROUP BY run_id ORDER BY n"
    ).fetchall()
    assert got == list(zip(runs["run_id"], runs["n_samples"], strict=True))
    assert len(pd.read_parquet(tmp_path / "lake" / "runs")) == 2


def test_com_channels_match_the_simulators_forward_kinematics(tmp_path: Path) -> None:
    import torch

    from trajcheck.core.kinematics import CenterOfMass, quat_to_matrix

    rec = make_recording(30)
    rec.base[:, 3:7] = [0.0, 0.0, np.sin(0.2), np.cos(0.2)]  # yawed: frames matter
    rec.base[:, 12] = 0.3  # turning
    rec.base[4] = np.nan  # a sample without a base pose: no CoM, the others unaffected
    bag = write_bag(tmp_path / "run", "ros2-mcap", rec)
    ingest_paths([bag], tmp_path / "lake")
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert row["com_frame"] == "world"
    df = lake.read_run(row["run_id"])
    com = CenterOfMass(exact=True)
    want = com.position(rec.pos, rec.base[:, :3], rec.base[:, 3:7]).numpy()
    np.testing.assert_allclose(df[["com.x", "com.y", "com.z"]].to_numpy(), want, atol=1e-12)
    assert np.isnan(df["com.x"].iloc[4])
    assert df["com.x"].drop(index=4).notna().all()
    # The bag's twist is in the pelvis frame; CenterOfMass.velocity takes it in the world.
    R = quat_to_matrix(torch.from_numpy(rec.base[:, 3:7])).numpy()
    lin_w = np.einsum("bij,bj->bi", R, rec.base[:, 7:10])
    ang_w = np.einsum("bij,bj->bi", R, rec.base[:, 10:13])
    v = com.velocity(rec.pos, rec.vel, rec.base[:, :3], rec.base[:, 3:7], lin_w, ang_w).numpy()
    np.testing.assert_allclose(df[["com.vx", "com.vy", "com.vz"]].to_numpy(), v, atol=1e-12)


def test_without_odometry_com_is_in_the_stance_foot_frame(tmp_path: Path) -> None:
    from trajcheck.core.kinematics import CenterOfMass

    rec = make_recording(20, base=False)
    rec.vel[5, 2] = np.nan  # a velocity lost: that sample's CoM stays, its CoM velocity goes
    ingest_paths([write_bag(tmp_path / "run", "ros1", rec)], tmp_path / "lake")
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert row["com_frame"] == "stance_foot"
    df = lake.read_run(row["run_id"])
    com = CenterOfMass(exact=True)
    want = com.position_in_stance_foot(rec.pos).numpy()
    np.testing.assert_allclose(df[["com.x", "com.y", "com.z"]].to_numpy(), want, atol=1e-12)
    # Velocity: the exact derivative agrees with a finite difference of the positions.
    h = 1e-6
    fd = (com.position_in_stance_foot(rec.pos + h * rec.vel).numpy() - want) / h
    got = df[["com.vx", "com.vy", "com.vz"]].to_numpy()
    assert np.isnan(got[5]).all()
    assert np.isnan(fd[5]).all()
    np.testing.assert_allclose(got, fd, atol=1e-4)


def test_wide_parquet_from_the_simulator_layout(tmp_path: Path) -> None:
    rec = make_recording(130)
    truth = _truth_for(rec)
    path = write_wide_parquet(tmp_path / "run.parquet", rec, truth=truth)
    report = ingest_paths([path], tmp_path / "lake", com=False)
    assert report.ok
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert row["format"] == "parquet-wide"
    assert row["timestamp_source"] == "column:t_ns"
    assert json.loads(row["truth"]) == truth
    assert row["scenario"] == "knee_damping"
    df = lake.read_run(row["run_id"])
    np.testing.assert_array_equal(df["t_ns"].to_numpy(), rec.t_ns)
    np.testing.assert_array_equal(df["r_leg_kny.velocity"].to_numpy(), rec.vel[:, 9])


def test_long_parquet_with_two_runs_gives_two_runs(tmp_path: Path) -> None:
    rows = []
    for run in ("a", "b"):
        for i in range(5 if run == "a" else 7):
            for j, name in enumerate(("hip", "knee")):
                rows.append(
                    {
                        "episode": run,
                        "time": i * 0.01,
                        "jn": name,
                        "pos": i + j,
                        "velocity": 0.5,
                        "effort": -1.0,
                    }
                )
    df = pd.DataFrame(rows)
    df.to_parquet(tmp_path / "long.parquet")
    from trajcheck.ingest import ParquetMapping

    mapping = ParquetMapping(run="episode", time="time", joint="jn", position="pos")
    report = ingest_paths([tmp_path / "long.parquet"], tmp_path / "lake", mapping=mapping)
    assert report.ok
    assert len(report.added[0].run_ids) == 2
    lake = Lake(tmp_path / "lake")
    runs = lake.runs().set_index("run_key")
    assert runs.loc["a", "n_samples"] == 5
    assert runs.loc["b", "n_samples"] == 7
    assert runs.loc["a", "robot"] == "unknown"
    assert "no CoM" in runs.loc["a", "notes"]
    b = lake.read_run(runs.loc["b", "run_id"])
    assert list(b.columns) == [
        "run_id",
        "t_ns",
        "t",
        "hip.position",
        "hip.velocity",
        "hip.effort",
        "knee.position",
        "knee.velocity",
        "knee.effort",
    ]
    np.testing.assert_array_equal(b["knee.position"].to_numpy(), np.arange(7) + 1.0)
    np.testing.assert_array_equal(b["t_ns"].to_numpy(), np.arange(7) * 10_000_000)


@pytest.mark.cuda
@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="needs a CUDA device")
def test_com_on_cuda_equals_cpu(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(50))
    ingest_paths([bag], tmp_path / "cpu")
    ingest_paths([bag], tmp_path / "gpu", device="cuda")
    a, b = (Lake(tmp_path / x) for x in ("cpu", "gpu"))
    run_id = a.run_ids()[0]
    cols = ["com.x", "com.y", "com.z", "com.vx", "com.vy", "com.vz"]
    np.testing.assert_allclose(b.read_run(run_id)[cols], a.read_run(run_id)[cols], atol=1e-12)
