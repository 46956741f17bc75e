"""`trajcheck fit` on 10 full-size normal walks against one scipy smoothing-spline call.

The lake: 10 simulated normal walks (1 kHz, ~10 s, 90 channels; simulated and ingested here,
about 1.5 min, or TRAJCHECK_BENCH_FIT_LAKE=/path/lake with scenario=normal runs). In one
process, after a warm-up fit on short runs (numba's compiled loops load once):

- the peer: `scipy.interpolate.make_smoothing_spline` over every channel at once on the pooled
  samples (standardised; samples at one time merged into one of weight = their count, as
  trajcheck's knots do; then times at least 10 us apart, as scipy needs), fixed lam, best of 3;
- `fit_lake` (what `trajcheck fit` runs): registration, the exact per-channel-GCV fit, the
  residual statistics and the ten leave-one-run-out refits and scorings, best of 2
  (TRAJCHECK_BENCH_FIT_REPEAT); its model
  part (`fit_runs` and the refits, `RunsFit.curve_without`) is timed inside the same calls;
- peak resident memory of the process (goal < 2 GB);
- with TRAJCHECK_BENCH_FIT_BINNED=1 (default), the same fit with knots="auto" (binned cells,
  the detector's previous default): the largest curve difference in standardised units and
  the leave-one-out run statistics of both.

Goal (issue 13): the whole fit, leave-one-out included, <= 10x the scipy call.
"""

from __future__ import annotations

import os
import resource
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from trajcheck.eval.engines.local import fit_lake

WHERE = {"scenario": "normal"}


def _lake(tmp: Path) -> Path:
    given = os.environ.get("TRAJCHECK_BENCH_FIT_LAKE")
    if given:
        return Path(given)
    from trajcheck.ingest import ingest_paths
    from trajcheck.simulate import simulate

    t0 = time.perf_counter()
    simulate("normal", 10, 13001, "parquet", tmp / "src", jobs=2)
    ingest_paths([tmp / "src"], tmp / "lake", strict=True)
    print(f"\nsimulated and ingested 10 normal walks in {time.perf_counter() - t0:.0f} s")
    return tmp / "lake"


