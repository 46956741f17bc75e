"""Foot wrenches and the pelvis IMU reach the lake as the sensor contract's channels."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from ingest_inputs import FORMATS, make_recording, write_bag, write_long_parquet
from sensor_inputs import make_sensors, write_sensor_bag
from typer.testing import CliRunner

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.eval.cli import app
from trajcheck.ingest import (
    LAKE_SCHEMA_VERSION,
    READABLE_SCHEMA_VERSIONS,
    SENSOR_CHANNELS,
    Lake,
    ingest_paths,
)
from trajcheck.ingest.channels import joint_channels
from trajcheck.ingest.layout import RUNS_SCHEMA, runs_file
from trajcheck.ingest.sensors import SENSOR_GROUPS

runner = CliRunner()


def _sensor_frame(sensors: dict) -> pd.DataFrame:  # type: ignore[type-arg]
    cols = {}
    for g in SENSOR_GROUPS:
        if g.prefix in sensors:
            for k, c in enumerate(g.channels):
                cols[c] = sensors[g.prefix][1][:, k]
    return pd.DataFrame(cols)


@pytest.mark.parametrize("fmt", FORMATS)
def test_sensor_topics_at_joint_stamps_reach_the_lake_exactly(tmp_path: Path, fmt: str) -> None:
    rec = make_recording(300, base=False)
    sensors = make_sensors(rec.t_ns)
    bag = write_sensor_bag(tmp_path / "run", fmt, rec, sensors)
    lake = tmp_path / "lake"
    result = runner.invoke(app, ["ingest", str(bag), "--lake", str(lake), "--no-com"])
    assert result.exit_code == 0, result.output
    row = Lake(lake).runs().iloc[0]
    assert json.loads(row["channels"]) == joint_channels(JOINT_NAMES) + list(SENSOR_CHANNELS)
    assert row["schema_version"] == LAKE_SCHEMA_VERSION == 2
    assert row["n_dropped"] == 0
    assert row["n_nulled"] == 0
    df = Lake(lake).read_run(row["run_id"])
    want = _sensor_frame(sensors)
    np.testing.assert_array_equal(df[list(SENSOR_CHANNELS)].to_numpy(), want.to_numpy())
    np.testing.assert_array_equal(
        df["l_leg_kny.position"], rec.pos[:, JOINT_NAMES.index("l_leg_kny")]
    )


def test_a_run_without_sensor_topics_ingests_as_before(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(40, base=False))
    report = ingest_paths([bag], tmp_path / "lake", com=False)
    assert report.ok
    row = Lake(tmp_path / "lake").runs().iloc[0]
    assert json.loads(row["channels"]) == joint_channels(JOINT_NAMES)


def _expected(t_joint: np.ndarray, ts: np.ndarray, vs: np.ndarray, gap_ns: float) -> np.ndarray:
    """Linear interpolation, NaN outside the samples or across a gap over gap_ns."""
    rel, rel_s = (t_joint - ts[0]).astype(float), (ts - ts[0]).astype(float)  # exact in float
    out = np.column_stack([np.interp(rel, rel_s, vs[:, k]) for k in range(vs.shape[1])])
    hi = np.searchsorted(ts, t_joint)
    lo = np.clip(hi - 1, 0, ts.size - 1)
    hi_c = np.clip(hi, 0, ts.size - 1)
    exact = ts[hi_c] == t_joint
    bad = ~exact & ((hi == 0) | (hi == ts.size) | (ts[hi_c] - ts[lo] > gap_ns))
    out[bad] = np.nan
    return out


@pytest.mark.parametrize("fmt", ["ros1", "ros2-mcap"])
@pytest.mark.parametrize("rows_per_piece", [16384, 50])
def test_sensors_on_their_own_stamps_are_interpolated_within_two_intervals(
    tmp_path: Path, fmt: str, rows_per_piece: int
) -> None:
    rec = make_recording(400, base=False)  # 500 Hz joint states, jittered by up to 50 us
    dt = 2_000_000
    t0 = int(rec.t_ns[0])
    # Wrenches at 500 Hz, 0.7 ms after a regular grid, with a 10 ms hole; the IMU at 200 Hz.
    tw = t0 + 700_000 + dt * np.arange(-2, 402)
    tw = np.delete(tw, np.arange(100, 105))
    ti = t0 + 5_000_000 * np.arange(0, 161)
    sensors = make_sensors(tw, prefixes=("l_foot", "r_foot")) | make_sensors(ti, prefixes=("imu",))
    bag = write_sensor_bag(tmp_path / "run", fmt, rec, sensors)
    report = ingest_paths([bag], tmp_path / "lake", com=False, rows_per_piece=rows_per_piece)
    assert report.ok, report.failed
    lake = Lake(tmp_path / "lake")
    df = lake.read_run(lake.run_ids()[0])
    np.testing.assert_array_equal(df["t_ns"], rec.t_ns)
    for g in SENSOR_GROUPS:
        ts, vs = sensors[g.prefix]
        want = _expected(rec.t_ns, ts, vs, 2 * float(np.median(np.diff(ts))))
        got = df[g.channels].to_numpy()
        if g.prefix == "imu":  # the quaternion is renormalised after the interpolation
            want[:, :4] /= np.linalg.norm(want[:, :4], axis=1, keepdims=True)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        assert np.array_equal(np.isnan(got), np.isnan(want))
    # The 10 ms hole in the wrenches (5 intervals of 2 ms) leaves its joint samples null.
    hole = (rec.t_ns > tw[99]) & (rec.t_ns < tw[100])
    assert hole.sum() >= 4
    assert df.loc[hole, "l_foot.force.z"].isna().all()
    assert df.loc[~hole, "l_foot.force.z"].notna().sum() == (~hole).sum()
    # The IMU at 200 Hz covers every joint sample within its range.
    inside = rec.t_ns <= ti[-1]
    assert df.loc[inside, "imu.angular_velocity.x"].notna().all()
    assert df.loc[~inside, "imu.angular_velocity.x"].isna().all()


def test_damaged_sensor_values_become_null_and_are_counted(tmp_path: Path) -> None:
    rec = make_recording(100, base=False)
    sensors = make_sensors(rec.t_ns)
    _ts, vs = sensors["l_foot"]
    vs[10, 2] = np.inf
    vs[20, 0] = np.nan
    vs[30, 4] = 3e12  # a flipped exponent bit
    bag = write_sensor_bag(tmp_path / "run", "ros2-sqlite3", rec, sensors)
    assert ingest_paths([bag], tmp_path / "lake", com=False).ok
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    cleaning = json.loads(row["cleaning"])
    assert cleaning["sensor_nonfinite_nulled"] == 2
    assert cleaning["sensor_implausible_nulled"] == 1
    assert row["n_nulled"] == 3
    assert row["n_dropped"] == 0
    df = lake.read_run(row["run_id"])
    assert df["l_foot.force.z"].isna().sum() == 1
    assert np.isnan(df["l_foot.force.z"][10])
    assert np.isnan(df["l_foot.force.x"][20])
    assert np.isnan(df["l_foot.torque.y"][30])
    assert df["r_foot.force.z"].notna().all()


def _wide_with_sensors(path: Path, rec, sensors) -> Path:  # type: ignore[no-untyped-def]
    cols = {"t_ns": rec.t_ns}
    for j, name in enumerate(rec.names):
        cols[f"{name}.position"] = rec.pos[:, j]
    cols |= {c: v.to_numpy() for c, v in _sensor_frame(sensors).items()}
    pq.write_table(pa.table(cols), path)
    return path


def test_wide_parquet_sensor_columns_keep_nulls_and_clean_values(tmp_path: Path) -> None:
    rec = make_recording(80, base=False)
    sensors = make_sensors(rec.t_ns, prefixes=("imu",))
    sensors["imu"][1][5, 7] = np.inf
    path = _wide_with_sensors(tmp_path / "log.parquet", rec, sensors)
    table = pq.read_table(path)
    col = table["imu.angular_velocity.y"].to_numpy().copy()
    mask = np.zeros(col.size, bool)
    mask[7] = True
    i = table.schema.get_field_index("imu.angular_velocity.y")
    table = table.set_column(i, "imu.angular_velocity.y", pa.array(col, mask=mask))
    pq.write_table(table, path)
    report = ingest_paths([path], tmp_path / "lake", com=False)
    assert report.ok, report.failed
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    imu = [c for c in SENSOR_CHANNELS if c.startswith("imu.")]
    assert json.loads(row["channels"])[-10:] == imu
    assert json.loads(row["cleaning"]) == {"sensor_nonfinite_nulled": 1}
    df = lake.read_run(row["run_id"])
    assert np.isnan(df["imu.linear_acceleration.x"][5])
    assert np.isnan(df["imu.angular_velocity.y"][7])
    want = sensors["imu"][1].copy()
    want[5, 7], want[7, 5] = np.nan, np.nan
    np.testing.assert_array_equal(df[imu].to_numpy(), want)


def test_long_parquet_sensor_columns_take_each_samples_first_value(tmp_path: Path) -> None:
    recs = {
        "a": make_recording(30, base=False, seed=1),
        "b": make_recording(20, base=False, seed=2),
    }
    path = write_long_parquet(tmp_path / "long.parquet", recs, order="time")
    table = pq.read_table(path)
    run = table["run"].to_pylist()
    t = table["t_ns"].to_numpy()
    force = np.full(len(run), np.nan)
    mask = np.ones(len(run), bool)
    truth = {}
    seen: set[tuple[str, int]] = set()
    for i, (r, ti) in enumerate(zip(run, t, strict=True)):
        if (r, ti) not in seen:  # the sample's value on its first row only, null elsewhere
            seen.add((r, int(ti)))
            force[i], mask[i] = 100.0 + i, False
            truth[(r, int(ti))] = 100.0 + i
    table = table.append_column("l_foot.force.z", pa.array(force, mask=mask))
    pq.write_table(table, path)
    report = ingest_paths([path], tmp_path / "lake", com=False)
    assert report.ok, report.failed
    lake = Lake(tmp_path / "lake")
    for _, row in lake.runs().iterrows():
        assert json.loads(row["channels"])[-1] == "l_foot.force.z"
        df = lake.read_run(row["run_id"])
        want = [truth[(row["run_key"], int(x))] for x in df["t_ns"]]
        np.testing.assert_array_equal(df["l_foot.force.z"], want)


def test_a_lake_of_schema_version_1_still_reads_and_scores(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(30, base=False))
    lake = Lake(tmp_path / "lake")
    assert ingest_paths([bag], lake.path, com=False).ok
    run_id = lake.run_ids()[0]
    # Rewrite its runs/ row as version 1 wrote it: no `labels` column, schema_version 1.
    old = pq.read_table(runs_file(lake.path, run_id)).drop_columns(["labels"])
    old = old.set_column(old.schema.get_field_index("schema_version"), "schema_version",
                         pa.array([1], pa.int64()))  # fmt: skip
    pq.write_table(old, runs_file(lake.path, run_id))
    runs = lake.runs()
    assert list(runs.columns) == RUNS_SCHEMA.names
    assert runs["schema_version"].tolist() == [1]
    assert runs["labels"].isna().all()
    assert len(lake.read_run(run_id)) == 30
    assert 1 in READABLE_SCHEMA_VERSIONS
    from trajcheck.eval.engines.scores import check_compatible

    class _Det:
        lake_schema_version_ = 1
        robot_ = "atlas_like"
        channels_ = ("l_leg_kny.position",)

    check_compatible(_Det(), lake, runs)  # type: ignore[arg-type]  # no IncompatibleModelError
