"""A baseline method behind trajcheck's run decision, scored in the SCORES layout.

So that a comparison measures the detectors more than their thresholds, every baseline gets
what trajcheck's `Detector` uses, through the detector's own code (`eval/detect/calibration.py`,
docs/method.md §6): the calibration parameters and their defaults (`CALIBRATION_PARAMS`, read
from `Detector`'s signature), the same minimum number of training runs (`MIN_TRAINING_RUNS`),
channels standardised by the pooled training mean and sd, the windowed run statistic
(`run_statistic`: max over time of the mean capped score over `smooth_s`, 1 = the sample
threshold), the run threshold rule on leave-one-run-out statistics (`calibrate_runs`, with
`run_rule` and `loo_margin`: conformal rank where R allows the rate, else parametric, the rule
and the rate it delivers recorded in `calibration_`), the first alarm (`first_alarm`) and the
verdict and label vocabulary.

How it differs from the detector, exactly:
- sample scores: one score per sample (the method's overall score), not one per joint group,
  so the run statistic has no max over groups; the per-sample threshold is the empirical
  (1 - sample_alpha) quantile of the pooled leave-one-run-out training scores (the baselines
  have no distribution theory for a predictive quantile);
- run statistics: only the windowed statistic, not the whole-run mean as well; the rule is
  the detector's with one statistic (the conformal rank of the LOO values, or the log-normal
  predictive bound), so the run-level rate aimed at, and what is promised of it, are the same;
- scale: `statistic` and `threshold` in the runs frame are the windowed statistic and its
  threshold (the detector reports its statistics over their thresholds, threshold 1);
- first alarm: only from the windowed statistic (the detector has a rule for runs flagged by
  the whole-run mean alone); the leave-one-run-out fits refit only the method, on the full
  fit's standardisation.
Runs are resampled to a uniform grid for the method and its scores read back at every raw
timestamp, so every method is judged on the same samples.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from trajcheck.eval.baselines.methods import Method, make_method
from trajcheck.eval.baselines.resample import grid_of, resample, to_samples
from trajcheck.eval.detect.calibration import (
    RunCalibration,
    calibrate_runs,
    first_alarm,
    run_statistic,
)
from trajcheck.eval.detect.estimator import MIN_TRAINING_RUNS, Detector
from trajcheck.eval.detect.labels import ANOMALOUS, NORMAL, UNKNOWN, run_verdict
from trajcheck.eval.errors import BaselineDataError, NotFittedError

__all__ = [
    "CALIBRATION_PARAMS",
    "BaselineDataError",
    "CalibratedBaseline",
    "RunArrays",
    "calibration_defaults",
    "run_arrays",
]

#: The detector parameters a baseline takes over, so both decide runs by the same rule.
CALIBRATION_PARAMS = (
    "sample_alpha",
    "false_alarm_rate",
    "run_rule",
    "loo_margin",
    "smooth_s",
    "cap",
    "min_known_fraction",
)

#: One run as (run_id, t (N,) seconds sorted, Y (N, C) raw channel values, NaN = missing).
RunArrays = tuple[str, np.ndarray, np.ndarray]


def run_arrays(
    runs: pd.DataFrame | Iterable[tuple[str, pd.DataFrame]], channels: Sequence[str]
) -> list[RunArrays]:
    """Runs in the lake's layout (a frame with run_id, or (run_id, frame) pairs) as arrays."""
    pairs = (
        [(str(k), g) for k, g in runs.groupby("run_id", sort=False, observed=True)]
        if isinstance(runs, pd.DataFrame)
        else [(str(k), g) for k, g in runs]
    )
    out = []
    for run_id, df in pairs:
        missing = [c for c in ("t", *channels) if c not in df.columns]
        if missing:
            raise BaselineDataError(
                f"run {run_id} lacks column(s) {', '.join(missing[:6])}"
                + (" ..." if len(missing) > 6 else "")
            )
        df = df.sort_values("t", kind="stable")
        y = df[list(channels)].to_numpy(dtype=np.float64, na_value=np.nan)
        out.append((run_id, df["t"].to_numpy(dtype=np.float64), y))
    return out


