"""Exact path (knots=None): scipy's smoothing spline as oracle, other orders, general A."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.interpolate import make_smoothing_spline

from trajcheck.model import SmoothingSpline
from trajcheck.model.gramian import companion, general_gramian, integrator_gramian
from trajcheck.model.synthetic import irregular_times, wiggle


def _oracle_case(seed: int, n: int = 300):
    rng = np.random.default_rng(seed)
    t = irregular_times(rng, n)
    y = wiggle(t) + 0.1 * rng.standard_normal(n)
    w = rng.uniform(0.2, 3.0, n)
    order = np.argsort(t)
    return t, y, w, t[order], y[order], w[order]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("rho", [1e-5, 1e-3, 1e-1, 10.0])
def test_equals_scipy_make_smoothing_spline(seed: int, rho: float) -> None:
    t, y, w, ts, ys, ws = _oracle_case(seed)
    ref = make_smoothing_spline(ts, ys, w=ws, lam=rho)
    spl = SmoothingSpline(rho=rho, device="cpu").fit(t, y, w)  # unsorted input
    grid = np.concatenate([ts, np.linspace(ts[0], ts[-1], 2000)])
    # The contract: values to 1e-8 relative. Derivatives amplify both sides' rounding near
    # interpolation (small rho), so they get 1e-6.
    for k, rel in ((0, 1e-8), (1, 1e-6), (2, 1e-6)):
        ours = spl.predict(grid, derivative=k).numpy()
        theirs = ref(grid, k)
        assert np.abs(ours - theirs).max() <= rel * np.abs(theirs).max(), f"derivative {k}"


@pytest.mark.parametrize("rho", [1e-5, 1e-1, 10.0])
def test_equals_dense_bordered_solve_on_clustered_times(rho: float) -> None:
    # Bursts of near-coincident times: scipy's banded solver itself loses ~1e-5 here, so the
    # oracle is an independent dense solve of the bordered system
    # (docs/method.md §2.4).
    rng = np.random.default_rng(7)
    t = np.sort(irregular_times(rng, 250, burstiness=200.0))
    y = wiggle(t) + 0.1 * rng.standard_normal(250)
    w = rng.uniform(0.2, 3.0, 250)
    s = t - t[0]
    lo, hi = np.minimum.outer(s, s), np.maximum.outer(s, s)
    G = lo**2 * (3 * hi - lo) / 6
    T = np.stack([np.ones_like(s), s], axis=1)
    system = np.block([[G + rho * np.diag(1 / w), T], [T.T, np.zeros((2, 2))]])
    sol = np.linalg.solve(system, np.r_[y, 0.0, 0.0])
    expected = G @ sol[:250] + T @ sol[250:]
    spl = SmoothingSpline(rho=rho, device="cpu").fit(t, y, w)
    assert np.abs(spl.predict(t).numpy() - expected).max() < 1e-8 * np.abs(expected).max()


def test_batched_channels_equal_one_at_a_time(rng: np.random.Generator) -> None:
    t = irregular_times(rng, 200)
    Y = np.stack([wiggle(t), np.cos(t) * 30.0, t**2], axis=1) + rng.standard_normal((200, 3))
    Y[rng.random(200) < 0.2, 1] = np.nan  # own missing samples -> its own weight group
    rho = np.array([1e-3, 1e-1, 1.0])
    both = SmoothingSpline(rho=rho, device="cpu").fit(t, Y)
    grid = np.linspace(t.min(), t.max(), 500)
    for c in range(3):
        ok = ~np.isnan(Y[:, c])
        one = SmoothingSpline(rho=rho[c], device="cpu").fit(t[ok], Y[ok, c])
        np.testing.assert_allclose(both.predict(grid)[:, c], one.predict(grid), atol=1e-9)


def test_ties_are_merged_exactly(rng: np.random.Generator) -> None:
    t = np.sort(irregular_times(rng, 100))
    y = wiggle(t) + 0.1 * rng.standard_normal(100)
    # Duplicate every time: each pair of samples equals one sample with the summed weight.
    extra = y + 0.05 * rng.standard_normal(100)
    tied = SmoothingSpline(rho=1e-2, device="cpu").fit(np.r_[t, t], np.r_[y, extra])
    merged = SmoothingSpline(rho=1e-2, device="cpu").fit(t, (y + extra) / 2, np.full(100, 2.0))
    np.testing.assert_allclose(tied.predict(t), merged.predict(t), atol=1e-10)
    assert tied.n_knots_ == 100


def test_fit_is_invariant_to_shifting_time(rng: np.random.Generator) -> None:
    t = irregular_times(rng, 150)
    y = wiggle(t) + 0.1 * rng.standard_normal(150)
    a = SmoothingSpline(rho=1e-2, device="cpu").fit(t, y)
    b = SmoothingSpline(rho=1e-2, device="cpu").fit(t + 1000.0, y)
    np.testing.assert_allclose(a.predict(t), b.predict(t + 1000.0), atol=1e-8)


def test_extrapolates_linearly_for_order_2(rng: np.random.Generator) -> None:
    t = irregular_times(rng, 100)
    spl = SmoothingSpline(rho=1e-2, device="cpu").fit(t, wiggle(t))
    lo, hi = t.min(), t.max()
    left = np.array([lo - 3.0, lo - 2.0, lo - 1.0])
    right = np.array([hi + 1.0, hi + 2.0, hi + 3.0])
    for side in (left, right):
        v = spl.predict(side).numpy()
        assert abs((v[2] - v[1]) - (v[1] - v[0])) < 1e-10
        assert np.abs(spl.predict(side, derivative=2).numpy()).max() == 0.0
    # Continuous value and slope at the data ends.
    eps = 1e-7
    for x in (lo, hi):
        v = spl.predict(np.array([x - eps, x + eps])).numpy()
        assert abs(v[1] - v[0]) < 1e-5


def test_auto_rho_close_to_scipy_gcv(rng: np.random.Generator) -> None:
    t = np.sort(irregular_times(rng, 250))
    y = wiggle(t) + 0.1 * rng.standard_normal(250)
    ref = make_smoothing_spline(t, y)  # GCV
    spl = SmoothingSpline(rho="auto", device="cpu").fit(t, y)
    # scipy's GCV optimiser is coarse; the curves must agree closely, the rho within 2x.
    grid = np.linspace(t[0], t[-1], 1000)
    assert np.abs(spl.predict(grid).numpy() - ref(grid)).max() < 0.01
    lam = _scipy_gcv_lambda(t, y)
    assert 0.5 < float(spl.rho_[0]) / lam < 2.0


def _scipy_gcv_lambda(t: np.ndarray, y: np.ndarray) -> float:
    """The lambda scipy's GCV picked, recovered by matching its fit on a rho grid."""
    ref = make_smoothing_spline(t, y)
    grid = np.geomspace(1e-6, 1e1, 100)
    errs = [np.abs(make_smoothing_spline(t, y, lam=lam)(t) - ref(t)).max() for lam in grid]
    return float(grid[int(np.argmin(errs))])


