"""Several runs: pooled fit with per-run time registration (fit_runs)."""

from __future__ import annotations

import numpy as np
import pytest

from trajcheck.model import RegistrationError, SmoothingSpline, fit_registered, fit_runs
from trajcheck.model.synthetic import make_runs


@pytest.mark.parametrize("seed", [0, 1])
def test_recovers_every_offset_within_2ms(seed: int) -> None:
    data = make_runs(10, n_channels=3, max_offset_s=0.5, dropout=0.3, seed=seed)
    rates = data.rates_hz
    assert rates.min() < 400  # mixed rates in the set
    assert rates.max() > 800
    assert len({len(t) for t, _ in data.runs}) == 10  # different lengths
    res = fit_runs(data.runs, device="cpu")
    g = res.reference_
    spans = [t.max() - t.min() for t, _ in data.runs]
    assert g == int(np.argmax(spans))  # the reference (and gauge) is the longest run
    assert res.offsets_[g] == 0.0
    assert res.scales_[g] == 1.0
    assert res.converged_
    assert res.change_s_ <= res.tol_s
    assert 1 <= res.rounds_ <= 8
    assert len(res.history_) == res.rounds_ + 1
    estimated = res.offsets_
    true = data.offsets - data.offsets[g]
    assert np.abs(true).max() > 0.2  # the test needs real shifts
    assert np.abs(estimated - true).max() < 0.002


def test_registration_makes_the_model_sharp() -> None:
    data = make_runs(6, n_channels=3, rates_hz=(200.0, 500.0), seed=4)
    s = np.linspace(2.0, 8.0, 3000)
    truth = data.truth(s)
    errors = {}
    for register in (True, False):
        res = fit_runs(data.runs, register=register, knots=600, device="cpu")
        # Model axis = the reference's clock: truth time s is model time s - its offset.
        g = res.reference_
        model = res.spline.predict(s - data.offsets[g]).numpy()
        errors[register] = np.abs(model - truth).max(0) / data.noise
    assert errors[True].max() < 1.0  # within the noise of one sample
    assert errors[False].min() > 5.0  # pooling shifted runs unregistered smears the model


def test_time_scale_is_recovered() -> None:
    data = make_runs(6, n_channels=3, rates_hz=(200.0, 500.0), time_scale=0.01, seed=5)
    res = fit_runs(data.runs, time_scale=True, knots=600, device="cpu")
    g = res.reference_
    scales = res.scales_ / res.scales_[g]
    np.testing.assert_allclose(scales, data.scales / data.scales[g], atol=5e-4)
    # offsets relative to the reference, in its time units: s = k t + o
    true = (data.offsets - data.offsets[g]) / data.scales[g]
    assert np.abs(res.offsets_ - true).max() < 0.005
    # model_time maps each run's clock onto the model axis (the reference's clock).
    for r, (t, _) in enumerate(data.runs):
        want = (data.scales[r] * t + data.offsets[r] - data.offsets[g]) / data.scales[g]
        assert np.abs(res.model_time(r, t) - want).max() < 0.01


def test_register_a_new_run_against_the_model() -> None:
    data = make_runs(5, n_channels=3, rates_hz=(200.0, 500.0), seed=6)
    res = fit_runs(data.runs[:4], knots=600, device="cpu")
    t, Y = data.runs[4]
    offset, scale = res.register(t, Y)
    assert scale == 1.0
    assert abs(offset - (data.offsets[4] - data.offsets[res.reference_])) < 0.002


def test_a_run_that_never_overlaps_is_refused() -> None:
    data = make_runs(2, n_channels=3, rates_hz=(200.0, 300.0), seed=7)
    res = fit_runs(data.runs, knots=400, device="cpu")
    t, Y = data.runs[1]
    with pytest.raises(RegistrationError, match="does not overlap the model"):
        res.register(t + 100.0, Y)


