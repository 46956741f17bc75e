"""Model speed and accuracy: the exact O(N) spline against scipy, and against 40 digits.

`test_bench_model_vs_scipy`: 96 channels of 10 runs x 10 s at 1 kHz with 30 % dropouts (~60k
pooled samples per channel, sharing timestamps). The peer is
`scipy.interpolate.make_smoothing_spline` on the same samples in the same process (one banded
solve for all channels); it is a speed peer, not an oracle. Prints the time ratio of the exact
path (knots=None, the state-space smoother, fixed rho; goal <= 0.5x scipy), the deviation from
scipy in units of each channel's standard deviation, GCV per channel on the exact path, the
binned path, fit_runs with registration, the ten leave-one-run-out refits
(`RunsFit.refit_without`) in units of one scipy call, and the peak resident memory (goal
< 2 GB).

`test_bench_exact_100k_vs_40_digits`: ~100k pooled irregular samples (near-ties of 0.1 us
included) with random weights, order 2, against a 40-digit Reinsch solve (goal <= 1e-8
relative; takes a minute, most of it in mpmath).

Run with `make bench`.
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.interpolate import make_smoothing_spline

from trajcheck.model import SmoothingSpline, fit_runs
from trajcheck.model.synthetic import make_runs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "model"))
from model_oracles import reinsch_values

RUNS, CHANNELS, SECONDS, RATE, RHO = 10, 96, 10.0, 1000.0, 3e-4


def _best_of(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


@pytest.mark.parametrize("threads", [0, 1], ids=["default-threads", "1-thread"])
def test_bench_model_vs_scipy(threads: int) -> None:
    # On a shared, oversubscribed machine torch's OpenMP threads can thrash (an eigh that
    # takes 0.6 s on one thread took 10 s on two); both settings are measured and printed.
    # The state-space passes themselves run on one thread (numba) either way.
    previous = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        _run()
    finally:
        torch.set_num_threads(previous)


def _run() -> None:
    data = make_runs(
        RUNS, n_channels=CHANNELS, duration_s=SECONDS, rates_hz=(RATE, RATE), dropout=0.3, seed=11
    )
    # scipy needs strictly increasing times and loses accuracy on near-ties (see
    # tests/model/test_binned.py): both sides get the samples at least 10 us apart.
    t, Y = data.pooled(min_gap_s=1e-5)
    Y = np.ascontiguousarray(Y)
    start = time.perf_counter()
    SmoothingSpline(rho=RHO, device="cpu").fit(t[:200], Y[:200])  # compiled loops load once
    warm_s = time.perf_counter() - start
    rss_start = _peak_rss_mb()
    print(f"\n{len(t)} pooled samples x {CHANNELS} channels, {torch.get_num_threads()} threads")

    exact = SmoothingSpline(rho=RHO, knots=None, device="cpu")
    scipy_s, ref = _best_of(lambda: make_smoothing_spline(t, Y, lam=RHO))
    ours_s, ours = _best_of(lambda: exact.fit(t, Y))
    scipy_again, _ = _best_of(lambda: make_smoothing_spline(t, Y, lam=RHO))
    scipy_s = min(scipy_s, scipy_again)
    grid = np.linspace(t[0], t[-1], 20_000)
    deviation = np.abs(ours.predict(grid).numpy() - ref(grid)).max(0) / Y.std(0)
    print(
        f"exact, fixed rho={RHO:g}: trajcheck {ours_s:.3f} s ({ours.n_knots_} knots, state "
        f"space), scipy {scipy_s:.3f} s, ratio {ours_s / scipy_s:.2f}x (goal <= 0.5x); "
        f"compiled loops loaded in {warm_s:.1f} s"
    )
    print(
        f"deviation from scipy: max {deviation.max():.2e} of the channel's std, median "
        f"{np.median(deviation):.2e} (scipy's banded solve is the less exact one)"
    )

    gcv_s, gcv_fit = _best_of(lambda: SmoothingSpline(rho="auto", device="cpu").fit(t, Y), 1)
    rho = gcv_fit.rho_.numpy()
    binned_s, _ = _best_of(
        lambda: SmoothingSpline(rho="auto", knots="auto", device="cpu").fit(t, Y), 1
    )
    print(
        f"GCV per channel, exact: {gcv_s:.2f} s = {gcv_s / scipy_s:.1f}x scipy's fixed-rho fit "
        f"(rho {rho.min():.1e}..{rho.max():.1e}, {int(gcv_fit.gcv_at_edge_.sum())} at the edge "
        f"of the search); binned (knots='auto'): {binned_s:.2f} s"
    )
    _registration(data, scipy_s)
    rss = _peak_rss_mb()
    print(
        f"peak RSS: {rss:.0f} MB ({rss - rss_start:+.0f} MB over the data and scipy's fits; goal"
        " < 2048 MB)"
    )


def _registration(data, scipy_s: float) -> None:
    """fit_runs with registration (binned and exact), then ten leave-one-run-out refits."""
    reg_s, res = _best_of(lambda: fit_runs(data.runs, device="cpu"), 1)
    exact_s, full = _best_of(lambda: fit_runs(data.runs, knots=None, device="cpu"), 1)
    offset_err = np.abs((full.offsets_ - full.offsets_[0]) - (data.offsets - data.offsets[0]))
    start = time.perf_counter()
    for r in range(RUNS):
        full.refit_without(data.runs, r)
    loo_s = time.perf_counter() - start
    print(
        f"fit_runs with registration: knots='auto' {reg_s:.2f} s, exact {exact_s:.2f} s "
        f"(offsets within {offset_err.max() * 1e3:.3f} ms); {RUNS} leave-one-run-out refits "
        f"(refit_without, exact, per-channel rho): {loo_s:.2f} s; exact fit + refits = "
        f"{(exact_s + loo_s) / scipy_s:.1f}x one scipy call"
    )
    assert np.isfinite(res.offsets_).all()


def test_bench_exact_100k_vs_40_digits() -> None:
    data = make_runs(16, n_channels=1, rates_hz=(RATE, RATE), dropout=0.3, seed=5)
    t, Y = data.pooled()  # every sample: pooled runs put some within 0.1 us of each other
    w = np.random.default_rng(0).uniform(0.2, 3.0, t.shape[0])
    spl = SmoothingSpline(rho=RHO, device="cpu")
    ours_s, fit = _best_of(lambda: spl.fit(t, Y[:, 0], w))
    start = time.perf_counter()
    exact = reinsch_values(t, Y[:, 0], w, RHO)
    mp_s = time.perf_counter() - start
    rel = np.abs(fit.predict(t).numpy() - exact).max() / np.abs(exact).max()
    print(
        f"\n{t.shape[0]} pooled samples (smallest gap {np.diff(t).min():.1e} s), weights, order "
        f"2: {rel:.1e} relative to 40 digits (goal <= 1e-8); trajcheck {ours_s:.3f} s, mpmath "
        f"{mp_s:.0f} s"
    )
    assert rel <= 1e-8
