"""A baseline method behind trajcheck's own decision rule, scored in the SCORES layout.

So that a comparison measures the detectors and not their thresholds, every baseline gets what
trajcheck's `Detector` does (eval/detector.py, eval/calibration.py):
- channels standardised by the pooled training mean and sd;
- the per-sample threshold at the same tail probability `sample_alpha`, here the empirical
  (1 - sample_alpha) quantile of leave-one-run-out scores of the training samples (the
  baselines have no distribution theory to give a predictive quantile);
- the same run statistic (max windowed mean of capped scores, 1 = the sample threshold) and
  the same run threshold from leave-one-run-out statistics at the same false-alarm rate.
Runs are resampled to a uniform grid for the method and its scores read back at every raw
timestamp, so every method is judged on the same samples.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from trajcheck.eval.baselines.methods import Method, make_method
from trajcheck.eval.baselines.resample import grid_of, resample, to_samples
from trajcheck.eval.detect.calibration import first_alarm, run_statistic, threshold_from_loo
from trajcheck.eval.errors import BaselineDataError

__all__ = ["BaselineDataError", "CalibratedBaseline", "RunArrays", "run_arrays"]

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


class CalibratedBaseline:
    """A baseline (`methods.METHODS`) with trajcheck's calibration; sklearn-like estimator.

    method: "stumpy-mp", "dtw-nn" or "pyod-lof"; params: its keyword parameters.
    rate_hz: the uniform grid the method sees. sample_alpha, false_alarm_rate, smooth_s, cap,
    min_known_fraction: as in `trajcheck.eval.detect.Detector` (pass the detector's values).
    """

    def __init__(
        self,
        *,
        method: str,
        params: dict[str, Any] | None = None,
        rate_hz: float = 25.0,
        sample_alpha: float = 0.01,
        false_alarm_rate: float = 0.05,
        smooth_s: float = 0.2,
        cap: float = 10.0,
        min_known_fraction: float = 0.5,
    ) -> None:
        self.method = method
        self.params = params
        self.rate_hz = rate_hz
        self.sample_alpha = sample_alpha
        self.false_alarm_rate = false_alarm_rate
        self.smooth_s = smooth_s
        self.cap = cap
        self.min_known_fraction = min_known_fraction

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
        """Fit on normal training runs (at least 3, for leave-one-run-out calibration)."""
        if len(runs) < 3:
            raise BaselineDataError(
                f"a baseline needs at least 3 training runs for leave-one-run-out "
                f"calibration, got {len(runs)}"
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
        self.threshold_ = threshold_from_loo(self.loo_statistics_, self.false_alarm_rate)
        self.method_ = self._new().fit(grids)
        return self

    def score(
        self, runs: Sequence[RunArrays], *, top: int = 3
    ) -> tuple[pd.DataFrame, pd.DataFrame]:
        """(samples, runs) frames in the SCORES layout (run_id, t, score, label; verdict, ...)."""
        if not hasattr(self, "method_"):
            raise BaselineDataError("this baseline is not fitted yet: call fit(runs, channels)")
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
            verdict = (
                "anomalous"
                if anomalous
                else ("unknown" if known_fraction < self.min_known_fraction else "normal")
            )
            label = np.where(~known, "unknown", np.where(score > 1.0, "anomalous", "normal"))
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
