"""The run-level decision: two run statistics and a threshold rule with a stated rate.

Per-sample labels alone cannot decide a run: with ~10 training runs even well-calibrated
per-sample quantiles flag almost every normal run somewhere (docs/method.md §6). A run is
judged by two statistics of its capped sample scores (1 = the sample threshold), each per joint
group, max over groups: the maximum over time of a short windowed mean (sudden events: a trip,
a fall; brief spikes are averaged away) and the whole-run mean (faults present all along, too
small for any one window).

The thresholds come from leave-one-run-out statistics of the training runs (each run scored by
a model that never saw it) by one rule for the pair, no hidden margin (docs/method.md §6.3):
- conformal: rank among the leave-one-out values; a new exchangeable normal run is flagged with
  probability at most k / (R + 1), which needs R >= 19 training runs for 5 %;
- parametric: log statistics normal (checked on the leave-one-out values and recorded), joined
  by a Gaussian copula, Student t predictive bounds; the rate is the nominal one under that
  assumption;
- auto (the default): conformal where R allows the rate, parametric otherwise.
The run is flagged when either statistic exceeds its threshold; the two thresholds sit at one
common predictive level chosen so that the pair, not each, has the rate (no Bonferroni split).
`calibrate_runs` returns the rule, the nominal and the delivered rate, so the model file and
`trajcheck fit` can say what is promised. `clopper_pearson` and `exceedances` measure what is
delivered (`trajcheck calibrate`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from scipy import optimize, special, stats

from trajcheck.eval.errors import TrainingDataError

__all__ = [
    "RUN_RULES",
    "RunCalibration",
    "RunStatistic",
    "calibrate_runs",
    "clopper_pearson",
    "conformal_runs_needed",
    "exceedances",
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


def _windowed_means(
    t: np.ndarray, score: np.ndarray, *, window_s: float, cap: float, min_samples: int
) -> np.ndarray:
    """(N, G) per group the mean of min(score, cap) over |t' - t| <= window_s / 2, unknown
    samples left out; NaN at unknown samples and where the window has < min_samples known.
    t: (N,) seconds, sorted; score: (N, G), NaN = unknown."""
    smoothed = np.full(score.shape, np.nan)
    lo = np.searchsorted(t, t - window_s / 2, side="left")
    hi = np.searchsorted(t, t + window_s / 2, side="right")
    for g in range(score.shape[1]):
        known = np.isfinite(score[:, g])
        if not known.any():
            continue
        v = np.where(known, np.minimum(score[:, g], cap), 0.0)
        cs = np.concatenate([[0.0], np.cumsum(v)])
        cn = np.concatenate([[0], np.cumsum(known)])
        n = cn[hi] - cn[lo]
        mean = (cs[hi] - cs[lo]) / np.maximum(n, 1)
        mean[(n < min_samples) | ~known] = np.nan
        smoothed[:, g] = mean
    return smoothed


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
    smoothed = _windowed_means(t, sc, window_s=window_s, cap=cap, min_samples=min_samples)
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
    t: np.ndarray,
    score: np.ndarray,
    smoothed: np.ndarray,
    threshold: float,
    window_s: float,
    *,
    group_score: np.ndarray | None = None,
    cap: float = 10.0,
    min_samples: int = 3,
) -> float:
    """Time of the first alarm: the first sample inside the first window above `threshold`
    that carries the alarm's evidence (docs/method.md §6.4).

    With group_score (N, G) (the detector): in the first window where some group's windowed
    mean exceeds `threshold`, the first sample of that group (the largest mean there) whose own
    score exceeds `threshold`; the window's centre where none does. Without (one score per
    sample, the baselines): the first sample with score > 1 inside that window, else its start.
    NaN when no window exceeds. t: (N,) seconds sorted; score, smoothed: (N,).
    """
    if group_score is not None:
        return _first_group_alarm(t, group_score, threshold, window_s, cap, min_samples)
    over = np.flatnonzero(np.nan_to_num(smoothed, nan=-np.inf) > threshold)
    if over.size == 0:
        return float("nan")
    centre = t[over[0]]
    inside = (t >= centre - window_s / 2) & (t <= centre + window_s / 2)
    hits = np.flatnonzero(inside & (np.nan_to_num(score, nan=0.0) > 1.0))
    return float(t[hits[0]]) if hits.size else float(centre - window_s / 2)


def _first_group_alarm(
    t: np.ndarray,
    group_score: np.ndarray,
    threshold: float,
    window_s: float,
    cap: float,
    min_samples: int,
) -> float:
    """`first_alarm` located by the crossing group's own samples. With tens of groups some group
    is over the sample threshold at a large share of normal samples (42 % of held-out walks'
    samples with 58 groups, §6.5), so "any sample over 1" in the window marks its start, not
    the evidence."""
    means = _windowed_means(t, group_score, window_s=window_s, cap=cap, min_samples=min_samples)
    over = np.nan_to_num(means, nan=-np.inf) > threshold
    rows = np.flatnonzero(over.any(1))
    if rows.size == 0:
        return float("nan")
    i = rows[0]
    g = int(np.argmax(np.where(over[i], means[i], -np.inf)))
    centre = t[i]
    inside = (t >= centre - window_s / 2) & (t <= centre + window_s / 2)
    hits = np.flatnonzero(inside & (np.nan_to_num(group_score[:, g], nan=0.0) > threshold))
    return float(t[hits[0]]) if hits.size else float(centre)


# -- the run threshold rule (docs/method.md §6.3) -----------------------------------------------

#: Run rules: "auto" = conformal where the training runs allow the rate, else parametric.
RUN_RULES = ("auto", "conformal", "parametric")

#: Floor of a run statistic before its logarithm (a run with no known window has statistic 0).
_STAT_FLOOR = 1e-12


@dataclass(frozen=True)
class RunCalibration:
    """The run threshold rule as fitted on R leave-one-run-out statistics (docs/method.md §6.3).

    rule: "conformal" or "parametric". nominal: the false-alarm rate asked for. rate: the rate
    the rule delivers to a new exchangeable normal run: guaranteed at most k / (R + 1)
    (conformal) or, under the stated assumption, equal to the nominal (parametric). n_runs: R.
    k: the conformal rank (0 for parametric). level: where the thresholds sit: the predictive
    probability U* (parametric; one statistic) or the robust z* (conformal with two
    statistics: thresholds exp(median + z* MAD) of the log values). correlation: Pearson
    correlation of the log leave-one-out statistics (the parametric rule's Gaussian copula;
    NaN with one statistic). normality_p: Shapiro-Wilk p-value of each statistic's log
    leave-one-out values (the parametric assumption, checked; NaN where it cannot be computed).
    thresholds: one per statistic, the margin included. margin: the explicit factor on the
    thresholds (1 = none). runs_for_guarantee: the fewest training runs a conformal guarantee
    at the nominal rate needs.
    """

    rule: str
    nominal: float
    rate: float
    n_runs: int
    k: int
    level: float
    correlation: float
    normality_p: tuple[float, ...]
    thresholds: tuple[float, ...]
    margin: float
    runs_for_guarantee: int

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (the model file's `calibration` header entry)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunCalibration:
        """Inverse of `as_dict`; KeyError / TypeError where an entry is missing or wrong."""
        kw = {f.name: d[f.name] for f in fields(cls)}
        kw["normality_p"] = tuple(float(x) for x in kw["normality_p"])
        kw["thresholds"] = tuple(float(x) for x in kw["thresholds"])
        return cls(**kw)


def conformal_runs_needed(false_alarm_rate: float) -> int:
    """Fewest training runs R for which a rank rule can promise `false_alarm_rate`: the
    smallest R with floor(rate (R + 1)) >= 1, i.e. 1 / (R + 1) <= rate (19 for 5 %)."""
    return max(math.ceil(1.0 / false_alarm_rate - 1e-9) - 1, 1)


def _conformal_k(false_alarm_rate: float, n_runs: int) -> int:
    """Largest k with k / (R + 1) <= rate (0: no rank rule reaches the rate)."""
    return math.floor(false_alarm_rate * (n_runs + 1) + 1e-9)


def _predictive_u(logs: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Predictive probability F_t((x - m) / (s sqrt(1 + 1/n)); n - 1) of values against `ref`.

    logs: (...,) log statistics; ref: (n,) log statistics of the reference runs. Uniform for a
    new value when the n + 1 values are iid normal, whatever n.
    """
    n = ref.size
    m, s = ref.mean(), max(float(ref.std(ddof=1)), 1e-12)
    return stats.t.cdf((logs - m) / (s * math.sqrt(1.0 + 1.0 / n)), n - 1)