def _dense_integrator_fit(t: np.ndarray, y: np.ndarray, rho: float, n: int) -> np.ndarray:
    """Independent oracle: the bordered system in numpy, fitted values at t."""
    s = t - t.min()
    a, b = np.minimum.outer(s, s), np.maximum.outer(s, s)
    d = b - a
    # n == 3: 1/4 sum_k binom(2, k) d^(2-k) a^(3+k) / (3+k)
    G = a if n == 1 else (d**2 * a**3 / 3 + 2 * d * a**4 / 4 + a**5 / 5) / 4
    T = np.stack([s**k / np.prod(np.arange(1, k + 1)) for k in range(n)], axis=1)
    system = np.block([[G + rho * np.eye(len(s)), T], [T.T, np.zeros((n, n))]])
    sol = np.linalg.solve(system, np.r_[y, np.zeros(n)])
    return G @ sol[: len(s)] + T @ sol[len(s) :]


@pytest.mark.parametrize("order", [1, 3])
def test_other_orders_match_dense_solve_and_reach_the_null_space(
    order: int, rng: np.random.Generator
) -> None:
    t = np.sort(rng.uniform(0.0, 4.0, 60))
    y = wiggle(t) + 0.05 * rng.standard_normal(60)
    for rho in (1e-6, 1e-2):
        spl = SmoothingSpline(order=order, rho=rho, device="cpu").fit(t, y)
        expected = _dense_integrator_fit(t, y, rho, order)
        np.testing.assert_allclose(spl.predict(t).numpy(), expected, atol=1e-8)
    if order == 1:  # piecewise linear: rho -> 0 interpolates
        tight = SmoothingSpline(order=1, rho=1e-12, device="cpu").fit(t, y)
        assert np.abs(tight.predict(t).numpy() - y).max() < 1e-6
    loose = SmoothingSpline(order=order, rho=1e12, device="cpu").fit(t, y)
    # rho -> inf: least squares onto the null space, polynomials of degree order - 1.
    poly = np.polyval(np.polyfit(t, y, order - 1), t)
    assert np.abs(loose.predict(t).numpy() - poly).max() < 1e-4