def _pooled(lake: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """Every channel's samples of every run, pooled and standardised: (t, Y, weights, run
    sizes); samples at the same time merged (weight = count), then kept 10 us apart."""
    from trajcheck.eval.detect.groups import is_channel
    from trajcheck.eval.engines.local import as_lake, select_runs

    lk = as_lake(lake)
    ids = list(select_runs(lk, WHERE)["run_id"])
    channels = [c for c in lk.channels(ids) if is_channel(c)]
    ts, ys, sizes = [], [], []
    for _, df in lk.iter_runs(ids, columns=channels):
        ts.append(df["t"].to_numpy(dtype=np.float64))
        ys.append(df[channels].to_numpy(dtype=np.float64, na_value=np.nan))
        sizes.append(len(df))
    t, Y = np.concatenate(ts), np.concatenate(ys)
    Y = np.where(np.isnan(Y), np.nanmean(Y, 0), Y)
    sd = Y.std(0)
    Y = (Y - Y.mean(0)) / np.where(sd > 0, sd, 1.0)
    # Runs on the same 1 kHz clock put samples within float rounding of each other: merged.
    t, inverse, w = np.unique(np.round(t, 6), return_inverse=True, return_counts=True)
    sums = np.zeros((t.shape[0], Y.shape[1]))
    np.add.at(sums, inverse.reshape(-1), Y)
    Y = sums / w[:, None]
    keep = np.concatenate([[True], np.diff(t) >= 1e-5])
    return t[keep], np.ascontiguousarray(Y[keep]), w[keep].astype(np.float64), sizes


@contextmanager
def _timed(totals: dict[str, float]):
    """Time fit_runs and the leave-one-out curves (RunsFit.curve_without) inside the fit."""
    import trajcheck.model as model
    from trajcheck.model.registration import RunsFit

    fit_runs, refit = model.fit_runs, RunsFit.curve_without

    def timed(fn, key):
        def inner(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                totals[key] = totals.get(key, 0.0) + time.perf_counter() - start

        return inner

    model.fit_runs = timed(fit_runs, "fit_runs")
    RunsFit.curve_without = timed(refit, "refits")
    try:
        yield
    finally:
        model.fit_runs, RunsFit.curve_without = fit_runs, refit


def _fit(lake: Path, **params):
    totals: dict[str, float] = {}
    with _timed(totals):
        start, cpu = time.perf_counter(), time.process_time()
        det = fit_lake(lake, where=WHERE, device="cpu", **params)
        totals["fit"] = time.perf_counter() - start
        totals["fit_cpu"] = time.process_time() - cpu
    return det, totals


def test_bench_fit_vs_scipy(tmp_path: Path) -> None:
    lake = _lake(tmp_path)
    t, Y, w, sizes = _pooled(lake)
    from trajcheck.model import SmoothingSpline

    SmoothingSpline(rho="auto", device="cpu").fit(t[:300], Y[:300])  # compiled loops load once
    print(f"\n{len(sizes)} runs ({min(sizes)}-{max(sizes)} samples), {Y.shape[1]} channels, "
          f"{t.shape[0]} distinct pooled times ({int(w.sum())} samples), "
          f"load {os.getloadavg()[0]:.1f}")  # fmt: skip
    scipy_s = scipy_cpu = np.inf
    for _ in range(3):
        start, cpu = time.perf_counter(), time.process_time()
        make_smoothing_spline(t, Y, w=w, lam=3e-4)
        scipy_s = min(scipy_s, time.perf_counter() - start)
        scipy_cpu = min(scipy_cpu, time.process_time() - cpu)
    rss_peer = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    best: dict[str, float] | None = None
    for _ in range(int(os.environ.get("TRAJCHECK_BENCH_FIT_REPEAT", "2"))):
        det, totals = _fit(lake)
        if best is None or totals["fit"] < best["fit"]:
            best = totals
    assert best is not None
    model_s = best.get("fit_runs", 0.0) + best.get("refits", 0.0)
    reg = det.fitted_on_.get("registration", {})
    print(
        f"scipy make_smoothing_spline, all channels, pooled: {scipy_s:.2f} s\n"
        f"trajcheck fit (exact, LOO included): {best['fit']:.1f} s = "
        f"{best['fit'] / scipy_s:.1f}x scipy (goal <= 10x); model part {model_s:.1f} s = "
        f"{model_s / scipy_s:.1f}x (fit_runs {best.get('fit_runs', 0):.1f} s, 10 refits "
        f"{best.get('refits', 0):.1f} s); the rest (projection, residual statistics, the "
        f"leave-one-out scoring) {best['fit'] - model_s:.1f} s; registration {reg}"
    )
    # CPU seconds of this process (all its threads): less moved by other processes' load than
    # wall time on a shared machine.
    print(f"CPU time: scipy {scipy_cpu:.2f} s, fit {best['fit_cpu']:.1f} s = "
          f"{best['fit_cpu'] / scipy_cpu:.1f}x")  # fmt: skip
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"peak RSS of the process: {rss:.0f} MB (goal < 2048 MB; {rss_peer:.0f} MB before the "
          "fit, with the data and scipy's fits)")  # fmt: skip
    print(f"LOO run statistics (window, whole run): {np.round(det.loo_statistics_, 3).tolist()}")
    if os.environ.get("TRAJCHECK_BENCH_FIT_BINNED", "1") == "1":
        binned, totals = _fit(lake, knots="auto")
        gap = (det.curve_.value - binned.curve_.value).abs().max()
        print(
            f'knots="auto" (binned): {totals["fit"]:.1f} s; curve differs from the exact one '
            f"by at most {float(gap):.2e} standardised units; LOO statistics "
            f"{np.round(binned.loo_statistics_, 3).tolist()}"
        )
    if not np.isfinite(det.thresholds_).all():
        pytest.fail("the fit gave no finite thresholds")
