"""The run-level decision: a smoothed exceedance statistic and its calibrated threshold.

Per-sample labels alone cannot decide a run: with ~10 training runs even well-calibrated
per-sample quantiles flag almost every normal run somewhere (docs/method.md §6). A run is
judged by two statistics of its capped sample scores (1 = the sample threshold), each per joint
group, max over groups: the maximum over time of a short windowed mean (sudden events: a trip,
a fall; brief spikes are averaged away) and the whole-run mean (faults present all along, too
small for any one window). Each is calibrated at half the false-alarm rate (Bonferroni).

The threshold is calibrated on leave-one-run-out statistics of the training runs (each run
scored by a model that never saw it). With ~10 runs an empirical 95 % quantile does not exist, so
we extrapolate: the predictive upper (1 - alpha) bound for a new run under a log-normal fit,
exp(m + t_{R-1}(1 - alpha) sd sqrt(1 + 1/R)) (it accounts for m and sd being estimated from R
values), and never less than a margin (default 1.5) times the largest LOO statistic. The max of
R values sits near the 1 - 1/(R + 1) quantile (about 91 % for 10 runs), short of 95 %; and the
LOO statistics of gait runs are heavy-tailed (one atypical run in ten is common, and it inflates
the log-normal sd less than it moves the tail), so the margin is the conservative side of that
extrapolation. No training run, scored fairly, is flagged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = [
    "RunStatistic",
    "first_alarm",
    "run_mean_statistic",
    "run_statistic",
    "threshold_from_loo",
]


@dataclass(frozen=True)
class RunStatistic:
    """The windowed statistic of one run.

    value: max over windows of the mean capped score (0 when no window has enough samples).
    smoothed: (N,) windowed mean at each sample (NaN where unknown or too few samples).
    """

    value: float
    smoothed: np.ndarray


def run_statistic(
    t: np.ndarray, score: np.ndarray, *, window_s: float, cap: float, min_samples: int = 3
) -> RunStatistic:
    """Max of the windowed mean of min(score, cap) over |t' - t| <= window_s / 2.

    t: (N,) seconds, sorted. score: (N,) or (N, G) sample scores (1 = sample threshold), NaN =
    unknown (left out of every window). With groups, each group is smoothed on its own and the
    statistic is the max over groups: a fault in one joint is not diluted by the others, and the
    normal baseline does not grow with the number of joints as a per-sample max would.
    smoothed: (N,) max over groups of the windowed means.
    """
    sc = score[:, None] if score.ndim == 1 else score
    smoothed = np.full(sc.shape, np.nan)
    lo = np.searchsorted(t, t - window_s / 2, side="left")
    hi = np.searchsorted(t, t + window_s / 2, side="right")
    for g in range(sc.shape[1]):
        known = np.isfinite(sc[:, g])
        if not known.any():
            continue
        v = np.where(known, np.minimum(sc[:, g], cap), 0.0)
        cs = np.concatenate([[0.0], np.cumsum(v)])
        cn = np.concatenate([[0], np.cumsum(known)])
        n = cn[hi] - cn[lo]
        mean = (cs[hi] - cs[lo]) / np.maximum(n, 1)
        mean[(n < min_samples) | ~known] = np.nan
        smoothed[:, g] = mean
    finite = np.isfinite(smoothed)
    per_sample = np.where(finite.any(1), np.nanmax(np.where(finite, smoothed, -np.inf), 1), np.nan)
    value = float(np.nanmax(per_sample)) if np.isfinite(per_sample).any() else 0.0
    return RunStatistic(value, per_sample)


def run_mean_statistic(
    score: np.ndarray, *, cap: float, min_samples: int = 10
) -> tuple[float, int]:
    """Max over groups of the whole-run mean of min(score, cap); and that group's index.

    The persistent companion of `run_statistic`: a fault present all along (a heavier shank
    shifts the CoM through the whole walk) raises every window a little, which a short window's
    maximum cannot tell from one brisk normal moment, but the run's mean can. score: (N, G),
    NaN = unknown. (0.0, -1) when no group has min_samples known samples.
    """
    known = np.isfinite(score)
    n = known.sum(0)
    total = np.where(known, np.minimum(score, cap), 0.0).sum(0)
    mean = np.where(n >= min_samples, total / np.maximum(n, 1), -np.inf)
    if not np.isfinite(mean).any():
        return 0.0, -1
    g = int(np.argmax(mean))
    return float(mean[g]), g


def first_alarm(
    t: np.ndarray, score: np.ndarray, smoothed: np.ndarray, threshold: float, window_s: float
) -> float:
    """Time of the first sample above its threshold inside the first window above `threshold`.

    Falls back to the start of that window when it holds no single exceeding sample; NaN when
    no window exceeds. t: (N,) seconds sorted; score, smoothed: (N,).
    """
    over = np.flatnonzero(np.nan_to_num(smoothed, nan=-np.inf) > threshold)
    if over.size == 0:
        return float("nan")
    centre = t[over[0]]
    inside = (t >= centre - window_s / 2) & (t <= centre + window_s / 2)
    hits = np.flatnonzero(inside & (np.nan_to_num(score, nan=0.0) > 1.0))
    return float(t[hits[0]]) if hits.size else float(centre - window_s / 2)


def threshold_from_loo(loo: np.ndarray, false_alarm_rate: float, margin: float = 1.5) -> float:
    """Run threshold from leave-one-run-out statistics (R,) at the stated false-alarm rate.

    max(log-normal predictive (1 - rate) bound, margin x max LOO statistic); needs R >= 3.
    """
    loo = np.asarray(loo, dtype=np.float64)
    R = loo.size
    logs = np.log(np.maximum(loo, 1e-12))
    m, sd = logs.mean(), logs.std(ddof=1)
    bound = float(np.exp(m + stats.t.ppf(1.0 - false_alarm_rate, R - 1) * sd * np.sqrt(1 + 1 / R)))
    return max(bound, margin * float(loo.max()))