def _level_to_thresholds(logs: np.ndarray, level: float, margin: float) -> tuple[float, ...]:
    """Per-statistic thresholds where the predictive probability of `_predictive_u` is `level`.

    logs: (R, S) log leave-one-out statistics.
    """
    R = logs.shape[0]
    q = stats.t.ppf(level, R - 1) * math.sqrt(1.0 + 1.0 / R)
    out = []
    for k in range(logs.shape[1]):
        m, s = logs[:, k].mean(), max(float(logs[:, k].std(ddof=1)), 1e-12)
        out.append(margin * float(np.exp(m + q * s)))
    return tuple(out)


def _copula_level(rate: float, rho: float, n_stats: int) -> float:
    """Level U* with P(max_k U_k > U*) = rate for S uniform U_k with a Gaussian copula.

    S = 1: 1 - rate. S = 2 with correlation rho: P(max(Z1, Z2) > q) = 1 - Phi(q) + 2 T(q, a),
    a = sqrt((1 - rho) / (1 + rho)) (Owen's T; exact), solved for q; U* = Phi(q).
    """
    if n_stats == 1:
        return 1.0 - rate
    if n_stats != 2:
        raise ValueError(f"the parametric run rule combines 1 or 2 statistics, got {n_stats}")
    rho = float(np.clip(rho, -0.999, 0.999))
    a = math.sqrt((1.0 - rho) / (1.0 + rho))

    def excess(q: float) -> float:
        return float(special.ndtr(-q) + 2.0 * special.owens_t(q, a)) - rate

    q = optimize.brentq(excess, 0.0, 40.0, xtol=1e-14)
    return float(special.ndtr(q))


