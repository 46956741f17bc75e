"""Idempotent, atomic, concurrent-safe ingests; bounded pieces give the same lake."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from ingest_inputs import js_raw, make_recording, write_bag

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.ingest import Lake, ingest_paths

PY = sys.executable
HERE = Path(__file__).parent


def _files(lake: Path) -> list[str]:
    return sorted(
        str(p.relative_to(lake)) for p in lake.rglob("*") if p.is_file() and "_locks" not in p.parts
    )


def test_same_content_is_ingested_once(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros2-mcap", make_recording(40))
    first = ingest_paths([bag], tmp_path / "lake", com=False)
    before = _files(tmp_path / "lake")
    again = ingest_paths([bag], tmp_path / "lake", com=False)
    assert [r.status for r in again.results] == ["skipped"]
    assert again.results[0].run_ids == first.results[0].run_ids
    copy = tmp_path / "copy"
    os.rename(bag, copy)  # the same bytes elsewhere are the same run
    assert ingest_paths([copy], tmp_path / "lake", com=False).results[0].status == "skipped"
    assert _files(tmp_path / "lake") == before


def test_a_lake_inside_the_sources_is_not_ingested_again(tmp_path: Path) -> None:
    write_bag(tmp_path / "run", "ros1", make_recording(10))
    first = ingest_paths([tmp_path], tmp_path / "lake", com=False)
    assert len(first.added) == 1
    again = ingest_paths([tmp_path], tmp_path / "lake", com=False)
    assert [r.status for r in again.results] == ["skipped"]
    assert len(Lake(tmp_path / "lake").runs()) == 1


def _child(lake: Path, bag: Path, stage: str) -> subprocess.CompletedProcess[str]:
    code = textwrap.dedent(f"""
        import os
        from trajcheck.ingest import ingest_paths
        def hook(stage):
            if stage == {stage!r}:
                os._exit(9)  # as abrupt as a kill: no cleanup, no finally
        ingest_paths([{str(bag)!r}], {str(lake)!r}, com=False, commit_hook=hook)
    """)
    return subprocess.run([PY, "-c", code], capture_output=True, text=True, check=False)


@pytest.mark.parametrize("stage", ["before_samples_rename", "before_runs_rename"])
def test_a_killed_ingest_leaves_no_run_and_a_rerun_completes(tmp_path: Path, stage: str) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(30))
    lake = tmp_path / "lake"
    assert _child(lake, bag, stage).returncode == 9
    assert Lake(lake).runs().empty
    assert Lake(lake).run_ids() == []
    report = ingest_paths([bag], lake, com=False)
    assert [r.status for r in report.results] == ["added"]
    run_id = report.results[0].run_ids[0]
    assert len(Lake(lake).read_run(run_id)) == 30
    # The killed ingest's staging folder and any uncommitted samples are gone.
    assert not any((lake / "_staging").iterdir())
    assert [p.name for p in (lake / "samples").iterdir()] == [f"run_id={run_id}"]
    assert len(pd.read_parquet(lake / "samples")) == 30


def _hive_run_ids(lake: Path) -> set[str]:
    """Run ids a plain Hive reader of LAKE/samples sees (pyarrow, as pandas reads it)."""
    import pyarrow.dataset as ds

    if not (lake / "samples").is_dir():
        return set()
    table = ds.dataset(lake / "samples", partitioning="hive", format="parquet").to_table()
    return set(table.column("run_id").to_pylist()) if table.num_rows else set()


def test_hive_readers_never_see_a_run_that_runs_does_not_have(tmp_path: Path) -> None:
    old = write_bag(tmp_path / "old", "ros1", make_recording(12, seed=2))
    bag = write_bag(tmp_path / "run", "ros1", make_recording(30))
    lake = tmp_path / "lake"
    ingest_paths([old], lake, com=False)
    seen: dict[str, tuple[set[str], set[str], int]] = {}

    def hook(stage: str) -> None:
        committed = set(Lake(lake).run_ids())
        rows = sum(len(Lake(lake).read_run(i)) for i in committed)
        seen[stage] = (_hive_run_ids(lake), committed, rows)

    report = ingest_paths([bag], lake, com=False, commit_hook=hook)
    new = report.results[0].run_ids[0]
    old_id = Lake(lake).runs().query("n_samples == 12")["run_id"].item()
    # Before the fix the samples were renamed into samples/ before runs/ had the run.
    assert seen == {
        "before_samples_rename": ({old_id}, {old_id}, 12),
        "before_runs_rename": ({old_id}, {old_id}, 12),
        "before_samples_publish": ({old_id}, {old_id, new}, 42),  # read from _staging/
    }
    assert _hive_run_ids(lake) == {old_id, new}


def test_a_kill_after_the_commit_keeps_the_run_and_the_next_ingest_publishes_it(
    tmp_path: Path,
) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(30))
    lake = tmp_path / "lake"
    assert _child(lake, bag, "before_samples_publish").returncode == 9
    (run_id,) = Lake(lake).run_ids()  # committed: runs/ has it ...
    assert len(Lake(lake).read_run(run_id)) == 30  # ... and its samples read from _staging/
    assert _hive_run_ids(lake) == set()  # not yet in samples/
    clean = tmp_path / "clean"
    ingest_paths([bag], clean, com=False)
    report = ingest_paths([bag], lake, com=False)  # sweeps first: finishes the rename
    assert [r.status for r in report.results] == ["skipped"]
    assert _hive_run_ids(lake) == {run_id}
    assert [p.name for p in (lake / "_staging").iterdir()] == []
    for part in sorted((clean / "samples").rglob("*.parquet")):
        rel = part.relative_to(clean)
        assert (lake / rel).read_bytes() == part.read_bytes(), rel
    pd.testing.assert_frame_equal(Lake(lake).read_run(run_id), Lake(clean).read_run(run_id))


def test_two_ingests_of_different_files_at_once(tmp_path: Path) -> None:
    bags = [
        write_bag(tmp_path / f"run{i}", "ros2-sqlite3", make_recording(300, seed=i))
        for i in range(4)
    ]
    lake = tmp_path / "lake"
    code = (
        "import sys; from trajcheck.ingest import ingest_paths; "
        "r = ingest_paths(sys.argv[2:], sys.argv[1], com=False); sys.exit(0 if r.ok else 1)"
    )
    procs = [
        subprocess.Popen([PY, "-c", code, str(lake), str(bags[i]), str(bags[i + 2])])
        for i in range(2)
    ]
    assert [p.wait() for p in procs] == [0, 0]
    runs = Lake(lake).runs()
    assert len(runs) == 4
    assert sorted(runs["n_samples"]) == [300] * 4
    assert len(pd.read_parquet(lake / "samples")) == 1200


def test_small_pieces_give_the_same_run_even_with_stamps_out_of_order(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    J = len(JOINT_NAMES)
    n = 500
    stamps = np.arange(n) * 1_000_000 + 1_000_000
    order = np.argsort(np.arange(n) + rng.normal(0, 40, n))  # far out of order
    raws = []
    for k, i in enumerate(order):
        raws.append(
            (
                int(10_000_000 + k),
                js_raw(
                    "ros1",
                    int(stamps[i]),
                    JOINT_NAMES,
                    np.full(J, float(i)),
                    np.zeros(J),
                    np.zeros(J),
                ),
            )
        )
    raws.append(raws[100])  # an exact duplicate, far from its twin in time order
    bag = write_bag(tmp_path / "run", "ros1", make_recording(1, base=False), raws=raws)
    ref = ingest_paths([bag], tmp_path / "big", com=False)
    small = ingest_paths([bag], tmp_path / "small", com=False, rows_per_piece=64)
    a = Lake(tmp_path / "big").read_run(ref.results[0].run_ids[0])
    b = Lake(tmp_path / "small").read_run(small.results[0].run_ids[0])
    pd.testing.assert_frame_equal(a, b)
    assert a["t_ns"].tolist() == stamps.tolist()
    assert a[f"{JOINT_NAMES[0]}.position"].tolist() == list(range(n))
    row = Lake(tmp_path / "small").runs().iloc[0]
    assert row["n_dropped"] == 1
    assert row["rate_hz_median"] == pytest.approx(1000.0)


def test_jittered_stamps_give_pieces_that_do_not_overlap(tmp_path: Path) -> None:
    rec = make_recording(1000, 1000.0, base=False)
    rng = np.random.default_rng(2)
    rec.t_ns = rec.t_ns + rng.integers(-2_000_000, 2_000_000, rec.t_ns.size)  # > 1 interval
    bag = write_bag(tmp_path / "run", "ros2-mcap", rec)
    report = ingest_paths([bag], tmp_path / "lake", com=False, rows_per_piece=128)
    parts = sorted((tmp_path / "lake" / "samples").rglob("*.parquet"))
    assert len(parts) >= 6
    df = Lake(tmp_path / "lake").read_run(report.results[0].run_ids[0])
    assert df["t_ns"].tolist() == sorted(rec.t_ns.tolist())
    whole = pd.read_parquet(parts[0].parent)
    assert whole["t_ns"].is_monotonic_increasing  # parts in name order are in time order


def test_memory_stays_flat_in_the_size_of_the_bag(tmp_path: Path) -> None:
    import tracemalloc

    bags = {
        n: write_bag(tmp_path / f"run{n}", "ros2-mcap", make_recording(n, base=False))
        for n in (100, 1000, 4000)
    }
    ingest_paths([bags[100]], tmp_path / "warm", com=False)  # imports and caches, untraced
    peaks = []
    tracemalloc.start()
    try:
        for n in (1000, 4000):
            tracemalloc.reset_peak()
            base = tracemalloc.get_traced_memory()[0]
            ingest_paths([bags[n]], tmp_path / f"lake{n}", com=False, rows_per_piece=250)
            peaks.append(tracemalloc.get_traced_memory()[1] - base)
    finally:
        tracemalloc.stop()
    # Four times the bag, well under twice the peak: pieces, not the bag, set the memory.
    assert peaks[1] < 1.5 * peaks[0], peaks