@dataclass(frozen=True)
class _Scored:
    score: np.ndarray  # (N,) raw method score at the raw samples
    per_channel: np.ndarray | None  # (N, C)


def calibration_defaults() -> dict[str, Any]:
    """`Detector`'s defaults of the `CALIBRATION_PARAMS`: the one place they are set."""
    params = inspect.signature(Detector).parameters
    return {name: params[name].default for name in CALIBRATION_PARAMS}


class CalibratedBaseline:
    """A baseline (`methods.METHODS`) with trajcheck's calibration; sklearn-like estimator.

    method: "stumpy-mp", "dtw-nn" or "pyod-lof"; params: its keyword parameters.
    rate_hz: the uniform grid the method sees, Hz. calibration: any of `CALIBRATION_PARAMS`
    (sample_alpha, false_alarm_rate, run_rule, loo_margin, smooth_s in s, cap,
    min_known_fraction), as in
    `trajcheck.eval.detect.Detector` and with its defaults (pass the detector's values).
    """

    # Set from `calibration_defaults()` and the keyword arguments (see CALIBRATION_PARAMS).
    sample_alpha: float
    false_alarm_rate: float
    run_rule: str
    loo_margin: float
    smooth_s: float
    cap: float
    min_known_fraction: float

    def __init__(
        self,
        *,
        method: str,
        params: dict[str, Any] | None = None,
        rate_hz: float = 25.0,
        **calibration: Any,
    ) -> None:
        unknown = sorted(set(calibration) - set(CALIBRATION_PARAMS))
        if unknown:
            raise TypeError(
                f"CalibratedBaseline got unknown parameter(s) {', '.join(unknown)}; "
                f"calibration parameters are {', '.join(CALIBRATION_PARAMS)}"
            )
        self.method = method
        self.params = params
        self.rate_hz = rate_hz
        for name, value in (calibration_defaults() | calibration).items():
            setattr(self, name, value)

    def _new(self) -> Method:
        return make_method(self.method, **(self.params or {}))

    def _grid(self, t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        grid = grid_of(t, self.rate_hz)
        return grid, (resample(t, y, grid) - self.mean_) / self.scale_

    def _score(self, method: Method, t: np.ndarray, y: np.ndarray) -> _Scored:
        grid, z = self._grid(t, y)
        overall, per = method.score(z)
        return _Scored(
            to_samples(grid, overall, t), None if per is None else to_samples(grid, per, t)
        )

    def fit(self, runs: Sequence[RunArrays], channels: Sequence[str]) -> CalibratedBaseline:
        """Fit on normal training runs: at least MIN_TRAINING_RUNS (6), as the detector."""
        if len(runs) < MIN_TRAINING_RUNS:
            raise BaselineDataError(
                f"a baseline needs at least {MIN_TRAINING_RUNS} training runs for "
                f"leave-one-run-out calibration (as the detector), got {len(runs)}"
            )
        pooled = np.concatenate([y for _, _, y in runs])
        self.channels_ = list(channels)
        self.mean_ = np.nan_to_num(np.nanmean(pooled, axis=0))
        sd = np.nan_to_num(np.nanstd(pooled, axis=0))
        self.scale_ = np.where(sd > 1e-9 * np.maximum(1.0, np.abs(self.mean_)), sd, 1.0)
        self.run_ids_ = [r for r, _, _ in runs]
        grids = [self._grid(t, y)[1] for _, t, y in runs]
        loo: list[_Scored] = []
        for r, (_, t, y) in enumerate(runs):
            others = [g for j, g in enumerate(grids) if j != r]
            loo.append(self._score(self._new().fit(others), t, y))
        pooled_scores = np.concatenate([s.score for s in loo])
        self.sample_threshold_ = _positive_quantile(pooled_scores, 1 - self.sample_alpha)
        if all(s.per_channel is not None for s in loo):
            per = np.concatenate([s.per_channel for s in loo if s.per_channel is not None])
            self.channel_thresholds_ = np.array(
                [_positive_quantile(per[:, c], 1 - self.sample_alpha) for c in range(per.shape[1])]
            )
        else:
            self.channel_thresholds_ = None
        self.loo_statistics_ = np.array(
            [
                run_statistic(
                    t, s.score / self.sample_threshold_, window_s=self.smooth_s, cap=self.cap
                ).value
                for (_, t, _), s in zip(runs, loo, strict=True)
            ]
        )
        self.calibration_: RunCalibration = calibrate_runs(
            self.loo_statistics_[:, None],
            self.false_alarm_rate,
            rule=self.run_rule,
            margin=self.loo_margin,
        )
        self.threshold_ = self.calibration_.thresholds[0]
        self.method_ = self._new().fit(grids)
        return self

    def score(
        self, runs: Sequence[RunArrays], *, top: int = 3
    ) -> tuple[pd.DataFrame, pd.DataFrame]:
        """(samples, runs) frames in the SCORES layout (run_id, t, score, label; verdict, ...)."""
        if not hasattr(self, "method_"):
            raise NotFittedError("this baseline is not fitted yet: call fit(runs, channels)")
        parts, rows = [], []
        for run_id, t, y in runs:
            if y.shape[1] != len(self.channels_):
                raise BaselineDataError(
                    f"run {run_id} has {y.shape[1]} channels, the baseline was fitted on "
                    f"{len(self.channels_)}"
                )
            s = self._score(self.method_, t, y)
            score = s.score / self.sample_threshold_
            rs = run_statistic(t, score, window_s=self.smooth_s, cap=self.cap)
            known = np.isfinite(score)
            anomalous = rs.value > self.threshold_
            known_fraction = float(known.mean()) if len(t) else 0.0
            verdict = run_verdict(anomalous, known_fraction, self.min_known_fraction)
            label = np.where(~known, UNKNOWN, np.where(score > 1.0, ANOMALOUS, NORMAL))
            parts.append(pd.DataFrame({"run_id": run_id, "t": t, "score": score, "label": label}))
            rows.append(
                {
                    "run_id": run_id,
                    "verdict": verdict,
                    "statistic": rs.value,
                    "threshold": self.threshold_,
                    "first_anomaly_s": (
                        first_alarm(t, score, rs.smoothed, self.threshold_, self.smooth_s)
                        if anomalous
                        else float("nan")
                    ),
                    "top_channels": self._top(s, score > 1.0, top) if anomalous else [],
                }
            )
        samples = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
        return samples, pd.DataFrame(rows)

    def _top(self, s: _Scored, flagged: np.ndarray, top: int) -> list[str]:
        if s.per_channel is None or self.channel_thresholds_ is None:
            return []
        excess = np.nan_to_num(s.per_channel / self.channel_thresholds_, nan=0.0)
        rows = flagged if flagged.any() else np.ones(len(flagged), dtype=bool)
        contrib = np.maximum(excess[rows] - 1.0, 0.0).sum(axis=0)
        if not (contrib > 0).any():
            contrib = excess[rows].sum(axis=0)
        order = np.argsort(-contrib, kind="stable")
        return [self.channels_[i] for i in order[:top] if contrib[i] > 0]


def _positive_quantile(values: np.ndarray, q: float) -> float:
    v = values[np.isfinite(values)]
    if v.size == 0:
        raise BaselineDataError("the baseline scored no training sample: runs too short?")
    thr = float(np.quantile(v, q))
    # Scores are distances (>= 0); a zero threshold would make every ratio infinite.
    return thr if thr > 0 else float(np.max(v)) or 1.0
