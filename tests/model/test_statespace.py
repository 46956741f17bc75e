"""The O(N) exact path (method="statespace"): against the dense system, a 40-digit reference,
GCV, derivatives, interpolation between knots, the rho floor and the GCV edge flag."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_oracles import dense_hat_matrix, reinsch_values

from trajcheck.model import ModelInputError, SmoothingSpline
from trajcheck.model.binning import bin_samples
from trajcheck.model.gramian import companion
from trajcheck.model.solve import GcvStats
from trajcheck.model.spline import rho_for_bandwidth
from trajcheck.model.statespace import gcv_at, smoother_diagonal, transitions
from trajcheck.model.synthetic import irregular_times, make_runs, wiggle
from trajcheck.model.validation import check_samples

CASES = [(2, None), (3, None), (2, [-4.0, 0.3]), (3, [0.5, -1.0, 0.2])]


def _case(rng: np.random.Generator, n: int = 600):
    """Irregular times with n / 10 ties, 3 channels of different scales, weights, own missing."""
    t = irregular_times(rng, n)
    t = np.concatenate([t, t[: n // 10]])
    Y = np.stack([wiggle(t), 30.0 * np.cos(t), t**2], axis=1)
    Y += 0.1 * rng.standard_normal(Y.shape)
    w = rng.uniform(0.2, 3.0, t.shape[0])
    Y[rng.random(t.shape[0]) < 0.2, 1] = np.nan
    Y[(t > t.min() + 1.0) & (t < t.min() + 1.5), 2] = np.nan  # a burst lost in one channel
    return t, Y, w


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float((np.abs(a - b).max(0) / np.abs(b).max(0)).max())


@pytest.mark.parametrize(("order", "a"), CASES)
def test_equals_the_dense_exact_path(order: int, a, rng: np.random.Generator) -> None:
    # The dense kernel form evaluates order 3 and general A pairwise (O(P M)): fewer points.
    n = 600 if (order, a) == (2, None) else 300
    t, Y, w = _case(rng, n)
    rho = np.array([1e-3, 1e-2, 1.0])
    fast = SmoothingSpline(order=order, a=a, rho=rho, device="cpu").fit(t, Y, w)
    dense = SmoothingSpline(order=order, a=a, rho=rho, method="dense", device="cpu").fit(t, Y, w)
    assert fast.representation_ == "state"
    assert dense.representation_ == "kernel"
    assert fast.n_knots_ == dense.n_knots_ == n
    # At the samples, between them and beyond both ends; every derivative the dense path has.
    grid = np.concatenate([t[::2], np.linspace(t.min() - 0.5, t.max() + 0.5, n)])
    for k in range(dense.max_derivative_ + 1):
        rel = _rel(fast.predict(grid, k).numpy(), dense.predict(grid, k).numpy())
        assert rel <= 1e-8, f"derivative {k}: {rel:.1e}"


@pytest.mark.parametrize("rho", [1e-7, 1e-4, 1e-1, 10.0])
def test_equals_a_40_digit_reinsch_solve(rho: float, rng: np.random.Generator) -> None:
    # Bursts of near-coincident times and weights; at rho = 1e-7 the dense path itself is off
    # by ~1e-7 here, the state-space path stays at rounding level.
    t = np.sort(irregular_times(rng, 1500, burstiness=50.0))
    y = wiggle(t) + 0.1 * rng.standard_normal(t.shape[0])
    w = rng.uniform(0.2, 3.0, t.shape[0])
    exact = reinsch_values(t, y, w, rho)
    fit = SmoothingSpline(rho=rho, device="cpu").fit(t, y, w)
    assert _rel(fit.predict(t).numpy(), exact) <= 1e-10


def test_smoother_diagonal_is_the_hat_matrix_diagonal(rng: np.random.Generator) -> None:
    t = np.sort(irregular_times(rng, 200))
    w = rng.uniform(0.2, 3.0, 200)
    for rho in (1e-4, 1e-1):
        hat = dense_hat_matrix(t, w, rho)
        diag = smoother_diagonal(torch.tensor(t), torch.tensor(w), rho, 2, None).numpy()
        np.testing.assert_allclose(diag, np.diag(hat), rtol=0, atol=1e-9)


@pytest.mark.parametrize(("order", "a"), CASES[:3])
def test_gcv_is_the_dense_gcv(order: int, a, rng: np.random.Generator) -> None:
    t, Y, w = _case(rng)
    dense = SmoothingSpline(order=order, a=a, rho="auto", method="dense", device="cpu")
    dense.fit(t, Y, w)
    # The GCV function itself (exact trace, RSS with ties) agrees at the dense path's choice ...
    tt, YY, ww, _ = check_samples(t, Y, w, torch.device("cpu"))
    b = bin_samples(tt, YY, ww, None)
    A = None if a is None else companion(torch.tensor(a, dtype=torch.float64))
    ours = gcv_at(b.knots, b.W, b.Y, dense.rho_, GcvStats(b.n_raw, b.rss_within), order, A)
    np.testing.assert_allclose(ours.numpy(), dense.gcv_.numpy(), rtol=1e-9)
    # ... and the search finds the same minimum, on its lattice of 0.25 decades (channels share
    # gain passes): a lattice point next to the dense choice (whose fine step is 0.014
    # decades), at a score close to the minimum, GCV being flat there (measured here: 3e-6 to
    # 2.9e-4 above the dense grid's minimum).
    fast = SmoothingSpline(order=order, a=a, rho="auto", device="cpu").fit(t, Y, w)
    exp = np.log10(fast.rho_.numpy())
    np.testing.assert_allclose(exp, np.round(exp / 0.25) * 0.25, rtol=0, atol=1e-12)
    assert np.all(np.abs(exp - np.log10(dense.rho_.numpy())) < 0.25 + 0.014), exp
    assert np.all(fast.gcv_.numpy() <= dense.gcv_.numpy() * (1 + 5e-4))
    assert not fast.gcv_at_edge_.any()


def test_gcv_is_scale_invariant(rng: np.random.Generator) -> None:
    t, Y, w = _case(rng)
    one = SmoothingSpline(rho="auto", device="cpu").fit(t, Y, w)
    many = SmoothingSpline(rho="auto", device="cpu").fit(t, 1000.0 * Y, w)
    np.testing.assert_allclose(many.rho_.numpy(), one.rho_.numpy(), rtol=1e-9)
    grid = np.linspace(t.min(), t.max(), 500)
    np.testing.assert_allclose(many.predict(grid).numpy(), 1000.0 * one.predict(grid).numpy())


@pytest.mark.parametrize("order", [2, 3])
def test_derivatives_up_to_2n_minus_1_are_the_derivatives(order: int, rng) -> None:
    t = np.sort(rng.uniform(0.0, 4.0, 80))
    spl = SmoothingSpline(order=order, rho=1e-3, a=[0.3] + [0.0] * (order - 1), device="cpu")
    spl.fit(t, wiggle(t) + 0.01 * rng.standard_normal(80))
    assert spl.max_derivative_ == 2 * order - 1
    # Centred differences away from the knots, where every derivative is smooth.
    mid = 0.5 * (t[10:70:5] + t[11:71:5])
    h = 1e-6 * np.diff(t).min()
    for k in range(2 * order - 1):
        numeric = (spl.predict(mid + h, k) - spl.predict(mid - h, k)).numpy() / (2 * h)
        exact = spl.predict(mid, k + 1).numpy()
        np.testing.assert_allclose(exact, numeric, rtol=1e-4, atol=1e-6 * np.abs(exact).max())


def test_states_and_costates_are_one_trajectory(rng: np.random.Generator) -> None:
    # x_{k+1} = Phi_k x_k + Q_k lambda_k: the costate is the spline's control on each interval.
    t, Y, w = _case(rng)
    spl = SmoothingSpline(order=3, rho=1e-2, device="cpu").fit(t, Y, w)
    Phi, Q = transitions(None, 3, spl.knots_[1:] - spl.knots_[:-1])
    x, lam = spl.states_, spl.costates_
    step = torch.einsum("kij,kjc->kic", Phi, x[:-1]) + torch.einsum("kij,kjc->kic", Q, lam[:-1])
    scale = x.abs().amax((0, 1))
    assert float(((x[1:] - step).abs().amax((0, 1)) / scale).max()) < 1e-12
    assert float(lam[-1].abs().max()) == 0.0  # no control after the last knot


def test_any_size_without_a_gramian(rng: np.random.Generator) -> None:
    # 200k distinct times: the dense path would need a 320 GB Gramian and is refused; the exact
    # state-space fit is the 40-digit spline on a subset's scale (checked above) at any size.
    data = make_runs(20, n_channels=2, rates_hz=(1000.0, 1000.0), dropout=0.0, seed=2)
    t, Y = data.pooled()
    assert t.shape[0] > 150_000
    fit = SmoothingSpline(rho=3e-4, knots=None, device="cpu").fit(t, Y)
    assert fit.n_knots_ == np.unique(t).shape[0]
    resid = fit.predict(t).numpy() - data.truth(t)
    assert np.all(np.abs(resid).std(0) < data.noise)  # smoother than the samples' noise
    with pytest.raises(ModelInputError, match=r'method="dense" on \d+ knots needs'):
        SmoothingSpline(rho=3e-4, method="dense", device="cpu").fit(t, Y)


def _quantised(rng: np.random.Generator):
    t = np.sort(rng.uniform(0.0, 3.0, 3000))  # 1 kHz

    def truth(x: np.ndarray, k: int = 0) -> np.ndarray:
        w1, w2 = 2 * np.pi * 0.7, 2 * np.pi * 2.1
        if k == 0:
            return 0.5 * np.sin(w1 * x) + 0.2 * np.sin(w2 * x)
        return 0.5 * w1 * np.cos(w1 * x) + 0.2 * w2 * np.cos(w2 * x)

    return t, 0.01 * np.round(truth(t) / 0.01), truth  # a 0.01 rad encoder, no other noise


def test_rho_floor_keeps_gcv_from_following_quantisation_steps(rng: np.random.Generator) -> None:
    t, y, truth = _quantised(rng)
    grid = np.linspace(0.2, 2.8, 2000)
    free = SmoothingSpline(rho="auto", device="cpu").fit(t, y)
    # GCV interpolates the staircase: the minimum sits at the bottom of its range, flagged.
    assert bool(free.gcv_at_edge_[0])
    assert np.abs(free.predict(grid, 1).numpy() - truth(grid, 1)).max() > 5.0  # rad/s
    floor = rho_for_bandwidth(0.02, 1000.0, 2)  # follow nothing shorter than ~20 ms
    assert floor == pytest.approx(1.6e-4)
    held = SmoothingSpline(rho="auto", rho_floor=floor, device="cpu").fit(t, y)
    assert float(held.rho_[0]) == pytest.approx(floor, rel=1e-12)
    assert bool(held.gcv_at_edge_[0])  # the floor decided: say so
    assert np.abs(held.predict(grid, 1).numpy() - truth(grid, 1)).max() < 0.1
    assert np.abs(held.predict(grid).numpy() - truth(grid)).max() < 0.003


def test_rho_floor_is_validated() -> None:
    t = np.linspace(0.0, 1.0, 20)
    with pytest.raises(ModelInputError, match=r"rho_floor must be one finite value > 0"):
        SmoothingSpline(rho="auto", rho_floor=-1.0, device="cpu").fit(t, np.sin(t))
    with pytest.raises(ModelInputError, match=r'rho_floor needs method="statespace"'):
        SmoothingSpline(rho="auto", rho_floor=1.0, method="dense", device="cpu").fit(t, t)
    with pytest.raises(ModelInputError, match=r"method='kalman', but one of"):
        SmoothingSpline(method="kalman", device="cpu").fit(t, t)


def test_a_channel_without_signal_is_flagged_at_the_top(rng: np.random.Generator) -> None:
    t = np.sort(rng.uniform(0.0, 5.0, 400))
    # Channel 1: a straight line plus a sample-to-sample alternation no smooth curve can follow;
    # GCV wants the null space (rho -> inf), the top of its range, and says so.
    line = 0.3 + 0.2 * t + 0.05 * (-1.0) ** np.arange(400)
    Y = np.stack([wiggle(t) + 0.05 * rng.standard_normal(400), line], axis=1)
    for method in ("statespace", "dense"):
        fit = SmoothingSpline(rho="auto", method=method, device="cpu").fit(t, Y)
        assert fit.gcv_at_edge_.tolist() == [False, True], method


def test_late_start_constant_and_noise_free_channels(rng: np.random.Generator) -> None:
    # A channel whose samples start late and stop early (its first sample is the filter's
    # reference), a constant one (GCV scores 0 everywhere) and a noise-free one: as the dense
    # path, with the edge flags where GCV runs to the end of its range, and no warnings.
    t = np.sort(rng.uniform(0.0, 5.0, 300))
    Y = np.stack([np.full(300, 2.5), np.sin(t) + 0.01 * rng.standard_normal(300), np.cos(t)], 1)
    Y[(t < 1.0) | (t > 4.2), 1] = np.nan
    fits = [
        SmoothingSpline(rho="auto", method=m, device="cpu").fit(t, Y)
        for m in ("statespace", "dense")
    ]
    assert fits[0].gcv_at_edge_.tolist() == fits[1].gcv_at_edge_.tolist() == [True, False, True]
    grid = np.linspace(-1.0, 6.0, 200)
    np.testing.assert_allclose(fits[0].predict(grid).numpy()[:, 0], 2.5, rtol=1e-12)
    ratio = float(fits[0].rho_[1] / fits[1].rho_[1])
    assert abs(np.log10(ratio)) < 0.25 + 0.014  # a point of the 0.25-decade lattice next to it
    fixed = [
        SmoothingSpline(rho=1e-3, method=m, device="cpu").fit(t, Y) for m in ("statespace", "dense")
    ]
    assert _rel(fixed[0].predict(grid).numpy(), fixed[1].predict(grid).numpy()) < 1e-8


def test_general_a_state_form_matches_its_own_null_space(rng: np.random.Generator) -> None:
    # a = (-4, 0): with rho -> inf the fit is A sin 2t + B cos 2t, also beyond the data.
    t = np.sort(rng.uniform(0.0, 5.0, 80))
    y = 1.3 * np.sin(2 * t + 0.5) + 0.05 * rng.standard_normal(80)
    spl = SmoothingSpline(rho=1e10, a=[-4.0, 0.0], device="cpu").fit(t, y)
    far = np.linspace(-3.0, 8.0, 200)
    basis = np.stack([np.sin(2 * t), np.cos(2 * t)], axis=1)
    coef = np.linalg.lstsq(basis, y, rcond=None)[0]
    expected = np.stack([np.sin(2 * far), np.cos(2 * far)], axis=1) @ coef
    assert np.abs(spl.predict(far).numpy() - expected).max() < 1e-4
    assert spl.a_ is not None
    torch.testing.assert_close(spl.a_, companion(torch.tensor([-4.0, 0.0], dtype=torch.float64)))


def test_gcv_bracketed_on_a_binned_copy_chooses_as_the_exact_search(
    rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Beyond 16k knots the first two GCV grids run on 2000 binned cells; the last grid and the
    # choice are exact, so the result is the exact search's.
    import trajcheck.model.statespace as ss

    data = make_runs(3, n_channels=3, rates_hz=(1000.0, 1000.0), seed=4)
    t, Y = data.pooled()
    Y[(t > 3.0) & (t < 3.4), 1] = np.nan  # a weight group of its own
    assert t.shape[0] > ss._PROXY_KNOTS
    bracketed = SmoothingSpline(rho="auto", device="cpu").fit(t, Y)
    monkeypatch.setattr(ss, "_PROXY_KNOTS", 10**9)
    exact = SmoothingSpline(rho="auto", device="cpu").fit(t, Y)
    np.testing.assert_allclose(bracketed.rho_.numpy(), exact.rho_.numpy(), rtol=1e-12)
    np.testing.assert_allclose(bracketed.gcv_.numpy(), exact.gcv_.numpy(), rtol=1e-12)
    assert bracketed.gcv_at_edge_.tolist() == exact.gcv_at_edge_.tolist() == [False] * 3
