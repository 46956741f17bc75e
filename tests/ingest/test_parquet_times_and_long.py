"""Parquet times that do not fit int64 ns (issue 11 item 2) and the long layout read in batches
(item 10): the same runs as reading it whole, and memory that does not grow with the file."""

from __future__ import annotations

import json
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from ingest_inputs import lake_digest, make_recording, write_long_parquet

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.ingest import Lake, ParquetMapping, ParquetSchemaError, ingest_paths

J = len(JOINT_NAMES)
OUT = r"a value out of range "


def _wide(path: Path, t: pa.Array) -> Path:
    pq.write_table(pa.table({"t": t, "x.position": np.arange(len(t), dtype=float)}), path)
    return path


@pytest.mark.parametrize(
    ("t", "mapping", "expected"),
    [
        (pa.array([0.0, 1e12]), {}, OUT + r"\(1e\+12 s\)"),
        (pa.array([-1e12, 0.0]), {}, OUT + r"\(-1e\+12 s\)"),
        (
            pa.array([0, 2**63 + 5], pa.uint64()),
            {"time_unit": "ns"},
            OUT + r"\(9\.22\d+e\+18 ns\)",
        ),
        (
            pa.array([0, 2**62], pa.int64()),
            {},
            OUT + r"\(4\.61\d+e\+18 ns\)",
        ),
        (
            pa.array([0, 5_000_000_000_000], pa.int64()),
            {"time_unit": "ms"},
            OUT + r"\(5e\+12 ms\)",
        ),
        (pa.array([0.0, float("nan")]), {}, r"non-finite values \(NaN or Inf\)"),
        (pa.array([0, None], pa.timestamp("ms")), {}, r"1 nulls"),
        (
            pa.array([0, 2**62], pa.timestamp("us")),
            {},
            OUT + r"\(4\.61\d+e\+18 us\)",
        ),
    ],
)
def test_times_that_do_not_fit_are_an_error_naming_file_and_column(
    tmp_path: Path, t: pa.Array, mapping: dict[str, str], expected: str
) -> None:
    path = _wide(tmp_path / "times.parquet", t)
    lake = tmp_path / "lake"
    ingest_paths([_wide(tmp_path / "ok.parquet", pa.array([0.0, 0.01]))], lake, com=False)
    before = lake_digest(lake)
    # Before the fix, 1e12 s became t_ns = INT64_MIN for every sample, with exit status 0.
    with pytest.raises(
        ParquetSchemaError, match=rf"times\.parquet: time column 't' has {expected}"
    ):
        ingest_paths([path], lake, strict=True, mapping=ParquetMapping(**mapping))
    assert lake_digest(lake) == before


def test_times_near_the_limit_are_exact(tmp_path: Path) -> None:
    t_ns = np.array([4_000_000_000_000_000_000, 4_000_000_000_000_000_001])  # year 2096
    ms = np.array([1_700_000_000_123, 1_700_000_000_124])  # ints in ms: no float rounding
    pq.write_table(pa.table({"t_ns": t_ns, "x.position": [1.0, 2.0]}), tmp_path / "a.parquet")
    pq.write_table(pa.table({"ms": ms, "x.position": [1.0, 2.0]}), tmp_path / "b.parquet")
    lake = Lake(tmp_path / "lake")
    ingest_paths([tmp_path / "a.parquet"], lake, com=False)
    ingest_paths(
        [tmp_path / "b.parquet"], lake, com=False, mapping=ParquetMapping(time="ms", time_unit="ms")
    )
    got = sorted(lake.read_run(i)["t_ns"].tolist() for i in lake.run_ids())
    assert got == sorted([t_ns.tolist(), (ms * 1_000_000).tolist()])


def test_long_times_out_of_range_fail_before_anything_is_staged(tmp_path: Path) -> None:
    rec = make_recording(20)
    path = write_long_parquet(tmp_path / "long.parquet", {"a": rec, "b": make_recording(5)})
    table = pq.read_table(path)
    t = table["t_ns"].to_numpy().copy()
    t[-1] = 2**62 + 1  # the very last row, of the second run
    pq.write_table(table.set_column(1, "t_ns", pa.array(t)), path)
    with pytest.raises(ParquetSchemaError, match=r"long\.parquet: time column 't_ns' has a value"):
        ingest_paths([path], tmp_path / "lake", strict=True, com=False)
    assert Lake(tmp_path / "lake").runs().empty
    assert not (tmp_path / "lake" / "_staging").exists()  # the scan failed: nothing staged


# -- long layout in batches ----------------------------------------------------------------------


def _runs(lake: Lake) -> dict[str, pd.DataFrame]:
    return {row.run_key: lake.read_run(row.run_id) for row in lake.runs().itertuples(index=False)}


