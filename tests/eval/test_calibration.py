"""The run threshold rule (docs/method.md §6.3) and the measures of what it delivers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special, stats

from trajcheck.eval.detect.calibration import (
    RunCalibration,
    calibrate_runs,
    clopper_pearson,
    conformal_runs_needed,
    exceedances,
)
from trajcheck.eval.errors import TrainingDataError


def _pairs(rng: np.random.Generator, shape: tuple[int, ...], rho: float) -> np.ndarray:
    """Log-normal (window, whole-run) statistic pairs with log correlation rho; shape + (2,)."""
    z = rng.multivariate_normal([0.0, -1.5], [[0.09, 0.3 * 0.2 * rho], [0.3 * 0.2 * rho, 0.04]],
                                shape)  # fmt: skip
    return np.exp(z)


def _flag_rate(cal: RunCalibration, new: np.ndarray) -> np.ndarray:
    return (new > np.asarray(cal.thresholds)).any(-1)


def test_runs_needed_for_a_conformal_guarantee() -> None:
    # 1 / (R + 1) <= rate: 19 runs for 5 %, 9 for 10 %, 99 for 1 %.
    assert [conformal_runs_needed(r) for r in (0.05, 0.1, 0.01, 0.2)] == [19, 9, 99, 4]


def test_auto_is_parametric_below_and_conformal_from_the_runs_needed(
    rng: np.random.Generator,
) -> None:
    ten = calibrate_runs(_pairs(rng, (10,), 0.5), 0.05)
    assert (ten.rule, ten.k, ten.rate, ten.runs_for_guarantee) == ("parametric", 0, 0.05, 19)
    twenty = calibrate_runs(_pairs(rng, (20,), 0.5), 0.05)
    assert (twenty.rule, twenty.k) == ("conformal", 1)
    assert twenty.rate == pytest.approx(1 / 21)
    forty = calibrate_runs(_pairs(rng, (40,), 0.5), 0.05)
    assert (forty.k, forty.rate) == (2, pytest.approx(2 / 41))
    with pytest.raises(TrainingDataError, match=r"needs at least 19 training runs.*got 10"):
        calibrate_runs(_pairs(rng, (10,), 0.5), 0.05, rule="conformal")
    with pytest.raises(TrainingDataError, match="run_rule 'bonferroni'"):
        calibrate_runs(_pairs(rng, (10,), 0.5), 0.05, rule="bonferroni")


def test_parametric_level_is_the_gaussian_copula_level(rng: np.random.Generator) -> None:
    loo = _pairs(rng, (10,), 0.6)
    cal = calibrate_runs(loo, 0.05, rule="parametric")
    logs = np.log(loo)
    rho = np.corrcoef(logs.T)[0, 1]
    assert cal.correlation == pytest.approx(rho, rel=1e-12)
    # P(max(Z1, Z2) > q) = 5 % under the bivariate normal with that correlation.
    q = special.ndtri(cal.level)
    joint = stats.multivariate_normal([0, 0], [[1, rho], [rho, 1]]).cdf([q, q])
    assert 1 - joint == pytest.approx(0.05, abs=1e-5)
    # Between the full rate (identical statistics) and Sidak (independent); no Bonferroni.
    assert 0.95 < cal.level < np.sqrt(0.95)
    z = stats.t.ppf(cal.level, 9) * np.sqrt(1.1)
    want = np.exp(logs.mean(0) + z * logs.std(0, ddof=1))
    np.testing.assert_allclose(cal.thresholds, want, rtol=1e-12)
    assert len(cal.normality_p) == 2
    assert all(0 <= p <= 1 for p in cal.normality_p)
    stricter = calibrate_runs(loo, 0.05, rule="parametric", margin=1.5)
    np.testing.assert_allclose(stricter.thresholds, 1.5 * want, rtol=1e-12)


def test_parametric_rate_is_the_stated_rate_for_lognormal_statistics(
    rng: np.random.Generator,
) -> None:
    # Over many training sets of 10 runs, a new run is flagged 5 % of the time.
    hits = []
    for _ in range(3000):
        x = _pairs(rng, (11,), 0.6)
        hits.append(_flag_rate(calibrate_runs(x[:10], 0.05, rule="parametric"), x[10]))
    assert np.mean(hits) == pytest.approx(0.05, abs=0.012)


def test_conformal_rate_is_at_most_k_over_r_plus_one(rng: np.random.Generator) -> None:
    # Heavy-tailed statistics (not log-normal): the rank rule still holds its rate.
    hits = []
    for _ in range(3000):
        x = np.exp(rng.standard_t(2, size=(20, 2)) * [0.3, 0.2])
        cal = calibrate_runs(x[:19], 0.05)
        assert cal.rule == "conformal"
        hits.append(_flag_rate(cal, x[19]))
    # <= 1/20 = 5 %, and not much below it (the same standardisation for old and new runs).
    assert 0.05 - 0.015 < np.mean(hits) < 0.05 + 0.012


def test_conformal_one_statistic_is_the_kth_largest() -> None:
    x = np.arange(1.0, 21.0)  # 20 runs, 5 %: k = 1, the largest
    cal = calibrate_runs(x, 0.05)
    assert cal.thresholds == (20.0,)
    assert calibrate_runs(x, 0.1).thresholds == (19.0,)  # k = 2 of 21


def test_calibration_round_trips_through_a_dict(rng: np.random.Generator) -> None:
    cal = calibrate_runs(_pairs(rng, (12,), 0.3), 0.05)
    assert RunCalibration.from_dict(cal.as_dict()) == cal


def test_clopper_pearson_interval() -> None:
    lo, hi = clopper_pearson(0, 10)
    assert lo == 0.0
    assert hi == pytest.approx(1 - 0.025**0.1, rel=1e-12)
    lo, hi = clopper_pearson(5, 100)
    assert (lo, hi) == (pytest.approx(0.016431, abs=1e-6), pytest.approx(0.112835, abs=1e-6))
    assert clopper_pearson(10, 10)[1] == 1.0


def test_exceedances_count_p_below_alpha_from_one_scale() -> None:
    beta = 0.01
    p = np.array([[0.5, 0.02], [0.005, np.nan], [0.0005, 0.009]])
    score = np.log(p) / np.log(beta)
    got = exceedances(score, (0.01, 0.001), beta)
    np.testing.assert_array_equal(got, [[2, 1], [1, 0]])


def test_conformal_with_tied_statistics_does_not_put_the_threshold_at_the_median() -> None:
    # 15 of 20 runs at the same whole-run value (MAD 0): the scale falls back to the sd, and the
    # threshold stays above every training value instead of collapsing onto the median.
    tw = np.linspace(0.5, 3.0, 20)
    tr = np.r_[np.full(15, 0.35), [0.4, 0.45, 0.5, 0.7, 0.9]]
    cal = calibrate_runs(np.stack([tw, tr], 1), 0.05)
    assert cal.rule == "conformal"
    assert cal.thresholds[0] >= tw.max()
    assert cal.thresholds[1] >= tr.max()