def test_missing_channel_samples_are_ignored() -> None:
    data = make_runs(4, n_channels=3, rates_hz=(200.0, 500.0), seed=8)
    runs = []
    rng = np.random.default_rng(0)
    for t, Y in data.runs:
        Y = Y.copy()
        Y[rng.random(len(t)) < 0.2, 1] = np.nan
        runs.append((t, Y))
    res = fit_runs(runs, knots=600, device="cpu")
    true = data.offsets - data.offsets[res.reference_]
    assert np.abs(res.offsets_ - true).max() < 0.002
    assert np.isfinite(res.spline.predict(np.linspace(1, 9, 50)).numpy()).all()


def test_refit_without_a_run_reuses_rho_and_registration() -> None:
    data = make_runs(5, n_channels=3, rates_hz=(200.0, 500.0), seed=6)
    full = fit_runs(data.runs, knots=None, device="cpu")
    for r in (0, 3):  # the gauge run too: the others keep their model times
        loo = full.refit_without(data.runs, r)
        keep = [j for j in range(5) if j != r]
        # Exact for the remaining runs at the full fit's rho: the same as fitting their samples
        # on their registered model times directly.
        t = np.concatenate([full.model_time(j, data.runs[j][0]) for j in keep])
        Y = np.concatenate([data.runs[j][1] for j in keep])
        direct = SmoothingSpline(rho=full.spline.rho_.numpy(), device="cpu").fit(t, Y)
        grid = np.linspace(2.0, 8.0, 500)
        np.testing.assert_allclose(loo.predict(grid).numpy(), direct.predict(grid).numpy())
        np.testing.assert_array_equal(loo.rho_.numpy(), full.spline.rho_.numpy())
        # On the full model's axis: the curves agree within the samples' noise.
        gap = np.abs(loo.predict(grid).numpy() - full.spline.predict(grid).numpy()).max(0)
        assert np.all(gap < 2 * data.noise)
    with pytest.raises(RegistrationError, match="leave_out=5 with 5 runs"):
        full.refit_without(data.runs, 5)


def test_fit_registered_checks_its_offsets() -> None:
    data = make_runs(3, n_channels=2, rates_hz=(200.0, 300.0), seed=1)
    with pytest.raises(RegistrationError, match="3 runs, but 2 offsets"):
        fit_registered(data.runs, [0.0, 0.1], device="cpu")


def test_a_channel_missing_in_the_reference_does_not_fail_the_fit() -> None:
    data = make_runs(4, n_channels=3, rates_hz=(200.0, 500.0), seed=8)
    runs = [(t, Y.copy()) for t, Y in data.runs]
    g = int(np.argmax([t.max() - t.min() for t, _ in data.runs]))
    runs[g][1][:, 1] = np.nan  # the reference never saw channel 1
    runs[0][1][:, 1] = np.nan  # nor did run 0
    res = fit_runs(runs, knots=600, device="cpu")
    assert res.reference_ == g
    assert np.abs(res.offsets_ - (data.offsets - data.offsets[g])).max() < 0.002
    s = np.linspace(2.0, 8.0, 300)
    model = res.spline.predict(s - data.offsets[g]).numpy()
    assert np.all(np.abs(model - data.truth(s)).max(0) < data.noise * 3)  # channel 1 too


def test_moments_of_runs_add_up_to_the_moments_of_their_union(rng: np.random.Generator) -> None:
    # The rounds' model without run r is the two-point reduction of the other runs' summed
    # moments: the same knots, weights and values as binning their pooled samples directly.
    import torch

    from trajcheck.model.binning import cell_moments, sum_moments, two_point_knots

    runs = [np.sort(rng.uniform(0.0, 5.0, 3000)) for _ in range(3)]
    noise = [0.05 * rng.standard_normal((3000, 2)) for _ in runs]
    ys = [np.stack([np.sin(3 * t), np.cos(t)], 1) + e for t, e in zip(runs, noise, strict=True)]
    K, width = 400, 5.0 / 400
    centre = torch.tensor(width * (np.arange(K) + 0.5))
    zero = torch.zeros(2, dtype=torch.float64)

    def moments(t: np.ndarray, y: np.ndarray):
        tt, yy = torch.tensor(t), torch.tensor(y)
        w = torch.ones(len(t), 2, dtype=torch.float64)
        index = (tt / width).floor().long().clamp(0, K - 1)
        return cell_moments(tt, yy, w, index, centre, width, zero, scatter=False)

    each = [moments(t, y) for t, y in zip(runs[1:], ys[1:], strict=True)]
    parts = two_point_knots(sum_moments(each))
    whole = two_point_knots(moments(np.concatenate(runs[1:]), np.concatenate(ys[1:])))
    torch.testing.assert_close(parts.knots, whole.knots, rtol=0, atol=1e-12)
    torch.testing.assert_close(parts.W, whole.W, rtol=0, atol=1e-9)
    torch.testing.assert_close(parts.Y, whole.Y, rtol=0, atol=1e-10)


