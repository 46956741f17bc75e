"""trajcheck against the baselines on the paper's data set (`make bench`; minutes, not seconds).

Runs `trajcheck compare` on the recipe (default `paper`, the demo's data set, reusing the
demo's work folder so the simulation is shared), prints the comparison and the dose-response
tables, and the time each method took relative to trajcheck's own fit + score in this process.

    TRAJCHECK_BENCH_RECIPE=paper TRAJCHECK_BENCH_WORK=demo-out make bench
    TRAJCHECK_BENCH_DOSE=0 ...   # skip the dose-response runs (80 more simulated walks)
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

pytest.importorskip("stumpy")
pytest.importorskip("dtw")
pytest.importorskip("pyod")


def test_bench_compare_trajcheck_against_the_baselines() -> None:
    from trajcheck.eval.baselines.compare import run_baseline
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.engines.local import fit_lake
    from trajcheck.eval.experiment import load_recipe, run_compare
    from trajcheck.ingest import Lake

    recipe = load_recipe(os.environ.get("TRAJCHECK_BENCH_RECIPE", "paper"))
    work = Path(os.environ.get("TRAJCHECK_BENCH_WORK", "demo-out"))
    dose = os.environ.get("TRAJCHECK_BENCH_DOSE", "1") != "0"
    jobs = int(os.environ.get("TRAJCHECK_BENCH_JOBS", "2"))
    result = run_compare(recipe, work, dose=dose, jobs=jobs, show_progress=False)
    print()
    print(result.markdown.read_text())

    # Timing: each method fitted on the same training runs and scoring the same test runs,
    # measured here one after the other, against trajcheck's fit + score.
    exp = result.experiment
    detector = Detector.load(exp.model)
    test_lake = Lake(exp.test_lake)
    t0 = time.perf_counter()
    fitted = fit_lake(exp.train_lake, **dict(recipe.detector))
    for _, df in test_lake.iter_runs(exp.test_ids, columns=fitted.channels_):
        fitted.score(df.assign(run_id="x"))
    ours = time.perf_counter() - t0
    print(f"trajcheck fit + score: {ours:.1f} s (1.00x)")
    for name in ("stumpy-mp", "dtw-nn", "pyod-lof"):
        t0 = time.perf_counter()
        run_baseline(
            name,
            Lake(exp.train_lake),
            exp.train_ids,
            test_lake,
            exp.test_ids,
            detector.channels_,
            detector_params=detector.get_params(),
        )
        took = time.perf_counter() - t0
        print(f"{name} fit (with LOO calibration) + score: {took:.1f} s ({took / ours:.2f}x)")
    assert set(result.summaries) == {"trajcheck", "stumpy-mp", "dtw-nn", "pyod-lof"}
