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
    assert res.offsets_[0] == 0.0
    assert res.scales_[0] == 1.0
    estimated = res.offsets_ - res.offsets_[0]
    true = data.offsets - data.offsets[0]
    assert np.abs(true).max() > 0.2  # the test needs real shifts
    assert np.abs(estimated - true).max() < 0.002


def test_registration_makes_the_model_sharp() -> None:
    data = make_runs(6, n_channels=3, rates_hz=(200.0, 500.0), seed=4)
    s = np.linspace(2.0, 8.0, 3000)
    truth = data.truth(s)
    errors = {}
    for register in (True, False):
        res = fit_runs(data.runs, register=register, knots=600, device="cpu")
        # Model axis = run 0's clock: truth time s is model time s - offset_0 (+ est. offset 0).
        model = res.spline.predict(s - data.offsets[0]).numpy()
        errors[register] = np.abs(model - truth).max(0) / data.noise
    assert errors[True].max() < 1.0  # within the noise of one sample
    assert errors[False].min() > 5.0  # pooling shifted runs unregistered smears the model


def test_time_scale_is_recovered() -> None:
    data = make_runs(6, n_channels=3, rates_hz=(200.0, 500.0), time_scale=0.01, seed=5)
    res = fit_runs(data.runs, time_scale=True, knots=600, device="cpu")
    scales = res.scales_ / res.scales_[0]
    np.testing.assert_allclose(scales, data.scales / data.scales[0], atol=5e-4)
    # offsets relative to run 0, in run 0's time units: s = k t + o
    true = (data.offsets - data.offsets[0]) / data.scales[0]
    assert np.abs(res.offsets_ - true).max() < 0.005
    # model_time maps each run's clock onto the model axis (run 0's clock): s = k t + o.
    for r, (t, _) in enumerate(data.runs):
        want = (data.scales[r] * t + data.offsets[r] - data.offsets[0]) / data.scales[0]
        assert np.abs(res.model_time(r, t) - want).max() < 0.01


def test_register_a_new_run_against_the_model() -> None:
    data = make_runs(5, n_channels=3, rates_hz=(200.0, 500.0), seed=6)
    res = fit_runs(data.runs[:4], knots=600, device="cpu")
    t, Y = data.runs[4]
    offset, scale = res.register(t, Y)
    assert scale == 1.0
    assert abs(offset - (data.offsets[4] - data.offsets[0])) < 0.002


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
    true = data.offsets - data.offsets[0]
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


def test_a_channel_missing_in_run_0_does_not_fail_the_fit() -> None:
    data = make_runs(4, n_channels=3, rates_hz=(200.0, 500.0), seed=8)
    runs = [(t, Y.copy()) for t, Y in data.runs]
    runs[0][1][:, 1] = np.nan  # run 0 never saw channel 1
    res = fit_runs(runs, knots=600, device="cpu")
    assert np.abs(res.offsets_ - (data.offsets - data.offsets[0])).max() < 0.002
    s = np.linspace(2.0, 8.0, 300)
    model = res.spline.predict(s - data.offsets[0]).numpy()
    assert np.all(np.abs(model - data.truth(s)).max(0) < data.noise * 3)  # channel 1 too
