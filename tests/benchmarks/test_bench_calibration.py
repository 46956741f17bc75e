"""The delivered false-alarm rates on simulated normal walks (`make bench`; tens of minutes).

Simulates normal walks (full size: 1 kHz, ~10 s, 90 channels) into a temporary lake, or uses
existing lakes, and runs the calibration study of `trajcheck calibrate` (docs/method.md §6.5):
for R = 10 and R = 20 training runs and several training sets, fit on R runs, score the held-out
normal runs, and print per R the run false-alarm rate (pooled and per fit) with its
Clopper-Pearson interval against the stated rate, per alpha the per-group sample exceedance
against the nominal alpha (min, median, max of the ratio; groups within 0.5-2x), and, with a
fault lake, the runs flagged per fault kind and fit (the dose-response at the delivered rate).

    TRAJCHECK_BENCH_CAL_LAKE=/path/lake        # training lake: its scenario=normal runs
    TRAJCHECK_BENCH_CAL_HELD_OUT=/path/lake    # score every normal run of this lake instead of
                                               # the training lake's other runs
    TRAJCHECK_BENCH_CAL_FAULTS=/path/lake      # also score these runs, counted per scenario
    TRAJCHECK_BENCH_CAL_DISJOINT=1             # disjoint training sets (blocks of one order)
    TRAJCHECK_BENCH_CAL_RUNS=40                # else: normal walks to simulate (seed ..._SEED)
    TRAJCHECK_BENCH_CAL_SIZES=10,20            # training runs per fit
    TRAJCHECK_BENCH_CAL_SEEDS=3                # training sets per size (or 4,2: one per size)
    TRAJCHECK_BENCH_CAL_OUT=study.json         # also write the study

The study of docs/benchmarks.md ("Calibration"): the shared pool of 40 training walks, 100
held-out walks and 70 fault runs, `..._DISJOINT=1 ..._SEEDS=4,2`.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

ALPHAS = (0.01, 0.001)


def _lake(tmp: Path) -> Path:
    """The lake to study: TRAJCHECK_BENCH_CAL_LAKE, or freshly simulated normal walks."""
    given = os.environ.get("TRAJCHECK_BENCH_CAL_LAKE")
    if given:
        return Path(given)
    from trajcheck.ingest import ingest_paths
    from trajcheck.simulate import simulate

    runs = int(os.environ.get("TRAJCHECK_BENCH_CAL_RUNS", "40"))
    seed = int(os.environ.get("TRAJCHECK_BENCH_CAL_SEED", "14001"))
    t0 = time.perf_counter()
    simulate("normal", runs, seed, "parquet", tmp / "src", jobs=2)
    ingest_paths([tmp / "src"], tmp / "lake", strict=True)
    print(f"\nsimulated and ingested {runs} normal walks in {time.perf_counter() - t0:.0f} s")
    return tmp / "lake"


def test_bench_calibration_study(tmp_path: Path) -> None:
    from trajcheck.core.files import write_text_atomic
    from trajcheck.core.jsonio import to_json
    from trajcheck.eval.cli.calibrate import (
        RunSelection,
        calibration_study,
        format_study,
        summarize_study,
    )

    env = os.environ.get
    sizes = [int(x) for x in env("TRAJCHECK_BENCH_CAL_SIZES", "10,20").split(",")]
    seeds = [int(x) for x in env("TRAJCHECK_BENCH_CAL_SEEDS", "3").split(",")]
    seeds = seeds * len(sizes) if len(seeds) == 1 else seeds
    held = env("TRAJCHECK_BENCH_CAL_HELD_OUT")
    faults = env("TRAJCHECK_BENCH_CAL_FAULTS")
    lake = _lake(tmp_path)
    t0 = time.perf_counter()
    fits = []
    for n_train, n_sets in zip(sizes, seeds, strict=True):
        fits += calibration_study(
            lake,
            where={"scenario": "normal"},
            sizes=[n_train],
            seeds=n_sets,
            alphas=ALPHAS,
            params={"device": env("TRAJCHECK_BENCH_DEVICE", "cpu")},
            progress=lambda line: print(f"  {line} ({time.perf_counter() - t0:.0f} s)"),
            held_out=RunSelection(held, {"scenario": "normal"}) if held else None,
            faults=RunSelection(faults, by="scenario") if faults else None,
            disjoint=env("TRAJCHECK_BENCH_CAL_DISJOINT", "0") == "1",
        )
    summary = summarize_study(fits, ALPHAS)
    print()
    print(format_study(summary))
    out = env("TRAJCHECK_BENCH_CAL_OUT")
    if out:
        record = {"summary": summary, "fits": [f.__dict__ for f in fits]}
        write_text_atomic(out, to_json(record, indent=1, sort_keys=True))
    for n_train in sizes:
        s = summary[str(n_train)]
        assert s["held_out"] > 0
        assert s["interval"][0] <= s["rate"] <= s["interval"][1]
    if not fits:
        pytest.fail("no fit ran")