def _robust_scale(ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(median, scale) of each column of ref (R, S): scale = 1.4826 MAD, or the sd where the
    MAD is 0 (more than half the values equal), floored at 1e-12."""
    med = np.median(ref, axis=0)
    mad = 1.4826 * np.median(np.abs(ref - med), axis=0)
    sd = ref.std(axis=0, ddof=1) if len(ref) > 1 else np.zeros_like(med)
    return med, np.maximum(np.where(mad > 0, mad, sd), 1e-12)


def _robust_z(logs: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(log x - median) / scale of each column of logs against ref (R, S) (`_robust_scale`)."""
    med, scale = _robust_scale(ref)
    return (logs - med) / scale


def _conformal_thresholds(
    logs: np.ndarray, k: int, margin: float
) -> tuple[float, tuple[float, ...]]:
    """The conformal rule for S statistics: (z*, thresholds).

    Each log statistic is standardised robustly (median, 1.4826 MAD): a training run against
    the other R - 1 runs, as a new run is against all R, so that no run is in its own yardstick
    (with the median and MAD one outlying run barely moves it). A run's combined score is its
    largest standardised statistic and z* the k-th largest of the R runs' combined scores; a new
    run is flagged when its combined score exceeds z*, i.e. when some statistic exceeds
    exp(median + z* MAD) of all R. logs: (R, S).
    """
    combined = [_robust_z(logs[i], np.delete(logs, i, axis=0)).max() for i in range(len(logs))]
    z = float(np.sort(combined)[::-1][k - 1])
    med, scale = _robust_scale(logs)
    return z, tuple(margin * float(np.exp(m + z * d)) for m, d in zip(med, scale, strict=True))


def _normality(logs: np.ndarray) -> tuple[float, ...]:
    """Shapiro-Wilk p-value of each column of logs (R, S); NaN where constant or R < 3."""
    out = []
    for col in logs.T:
        ok = col.size >= 3 and float(np.ptp(col)) > 0
        out.append(float(stats.shapiro(col).pvalue) if ok else float("nan"))
    return tuple(out)


def calibrate_runs(
    loo: np.ndarray, false_alarm_rate: float, *, rule: str = "auto", margin: float = 1.0
) -> RunCalibration:
    """The run threshold rule from leave-one-run-out statistics (docs/method.md §6.3).

    loo: (R,) or (R, S) run statistics (S <= 2: window, whole run), each run scored by a model
    without it. A new run is flagged when any statistic exceeds its threshold.
    - conformal: rank among the leave-one-out values; rate <= k / (R + 1), k = floor(rate (R+1)),
      so it needs R >= `conformal_runs_needed(rate)` (19 for 5 %). One statistic: the k-th
      largest value. Two: each log statistic standardised by the median and MAD (of the other
      runs for a training run, of all R for a new one), combined as the larger, the threshold
      at the k-th largest combined score.
    - parametric: log statistics normal (checked: Shapiro-Wilk, recorded), joined by a
      Gaussian copula with their sample correlation; each statistic at the predictive level U*
      with P(any exceeds) = rate (Student t predictive bound: estimated mean and sd).
    - auto: conformal where R allows the rate, else parametric.
    margin: an explicit factor on the thresholds (1 = none; > 1 lowers the rate below `rate`).
    Raises TrainingDataError for R < 3, an unknown rule, or conformal with too few runs.
    """
    x = np.asarray(loo, dtype=np.float64)
    logs = np.log(np.maximum(x.reshape(x.shape[0], -1), _STAT_FLOOR))
    R, S = logs.shape
    needed = conformal_runs_needed(false_alarm_rate)
    chosen = _choose_rule(rule, R, needed, false_alarm_rate)
    rho = float(np.corrcoef(logs.T)[0, 1]) if S == 2 and np.ptp(logs, 0).min() > 0 else 0.0
    k = _conformal_k(false_alarm_rate, R) if chosen == "conformal" else 0
    if chosen == "conformal" and S == 1:
        thresholds = (margin * float(np.sort(x.ravel())[::-1][k - 1]),)
        level = float(_predictive_u(np.log(max(thresholds[0] / margin, _STAT_FLOOR)), logs[:, 0]))
    elif chosen == "conformal":
        level, thresholds = _conformal_thresholds(logs, k, margin)
    else:
        level = _copula_level(false_alarm_rate, rho, S)
        thresholds = _level_to_thresholds(logs, level, margin)
    return RunCalibration(
        rule=chosen,
        nominal=float(false_alarm_rate),
        rate=k / (R + 1) if chosen == "conformal" else float(false_alarm_rate),
        n_runs=R,
        k=k,
        level=level,
        correlation=rho if S == 2 else float("nan"),
        normality_p=_normality(logs),
        thresholds=thresholds,
        margin=float(margin),
        runs_for_guarantee=needed,
    )


def _choose_rule(rule: str, n_runs: int, needed: int, rate: float) -> str:
    """The rule `calibrate_runs` applies; TrainingDataError where it cannot."""
    if rule not in RUN_RULES:
        raise TrainingDataError(f"run_rule {rule!r}: expected one of {', '.join(RUN_RULES)}")
    if n_runs < 3:
        raise TrainingDataError(f"the run threshold needs >= 3 leave-one-out runs, got {n_runs}")
    if rule == "conformal" and n_runs < needed:
        raise TrainingDataError(
            f"a conformal run threshold at false_alarm_rate {rate:g} needs at least {needed} "
            f"training runs (1 / (R + 1) <= rate), got {n_runs}; use run_rule 'parametric' or "
            "'auto', or fit on more runs"
        )
    if rule == "auto":
        return "conformal" if n_runs >= needed else "parametric"
    return rule


def threshold_from_loo(loo: np.ndarray, false_alarm_rate: float, margin: float = 1.0) -> float:
    """The run threshold of one statistic from its leave-one-run-out values (R,).

    `calibrate_runs` with rule "auto" on one statistic: the k-th largest value where R allows
    the rate, else the log-normal predictive (1 - rate) bound; times `margin` (1 = none).
    """
    return calibrate_runs(np.asarray(loo)[:, None], false_alarm_rate, margin=margin).thresholds[0]


# -- measuring what is delivered (the calibration study) ----------------------------------------


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval of a binomial rate from k of n."""
    a = 1.0 - confidence
    lo = float(stats.beta.ppf(a / 2, k, n - k + 1)) if k > 0 else 0.0
    hi = float(stats.beta.ppf(1 - a / 2, k + 1, n - k)) if k < n else 1.0
    return lo, hi


def exceedances(group_score: np.ndarray, alphas: Sequence[float], beta: float) -> np.ndarray:
    """(A, G) counts of known (sample, group) pairs with tail probability p < alpha.

    group_score: (N, G) sample scores log(p) / log(beta), NaN = unknown. p < alpha exactly when
    score > log(alpha) / log(beta), so one fit at beta measures every alpha.
    """
    sc = np.nan_to_num(group_score, nan=-np.inf)
    return np.stack([(sc > math.log(a) / math.log(beta)).sum(0) for a in alphas])
