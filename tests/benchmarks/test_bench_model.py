"""Model speed: 96 channels of 10 runs x 10 s at 1 kHz with 30 % dropouts, against scipy.

The peer is `scipy.interpolate.make_smoothing_spline` on the same pooled samples (~70k per
channel, 96 channels sharing timestamps: one banded solve), in the same process. Prints the time
ratio at fixed rho (goal <= 0.5x scipy, 1.0x the least acceptable), the largest deviation from
scipy's exact spline in units of each channel's standard deviation, the whole fit with
per-channel automatic rho and with registration (goal < 10 s on 2 cores), and the peak
resident memory (goal < 2 GB). Run with `make bench`.
"""

from __future__ import annotations

import resource
import time

import numpy as np
import pytest
import torch
from scipy.interpolate import make_smoothing_spline

from trajcheck.model import SmoothingSpline, fit_runs
from trajcheck.model.synthetic import make_runs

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
    rss_start = _peak_rss_mb()
    print(f"\n{len(t)} pooled samples x {CHANNELS} channels, {torch.get_num_threads()} threads")

    fixed = SmoothingSpline(rho=RHO, knots="auto", device="cpu")
    ours_s, ours = _best_of(lambda: fixed.fit(t, Y))
    auto = SmoothingSpline(rho="auto", knots="auto", device="cpu")
    auto_s, auto_fit = _best_of(lambda: auto.fit(t, Y), repeat=1)
    reg_s, res = _best_of(lambda: fit_runs(data.runs, device="cpu"), repeat=1)
    rss_ours = _peak_rss_mb()

    scipy_s, ref = _best_of(lambda: make_smoothing_spline(t, Y, lam=RHO))
    grid = np.linspace(t[0], t[-1], 20_000)
    deviation = np.abs(ours.predict(grid).numpy() - ref(grid)).max(0) / Y.std(0)
    offset_err = np.abs((res.offsets_ - res.offsets_[0]) - (data.offsets - data.offsets[0]))
    rho = auto_fit.rho_.numpy()

    print(
        f"fixed rho={RHO:g}: trajcheck {ours_s:.3f} s ({ours.n_knots_} knots), scipy "
        f"{scipy_s:.3f} s, ratio {ours_s / scipy_s:.2f}x (goal <= 0.5x, at most 1.0x)"
    )
    print(
        f"max deviation from scipy: {deviation.max():.2e} of the channel's std, median "
        f"{np.median(deviation):.2e} (goal < 1e-3)"
    )
    print(
        f"auto rho per channel: {auto_s:.2f} s (rho {rho.min():.1e}..{rho.max():.1e}); "
        f"fit_runs with registration: {reg_s:.2f} s (goal < 10 s); offsets within "
        f"{offset_err.max() * 1e3:.3f} ms"
    )
    print(
        f"peak RSS: {rss_ours:.0f} MB after trajcheck ({rss_ours - rss_start:+.0f} MB over the"
        f" data), {_peak_rss_mb():.0f} MB after scipy (goal < 2048 MB)"
    )
