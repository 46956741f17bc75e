"""CSV logs, wide and long, through the command line: time units, streaming, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from ingest_inputs import lake_digest, make_recording
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.ingest import Lake, csv_source

runner = CliRunner()
NAMES = ("hip", "knee")


def _ingest(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, ["ingest", *args])
    return result.exit_code, result.output


def _wide(path: Path, n: int = 200, *, time: str = "t", unit: str = "s", seed: int = 1):  # type: ignore[no-untyped-def]
    rec = make_recording(n, base=False, names=NAMES, seed=seed, t0_ns=1_000_000_000)
    scale = {"s": 1e-9, "ms": 1e-6, "us": 1e-3, "ns": 1}[unit]
    t = rec.t_ns * scale if unit == "s" else np.round(rec.t_ns * scale).astype(np.int64)
    cols = {time: t}
    for j, name in enumerate(NAMES):
        cols[f"{name}.position"] = rec.pos[:, j]
        cols[f"{name}.effort"] = rec.eff[:, j]
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.17g")
    return rec, (
        np.round(t / scale).astype(np.int64) if unit != "s" else np.round(t * 1e9).astype(np.int64)
    )


@pytest.mark.parametrize(
    ("time", "unit", "how"),
    [
        ("t", "s", "in s (from its median interval, 0.002"),
        ("t", "ms", "in ms (from its median interval, 2"),
        ("t", "us", "in us (from its median interval, 20"),
        ("time", "ns", "in ns (from its median interval, 2.0"),
        ("stamp_us", "us", "in us (from its name)"),
    ],
)
def test_wide_csv_time_units_are_detected_and_said(
    tmp_path: Path, time: str, unit: str, how: str
) -> None:
    path = tmp_path / "log.csv"
    rec, t_ns = _wide(path, time=time, unit=unit)
    args = ["--time-column", time] if time != "t" else []
    code, out = _ingest(str(path), "--lake", str(tmp_path / "lake"), *args)
    assert code == 0, out
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert row["format"] == "csv-wide"
    assert f"time column {time!r} {how}" in row["notes"]
    df = lake.read_run(row["run_id"])
    np.testing.assert_array_equal(df["t_ns"], t_ns)
    np.testing.assert_array_equal(df["knee.position"], rec.pos[:, 1])
    assert df["knee.velocity"].isna().all()


def test_a_declared_unit_wins_and_is_said(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    _, t_ns = _wide(path, unit="ms")
    code, out = _ingest(str(path), "--lake", str(tmp_path / "l"), "--time-unit", "ms")
    assert code == 0, out
    row = Lake(tmp_path / "l").runs().iloc[0]
    assert "time column 't': given" in row["notes"]
    np.testing.assert_array_equal(Lake(tmp_path / "l").read_run(row["run_id"])["t_ns"], t_ns)


def test_long_csv_with_two_runs(tmp_path: Path) -> None:
    recs = {"a": make_recording(40, base=False, names=NAMES, seed=1),
            "b": make_recording(30, base=False, names=NAMES, seed=2)}  # fmt: skip
    rows = [
        {"run": key, "t_ns": int(rec.t_ns[i]), "joint": name, "position": rec.pos[i, j],
         "velocity": rec.vel[i, j]}
        for i in range(40) for key, rec in recs.items() if i < len(rec.t_ns)
        for j, name in enumerate(NAMES)
    ]  # fmt: skip
    path = tmp_path / "long.csv"
    pd.DataFrame(rows).to_csv(path, index=False, float_format="%.17g")
    code, out = _ingest(str(path), "--lake", str(tmp_path / "lake"))
    assert code == 0, out
    lake = Lake(tmp_path / "lake")
    runs = lake.runs().set_index("run_key")
    assert set(runs["format"]) == {"csv-long"}
    for key, rec in recs.items():
        df = lake.read_run(runs.loc[key, "run_id"])
        np.testing.assert_array_equal(df["t_ns"], rec.t_ns)
        np.testing.assert_array_equal(df["hip.velocity"], rec.vel[:, 0])
        assert df["hip.effort"].isna().all()


def test_csv_is_read_block_by_block(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(csv_source, "BLOCK_BYTES", 8192)
    path = tmp_path / "log.csv"
    rec, t_ns = _wide(path, n=3000)
    assert path.stat().st_size > 30 * 8192
    code, out = _ingest(str(path), "--lake", str(tmp_path / "lake"))
    assert code == 0, out
    lake = Lake(tmp_path / "lake")
    run_id = lake.run_ids()[0]
    parts = list((tmp_path / "lake" / "samples" / f"run_id={run_id}").glob("part-*.parquet"))
    assert len(parts) > 30  # one piece per block: memory holds a block, not the file
    df = lake.read_run(run_id)
    np.testing.assert_array_equal(df["t_ns"], t_ns)
    np.testing.assert_array_equal(df["hip.effort"], rec.eff[:, 0])


def test_malformed_rows_are_dropped_and_counted(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    _wide(path, n=50)
    lines = path.read_text().splitlines()
    lines[10] += ",9.9"  # one field too many
    lines[20] = lines[20].rsplit(",", 1)[0]  # one too few
    path.write_text("\n".join(lines) + "\n")
    code, out = _ingest(str(path), "--lake", str(tmp_path / "lake"))
    assert code == 0, out
    row = Lake(tmp_path / "lake").runs().iloc[0]
    assert row["n_samples"] == 48
    assert json.loads(row["dropped_reasons"]) == {"csv_malformed_row_dropped": 2}


def _field(line: str, k: int, value: str) -> str:
    fields = line.split(",")
    fields[k] = value
    return ",".join(fields)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda ls: ls[:1], "the CSV file has no data rows"),
        (lambda ls: [*ls[:2], _field(ls[2], 1, "abc"), *ls[3:]], "column 'hip.position' has type"),
        (
            lambda ls: [*ls[:30], _field(ls[30], 1, "abc"), *ls[31:]],
            "cannot read CSV data: In CSV column #1: CSV conversion error to double: "
            "invalid value 'abc'",
        ),
        (lambda ls: [*ls[:5], _field(ls[5], 0, ""), *ls[6:]], "time column 't' has 1 nulls"),
        (
            lambda ls: [ls[0], *(_field(r, 0, str(i * 500_000_000)) for i, r in enumerate(ls[1:]))],
            "cannot tell the unit of time column 't' (median interval 5e+08); give --time-unit",
        ),
    ],
    ids=["header-only", "text-in-first-block", "text-in-later-block", "null-time", "unit-unknown"],
)
def test_bad_csv_is_one_line_naming_the_file_and_loses_nothing(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    edit,  # type: ignore[no-untyped-def]
    message: str,
) -> None:
    monkeypatch.setattr(csv_source, "BLOCK_BYTES", 1024)  # row 30 is in a later block
    good = tmp_path / "good.csv"
    _wide(good, n=40, seed=3)
    lake = tmp_path / "lake"
    assert _ingest(str(good), "--lake", str(lake))[0] == 0
    before = lake_digest(lake)
    bad = tmp_path / "bad.csv"
    _wide(bad, n=40)
    bad.write_text("\n".join(edit(bad.read_text().splitlines())) + "\n")
    code, out = _ingest(str(bad), str(good), "--lake", str(lake))
    assert code == 1
    errors = [line for line in out.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1
    assert errors[0].startswith(f"Error: {bad}: ")
    assert message in errors[0]
    assert "0 added, 1 skipped (already in the lake), 1 failed" in out
    assert lake_digest(lake) == before
