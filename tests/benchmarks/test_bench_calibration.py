"""The delivered false-alarm rates on simulated normal walks (`make bench`; tens of minutes).

Simulates normal walks (full size: 1 kHz, ~10 s, 90 channels) into a temporary lake, or uses
an existing lake of normal runs, and runs the calibration study of `trajcheck calibrate`
(docs/method.md §6.5): for R = 10 and R = 20 training runs and several training seeds, fit on
R runs, score every other normal run, and print per R the run false-alarm rate with its
Clopper-Pearson interval against the stated rate, and per alpha the per-group sample
exceedance against the nominal alpha (min, median, max of the ratio; groups within 0.5-2x).

    TRAJCHECK_BENCH_CAL_LAKE=/path/lake   # a lake whose scenario=normal runs to use
    TRAJCHECK_BENCH_CAL_RUNS=40           # else: normal walks to simulate (seed ..._SEED)
    TRAJCHECK_BENCH_CAL_SIZES=10,20       # training runs per fit
    TRAJCHECK_BENCH_CAL_SEEDS=3           # training sets per size
    TRAJCHECK_BENCH_CAL_OUT=study.json    # also write the study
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
    from trajcheck.eval.cli.calibrate import calibration_study, format_study, summarize_study

    sizes = [int(x) for x in os.environ.get("TRAJCHECK_BENCH_CAL_SIZES", "10,20").split(",")]
    seeds = int(os.environ.get("TRAJCHECK_BENCH_CAL_SEEDS", "3"))
    lake = _lake(tmp_path)
    t0 = time.perf_counter()
    fits = calibration_study(
        lake,
        where={"scenario": "normal"},
        sizes=sizes,
        seeds=seeds,
        alphas=ALPHAS,
        params={"device": os.environ.get("TRAJCHECK_BENCH_DEVICE", "cpu")},
        progress=lambda line: print(f"  {line} ({time.perf_counter() - t0:.0f} s)"),
    )
    summary = summarize_study(fits, ALPHAS)
    print()
    print(format_study(summary))
    out = os.environ.get("TRAJCHECK_BENCH_CAL_OUT")
    if out:
        record = {"summary": summary, "fits": [f.__dict__ for f in fits]}
        write_text_atomic(out, to_json(record, indent=1, sort_keys=True))
    for n_train in sizes:
        s = summary[str(n_train)]
        assert s["held_out"] > 0
        assert s["interval"][0] <= s["rate"] <= s["interval"][1]
    if not fits:
        pytest.fail("no fit ran")