def test_offsets_beyond_max_offset_are_clamped_and_said() -> None:
    data = make_runs(6, n_channels=3, rates_hz=(200.0, 500.0), max_offset_s=0.3, seed=9)
    runs = [(t.copy(), Y) for t, Y in data.runs]
    g = int(np.argmax([t.max() - t.min() for t, _ in runs]))
    far = (g + 1) % len(runs)
    runs[far] = (runs[far][0] - 0.45, runs[far][1])  # this run's model time is 0.45 s later
    res = fit_runs(runs, knots=600, max_offset_s=0.2, device="cpu")
    assert np.all(np.abs(res.offsets_) <= 0.2)
    truth = data.offsets - data.offsets[g]
    truth[far] += 0.45
    inside = np.abs(truth) < 0.18
    assert np.abs(res.offsets_ - truth)[inside].max() < 0.002
    assert res.clamped_[far]
    assert res.report()["clamped"] == np.nonzero(res.clamped_)[0].tolist()


def test_registration_converges_to_its_tolerance_or_says_so() -> None:
    from trajcheck.model import RegistrationWarning

    data = make_runs(8, n_channels=3, rates_hz=(200.0, 500.0), seed=10)
    res = fit_runs(data.runs, knots=600, tol_s=1e-6, device="cpu")
    changes = [np.abs(b - a).max() for a, b in zip(res.history_, res.history_[1:], strict=False)]
    assert res.converged_
    assert res.change_s_ <= 1e-6
    assert changes[-1] == res.change_s_
    assert res.rounds_ <= 6  # the joint step: no slow (R - 2) / (R - 1) contraction
    truth = data.offsets - data.offsets[res.reference_]
    assert np.abs(res.offsets_ - truth).max() < 0.002
    with pytest.warns(RegistrationWarning, match="did not converge: after 1 round"):
        once = fit_runs(data.runs, knots=600, n_iter=1, tol_s=1e-12, device="cpu")
    assert not once.converged_
    assert once.rounds_ == 1
    assert once.report()["converged"] is False
    assert once.report()["change_s"] > 1e-12


@pytest.mark.parametrize(("order", "gap"), [(2, True), (3, True), (2, False)])
def test_curve_without_a_run_is_the_refit_read_on_a_grid(order: int, gap: bool) -> None:
    # The detector's leave-one-out curves: the grid joins the knots with zero weight and only
    # its states are stored; the same curve as refit_without's spline, value and slope.
    data = make_runs(5, n_channels=3, rates_hz=(200.0, 500.0), dropout=0.0, seed=13)
    runs = [(t, Y.copy()) for t, Y in data.runs]
    if gap:  # a channel with its own gap: a weight group of its own
        runs[1][1][100:400, 2] = np.nan
    else:  # every channel the same weights: the basis keeps one weight column
        assert not any(np.isnan(Y).any() for _, Y in runs)
    full = fit_runs(runs, order=order, knots=None, device="cpu")
    grid = np.linspace(-0.5, 10.5, 2001)  # beyond the data too
    for r in (0, 3):
        value, slope = full.curve_without(runs, r, grid)
        spline = full.refit_without(runs, r)
        for k, got in ((0, value), (1, slope)):
            want = spline.predict(grid, k).numpy()
            err = np.abs(got.numpy() - want).max(0) / np.abs(want).max(0)
            assert err.max() < 1e-10, (r, k, err)