@pytest.mark.parametrize("order", ["time", "run", "joint"])
def test_long_runs_in_small_batches_equal_the_recordings(tmp_path: Path, order: str) -> None:
    recs = {"a": make_recording(300, seed=1), "b": make_recording(170, seed=2)}
    path = write_long_parquet(tmp_path / "long.parquet", recs, order=order, row_group_size=1000)
    lake = Lake(tmp_path / "lake")
    report = ingest_paths([path], lake, com=False, rows_per_piece=7)  # 7 samples = 210 rows
    assert report.ok, report.failed
    got = _runs(lake)
    assert sorted(got) == ["a", "b"]
    for key, rec in recs.items():
        df = got[key]
        np.testing.assert_array_equal(df["t_ns"].to_numpy(), rec.t_ns)
        for j, name in enumerate(JOINT_NAMES):
            np.testing.assert_array_equal(df[f"{name}.position"].to_numpy(), rec.pos[:, j])
            np.testing.assert_array_equal(df[f"{name}.effort"].to_numpy(), rec.eff[:, j])
    runs = lake.runs().set_index("run_key")
    assert runs.loc["a", "n_samples"] == 300
    assert runs.loc["b", "n_samples"] == 170
    assert (runs["n_dropped"] == 0).all()


def test_duplicate_rows_across_a_batch_boundary_are_counted_once(tmp_path: Path) -> None:
    rec = make_recording(40)
    path = write_long_parquet(tmp_path / "long.parquet", {"a": rec})
    table = pq.read_table(path)
    k = 9 * J + 3  # a row of sample 9; copy it, and a conflicting version of another
    dup = table.slice(k, 1)
    other = table.slice(k + 1, 1)
    other = other.set_column(3, "position", pa.array([123.0]))
    rows = [table.slice(0, k + 2), dup, other, table.slice(k + 2)]
    pq.write_table(pa.concat_tables(rows), path, row_group_size=J * 9 + 4)  # split sample 9
    lake = Lake(tmp_path / "lake")
    ingest_paths([path], lake, com=False, rows_per_piece=3)
    row = lake.runs().iloc[0]
    assert row["n_samples"] == 40
    assert json.loads(row["dropped_reasons"]) == {
        "conflicting_duplicate_dropped": 1,
        "duplicates_dropped": 1,
    }
    df = lake.read_run(row["run_id"])
    np.testing.assert_array_equal(df[f"{JOINT_NAMES[4]}.position"], rec.pos[:, 4])  # first kept


def test_a_long_file_without_rows_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "empty.parquet"
    empty = {"run": pa.array([], pa.string()), "t": pa.array([], pa.float64())}
    empty |= {"joint": pa.array([], pa.string()), "position": pa.array([], pa.float64())}
    pq.write_table(pa.table(empty), path)
    # Before the fix: "skipped", no run, exit status 0.
    with pytest.raises(ParquetSchemaError, match=r"empty\.parquet: long Parquet has no rows"):
        ingest_paths([path], tmp_path / "lake", strict=True)


def test_long_value_columns_must_be_numbers(tmp_path: Path) -> None:
    path = tmp_path / "text.parquet"
    pd.DataFrame({"run": ["a"], "t": [0.0], "joint": ["x"], "position": ["1.0"]}).to_parquet(path)
    # Before the fix: pyarrow's ArrowInvalid and a traceback.
    with pytest.raises(ParquetSchemaError, match=r"column 'position' has type (large_)?string"):
        ingest_paths([path], tmp_path / "lake", strict=True)


def _peak(path: Path, lake: Path) -> int:
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    report = ingest_paths([path], lake, com=False, rows_per_piece=100)
    assert report.ok
    return tracemalloc.get_traced_memory()[1] - base


def test_long_parquet_memory_stays_flat_in_the_size_of_the_file(tmp_path: Path) -> None:
    files = {
        n: write_long_parquet(
            tmp_path / f"long{n}.parquet",
            {"a": make_recording(n, base=False, seed=n)},
            row_group_size=20_000,
        )
        for n in (200, 3000, 12000)
    }
    ingest_paths([files[200]], tmp_path / "warm", com=False)  # imports and caches, untraced
    tracemalloc.start()
    try:
        peaks = [_peak(files[n], tmp_path / f"lake{n}") for n in (3000, 12000)]
    finally:
        tracemalloc.stop()
    # Four times the file (90k -> 360k rows), well under 1.5 times the peak: batches set the
    # memory (measured: 2.5 -> 3.0 MB traced). Reading the whole file (before the fix) took 4x.
    assert peaks[1] < 1.5 * peaks[0], peaks
