"""Baselines: resampling round trip, each method on synthetic gait-like runs, calibration."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from trajcheck.eval.baselines import (
    CALIBRATION_PARAMS,
    METHODS,
    BaselineDataError,
    BaselineDependencyError,
    CalibratedBaseline,
    grid_of,
    make_method,
    require_module,
    resample,
    run_arrays,
    to_samples,
)
from trajcheck.eval.detect import MIN_TRAINING_RUNS, Detector, threshold_from_loo
from trajcheck.eval.errors import NotFittedError

CHANNELS = ["a.position", "b.position", "b.effort"]


def _run(
    rng: np.random.Generator, run_id: str, *, gain: float = 1.0, duration: float = 6.0
) -> pd.DataFrame:
    """An irregular, shifted, gait-like run; `gain` scales b.effort from t = 2 s on."""
    shift = rng.uniform(-0.3, 0.3)
    t = np.sort(rng.uniform(0.0, duration, int(duration * 120)))
    t -= t[0]
    s = t + shift
    # Stand, walk from 1 s (ramping in), stand again: shifts are absorbed where nothing moves.
    walk = np.clip(s - 1.0, 0.0, 0.5) / 0.5 * (s < 5.0)
    y = np.stack(
        [
            walk * np.sin(2 * np.pi * s),
            walk * np.cos(2 * np.pi * s) * 0.5,
            10 * walk * np.sin(2 * np.pi * s) ** 2,
        ],
        axis=1,
    )
    y[:, 2] *= np.where(t >= 2.0, gain, 1.0)
    y += rng.normal(0, [0.02, 0.02, 0.3], y.shape)
    return pd.DataFrame({"run_id": run_id, "t": t, **dict(zip(CHANNELS, y.T, strict=True))})


def test_resample_is_exact_for_lines_and_maps_back() -> None:
    t = np.array([0.0, 0.3, 0.35, 1.0])
    Y = np.stack([2 * t + 1, np.where(t > 0.5, np.nan, -t)], axis=1)
    grid = grid_of(t, 10.0)
    assert grid.tolist() == pytest.approx([0.1 * k for k in range(11)])
    Z = resample(t, Y, grid)
    assert Z[:, 0] == pytest.approx(2 * grid + 1)
    assert Z[:4, 1] == pytest.approx(-grid[:4])  # the missing samples are skipped
    assert to_samples(grid, Z[:, 0], t) == pytest.approx(2 * t + 1)
    assert to_samples(grid, Z, t).shape == (4, 2)
    assert np.isnan(resample(t, np.full((4, 1), np.nan), grid)).all()
    assert grid_of(np.empty(0), 10.0).size == 0


@pytest.mark.parametrize("name", sorted(METHODS))
def test_each_method_flags_the_amplified_channel_and_passes_normal_runs(
    name: str, rng: np.random.Generator
) -> None:
    module = {"stumpy-mp": "stumpy", "dtw-nn": "dtw", "pyod-lof": "pyod"}[name]
    pytest.importorskip(module)
    train = run_arrays(pd.concat([_run(rng, f"n{i}") for i in range(6)]), CHANNELS)
    test = [_run(rng, "ok"), _run(rng, "bad", gain=2.0), _run(rng, "short", duration=4.0)]
    base = CalibratedBaseline(method=name, rate_hz=20.0).fit(train, CHANNELS)
    samples, runs = base.score(run_arrays(pd.concat(test), CHANNELS))
    verdict = dict(zip(runs["run_id"], runs["verdict"], strict=True))
    assert verdict["bad"] == "anomalous"
    assert verdict["ok"] == "normal"
    assert verdict["short"] == "normal"
    # Every raw sample gets a score: mapped back to the raw timestamps, not the grid.
    assert len(samples) == sum(len(df) for df in test)
    bad = samples[samples["run_id"] == "bad"]
    late = bad.loc[bad["t"] > 2.5, "label"].eq("anomalous").mean()
    early = bad.loc[bad["t"] < 1.5, "label"].eq("anomalous").mean()
    assert late > early
    row = runs.set_index("run_id").loc["bad"]
    assert row["statistic"] > row["threshold"]
    assert row["first_anomaly_s"] >= 1.5
    if name != "pyod-lof":  # LOF has no per-channel score: no attribution
        assert row["top_channels"][0] == "b.effort"
    # The run threshold is the detector's rule on the leave-one-run-out statistics, at the
    # whole false-alarm rate (one run statistic), no margin: 6 runs cannot rank 5 %, so the
    # log-normal predictive bound exp(m + t_5(0.95) sd sqrt(1 + 1/6)).
    assert base.loo_statistics_.shape == (6,)
    assert base.threshold_ == threshold_from_loo(base.loo_statistics_, 0.05, 1.0)
    assert base.calibration_.rule == "parametric"
    assert base.calibration_.rate == 0.05
    assert base.calibration_.runs_for_guarantee == 19
    logs = np.log(base.loo_statistics_)
    bound = np.exp(logs.mean() + stats.t.ppf(0.95, 5) * logs.std(ddof=1) * np.sqrt(7 / 6))
    assert base.threshold_ == pytest.approx(bound, rel=1e-12)


def test_calibration_is_the_detectors() -> None:
    """Defaults come from `Detector`; a value given is used; a misspelt one is refused."""
    base = CalibratedBaseline(method="pyod-lof", smooth_s=0.5)
    detector = Detector().get_params()
    for name in CALIBRATION_PARAMS:
        want = 0.5 if name == "smooth_s" else detector[name]
        assert getattr(base, name) == want, name
    with pytest.raises(TypeError, match=r"unknown parameter.*false_alarm"):
        CalibratedBaseline(method="pyod-lof", false_alarm=0.1)


def test_leave_one_run_out_scores_each_run_without_it(rng: np.random.Generator) -> None:
    """A training run scored by the full fit matches itself (DTW distance 0); its
    leave-one-run-out statistic, from a fit without it, does not."""
    pytest.importorskip("dtw")
    train = run_arrays(pd.concat([_run(rng, f"n{i}") for i in range(6)]), CHANNELS)
    base = CalibratedBaseline(method="dtw-nn").fit(train, CHANNELS)
    _, runs = base.score(train[:2])
    assert (runs["statistic"] == 0.0).all()
    assert (base.loo_statistics_ > 0.0).all()


def test_baseline_errors_say_what_is_wrong(rng: np.random.Generator) -> None:
    few = MIN_TRAINING_RUNS - 1
    runs = run_arrays(pd.concat([_run(rng, f"n{i}") for i in range(few)]), CHANNELS)
    with pytest.raises(BaselineDataError, match=f"at least {MIN_TRAINING_RUNS} training runs"):
        CalibratedBaseline(method="pyod-lof").fit(runs, CHANNELS)
    with pytest.raises(BaselineDataError, match=r"run x lacks column\(s\) b.effort"):
        run_arrays(_run(rng, "x").drop(columns=["b.effort"]), CHANNELS)
    with pytest.raises(NotFittedError, match="not fitted yet"):
        CalibratedBaseline(method="pyod-lof").score(runs)
    with pytest.raises(ValueError, match="unknown baseline 'svm'"):
        make_method("svm")
    with pytest.raises(BaselineDependencyError, match=r"needs nopkg.*\[baselines\]"):
        require_module("trajcheck_no_such_module", "nopkg")


def test_channel_count_must_match_the_fit(rng: np.random.Generator) -> None:
    pytest.importorskip("pyod")
    train = run_arrays(pd.concat([_run(rng, f"n{i}") for i in range(6)]), CHANNELS)
    base = CalibratedBaseline(method="pyod-lof").fit(train, CHANNELS)
    with pytest.raises(BaselineDataError, match="has 2 channels, the baseline was fitted on 3"):
        base.score(run_arrays(_run(rng, "x"), CHANNELS[:2]))


def test_baselines_are_deterministic(rng: np.random.Generator) -> None:
    pytest.importorskip("dtw")
    frames = pd.concat([_run(rng, f"n{i}") for i in range(6)])
    train = run_arrays(frames, CHANNELS)
    a = CalibratedBaseline(method="dtw-nn").fit(train, CHANNELS).score(train[:1])
    b = CalibratedBaseline(method="dtw-nn").fit(train, CHANNELS).score(train[:1])
    pd.testing.assert_frame_equal(a[0], b[0])