def test_order_3_derivative_is_the_derivative(rng: np.random.Generator) -> None:
    t = np.sort(rng.uniform(0.0, 4.0, 50))
    spl = SmoothingSpline(order=3, rho=1e-3, device="cpu").fit(t, wiggle(t))
    x = np.linspace(0.5, 3.5, 20)
    h = 1e-5
    numeric = (spl.predict(x + h) - spl.predict(x - h)).numpy() / (2 * h)
    np.testing.assert_allclose(spl.predict(x, derivative=1).numpy(), numeric, atol=1e-6)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_van_loan_gramian_equals_closed_form(n: int) -> None:
    s = torch.tensor(np.sort(np.random.default_rng(n).uniform(0.0, 3.0, 40)), dtype=torch.float64)
    closed = integrator_gramian(s, s, n)
    general = general_gramian(companion(torch.zeros(n, dtype=torch.float64)), s)
    torch.testing.assert_close(general, closed, rtol=1e-10, atol=1e-12)


def test_general_a_zero_fit_equals_integrator_fit(rng: np.random.Generator) -> None:
    t = irregular_times(rng, 120)
    y = wiggle(t) + 0.1 * rng.standard_normal(120)
    closed = SmoothingSpline(rho=1e-2, device="cpu").fit(t, y)
    general = SmoothingSpline(rho=1e-2, a=[0.0, 0.0], device="cpu").fit(t, y)
    grid = np.linspace(t.min() - 0.5, t.max() + 0.5, 300)
    for k in (0, 1):
        np.testing.assert_allclose(
            general.predict(grid, k).numpy(), closed.predict(grid, k).numpy(), atol=1e-8
        )


def test_general_a_reaches_its_own_null_space(rng: np.random.Generator) -> None:
    # a = (-4, 0): x'' = -4 x + u; with u -> 0 the fit is A sin 2t + B cos 2t.
    t = np.sort(rng.uniform(0.0, 5.0, 80))
    y = 1.3 * np.sin(2 * t + 0.5) + 0.4 * t + 0.05 * rng.standard_normal(80)
    spl = SmoothingSpline(rho=1e10, a=[-4.0, 0.0], device="cpu").fit(t, y)
    basis = np.stack([np.sin(2 * t), np.cos(2 * t)], axis=1)
    ls = basis @ np.linalg.lstsq(basis, y, rcond=None)[0]
    assert np.abs(spl.predict(t).numpy() - ls).max() < 1e-4


def test_general_a_matches_quadrature_oracle(rng: np.random.Generator) -> None:
    # a = (-4, 0): C e^{A s} B = sin(2 s) / 2; eq. 19 by numerical quadrature, then the
    # bordered system with the null space (cos 2t, sin(2t) / 2) solved densely.
    from scipy.integrate import quad

    t = np.sort(rng.uniform(0.0, 3.0, 25))
    y = np.sin(2 * t) + 0.3 * t + 0.05 * rng.standard_normal(25)
    rho = 1e-3
    s = t - t[0]

    def g(ti: float, x: float) -> float:
        return np.sin(2.0 * (ti - x)) / 2.0

    G = np.array(
        [[quad(lambda x, a=a, b=b: g(a, x) * g(b, x), 0.0, min(a, b))[0] for b in s] for a in s]
    )
    T = np.stack([np.cos(2 * s), np.sin(2 * s) / 2], axis=1)
    system = np.block([[G + rho * np.eye(25), T], [T.T, np.zeros((2, 2))]])
    sol = np.linalg.solve(system, np.r_[y, 0.0, 0.0])
    expected = G @ sol[:25] + T @ sol[25:]
    spl = SmoothingSpline(rho=rho, a=[-4.0, 0.0], device="cpu").fit(t, y)
    np.testing.assert_allclose(spl.predict(t).numpy(), expected, atol=1e-8)
