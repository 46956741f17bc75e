"""Scalable path (knots=M / "auto"): sufficient statistics on cells, then the exact system."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from trajcheck.model import SmoothingSpline
from trajcheck.model.binning import bin_samples
from trajcheck.model.synthetic import make_runs
from trajcheck.model.validation import check_samples, resolve_device


@pytest.fixture(scope="module")
def pooled() -> tuple[np.ndarray, np.ndarray]:
    """~100k samples of 3 gait channels (position, velocity, effort) on the true model time."""
    data = make_runs(18, n_channels=3, rates_hz=(1000.0, 1000.0), seed=3)
    # Pooled runs put samples within nanoseconds of each other; scipy's banded solver loses
    # ~2e-3 std of accuracy on such near-ties (the oracle would fail, not trajcheck), so the
    # oracle data keep only samples at least 10 us apart.
    return data.pooled(min_gap_s=1e-5)


def test_100k_samples_within_1e3_std_of_scipy_exact(pooled) -> None:
    t, Y = pooled
    assert len(t) >= 100_000
    assert np.all(np.diff(t) > 0)
    spl = SmoothingSpline(rho="auto", knots="auto", device="cpu").fit(t, Y)
    assert spl.n_knots_ <= 1500
    grid = np.linspace(t[0], t[-1], 20_000)
    ours = spl.predict(grid).numpy()
    for c in range(3):
        rho = float(spl.rho_[c])
        exact = make_smoothing_spline(t, Y[:, c], lam=rho)(grid)
        deviation = np.abs(ours[:, c] - exact).max() / Y[:, c].std()
        assert deviation < 1e-3, f"channel {c}: {deviation:.2e} of its std at rho={rho:.2e}"


def test_binned_auto_rho_tracks_exact_gcv(pooled) -> None:
    t, Y = pooled
    sub = slice(0, None, 50)  # ~2000 samples: the exact path is still cheap
    exact = SmoothingSpline(rho="auto", knots=None, device="cpu").fit(t[sub], Y[sub])
    binned = SmoothingSpline(rho="auto", knots=400, device="cpu").fit(t[sub], Y[sub])
    ratio = (binned.rho_ / exact.rho_).numpy()
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


def test_cells_are_exact_for_their_sufficient_statistics(rng: np.random.Generator) -> None:
    t = np.sort(rng.uniform(0.0, 6.0, 5000))
    Y = np.stack([np.sin(3 * t), 20 * np.cos(t)], axis=1) + 0.05 * rng.standard_normal((5000, 2))
    binned = SmoothingSpline(rho=1e-3, knots=300, device="cpu").fit(t, Y)
    dev = resolve_device("cpu")
    tt, YY, ww, _ = check_samples(t, Y, None, dev)
    stats = bin_samples(tt, YY, ww, 300)
    assert stats.knots.shape[0] == binned.n_knots_
    assert 2 * 300 - 5 <= binned.n_knots_ <= 2 * 300  # two knots per cell
    assert float(stats.W.sum(0)[0]) == 5000.0
    exact = SmoothingSpline(rho=1e-3, knots=None, device="cpu").fit(stats.knots, stats.Y, stats.W)
    grid = np.linspace(0.0, 6.0, 700)
    np.testing.assert_allclose(binned.predict(grid), exact.predict(grid), atol=1e-10)


def test_channels_with_own_missing_samples_match_separate_fits(rng: np.random.Generator) -> None:
    t = rng.uniform(0.0, 6.0, 8000)
    Y = np.stack([np.sin(3 * t), np.cos(2 * t), t], axis=1) + 0.05 * rng.standard_normal((8000, 3))
    Y[(t > 2.0) & (t < 2.5), 1] = np.nan  # a burst lost in one channel only
    Y[rng.random(8000) < 0.3, 2] = np.nan
    rho = np.array([1e-4, 1e-3, 1e-2])
    together = SmoothingSpline(rho=rho, knots=500, device="cpu").fit(t, Y)
    grid = np.linspace(0.1, 5.9, 400)
    for c in range(3):
        one = SmoothingSpline(rho=rho[c], knots=500, device="cpu").fit(t, Y[:, c])
        # Same cells; the knot time is shared (row weights), so each channel's fit is its own.
        np.testing.assert_allclose(together.predict(grid)[:, c], one.predict(grid), atol=0.02)
    clean = SmoothingSpline(rho=rho[0], knots=500, device="cpu").fit(t, Y[:, 0])
    np.testing.assert_allclose(together.predict(grid)[:, 0], clean.predict(grid), atol=1e-10)


def test_auto_knots_solves_small_data_exactly(rng: np.random.Generator) -> None:
    t = rng.uniform(0.0, 3.0, 500)
    y = np.sin(t) + 0.01 * rng.standard_normal(500)
    auto = SmoothingSpline(rho=1e-3, knots="auto", device="cpu").fit(t, y)
    exact = SmoothingSpline(rho=1e-3, knots=None, device="cpu").fit(t, y)
    assert auto.n_knots_ == 500
    np.testing.assert_allclose(auto.predict(t), exact.predict(t), atol=1e-12)


def test_two_knots_per_cell_keep_the_cells_moments(rng: np.random.Generator) -> None:
    t = rng.uniform(0.0, 2.0, 3000)
    Y = np.stack([np.sin(4 * t), t**2], axis=1) + 0.1 * rng.standard_normal((3000, 2))
    tt, YY, ww, _ = check_samples(t, Y, None, resolve_device("cpu"))
    stats = bin_samples(tt, YY, ww, 50)
    knots, W, Yk = stats.knots.numpy(), stats.W.numpy(), stats.Y.numpy()
    width = (t.max() - t.min()) / 50
    raw_cell = np.minimum(((t - t.min()) / width).astype(int), 49)
    # Pseudo-knots sit at mean -+ spread of their cell; these cells' knots stay inside it.
    cell = np.minimum(((knots - t.min()) / width).astype(int), 49)
    for k in (0, 17, 49):
        mine, theirs = cell == k, raw_cell == k
        for power in (0, 1, 2):  # sums of w t^p
            np.testing.assert_allclose(
                (W[mine, 0] * knots[mine] ** power).sum(), (t[theirs] ** power).sum(), rtol=1e-9
            )
        for c in range(2):  # sums of w y and w t y
            np.testing.assert_allclose(
                (W[mine, c] * Yk[mine, c]).sum(), Y[theirs, c].sum(), rtol=1e-9
            )
            np.testing.assert_allclose(
                (W[mine, c] * knots[mine] * Yk[mine, c]).sum(),
                (t[theirs] * Y[theirs, c]).sum(),
                rtol=1e-9,
            )


def test_binning_error_is_second_order_in_the_cell_width() -> None:
    # Measured, not assumed: against the exact spline on the same samples, halving the cells
    # divides the deviation by ~4 (second order), not 8; the docstrings say so.
    data = make_runs(4, n_channels=3, rates_hz=(1000.0, 1000.0), seed=3)
    t, Y = data.pooled()
    grid = np.linspace(t[0], t[-1], 20_000)
    for rho in (1e-5, 3e-4):
        exact = SmoothingSpline(rho=rho, knots=None, device="cpu").fit(t, Y).predict(grid).numpy()
        err = []
        for cells in (1200, 2400):
            fit = SmoothingSpline(rho=rho, knots=cells, device="cpu").fit(t, Y)
            err.append((np.abs(fit.predict(grid).numpy() - exact).max(0) / Y.std(0)).max())
        assert 3.0 < err[0] / err[1] < 6.0, (rho, err)
