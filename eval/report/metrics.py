"""Detection metrics as pure functions: ROC / PR AUC, precision-recall, events, bootstrap.

Everything here works on plain numpy arrays and knows nothing of files. Scores are "higher =
more anomalous"; labels are booleans (True = anomalous). NaN scores are the caller's to drop.

The ROC and PR AUCs are scikit-learn's (`sklearn.metrics`), with NaN where they are undefined
(one class absent). They take optional per-sample weights so that a bootstrap over runs
(resampling runs with replacement) is a reweighting of the same samples (`RankedSamples`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from trajcheck.eval.detect.calibration import clopper_pearson
from trajcheck.eval.detect.labels import ANOMALOUS, UNKNOWN
from trajcheck.eval.report.values import finite_or_none

__all__ = [
    "Interval",
    "RankedSamples",
    "RunTruth",
    "average_precision",
    "bootstrap_runs",
    "evaluate",
    "event_recall",
    "in_intervals",
    "precision_recall_f1",
    "precision_recall_f1_counts",
    "roc_auc",
    "summary_quantiles",
    "top_k_accuracy",
]

Interval = tuple[float, float]


def _checked(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    scores = np.asarray(scores, dtype=np.float64)
    labels = np.asarray(labels, dtype=bool)
    if scores.shape != labels.shape or scores.ndim != 1:
        raise ValueError(
            f"scores and labels must be 1-D of one length; got {scores.shape} and {labels.shape}"
        )
    if np.isnan(scores).any():
        raise ValueError("scores contain NaN; drop unscored samples before computing metrics")
    return scores, labels


def _weights(n: int, weights: np.ndarray | None) -> np.ndarray | None:
    if weights is None:
        return None
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n,):
        raise ValueError(f"weights must have shape ({n},); got {w.shape}")
    return w


def _both_classes(labels: np.ndarray, w: np.ndarray | None) -> tuple[bool, bool]:
    """(any weighted positive, any weighted negative)."""
    if w is None:
        return bool(labels.any()), bool((~labels).any())
    return bool(w[labels].sum() > 0), bool(w[~labels].sum() > 0)


def roc_auc(scores: np.ndarray, labels: np.ndarray, weights: np.ndarray | None = None) -> float:
    """Area under the ROC curve (`sklearn.metrics.roc_auc_score`); ties count one half (the
    Mann-Whitney statistic).

    scores: (N,) higher = more anomalous; labels: (N,) bool; weights: (N,) >= 0 or None.
    Returns NaN when one class is absent (the AUC is undefined, not 0.5).
    """
    from sklearn.metrics import roc_auc_score

    scores, labels = _checked(scores, labels)
    w = _weights(len(scores), weights)
    pos, neg = _both_classes(labels, w)
    if not (pos and neg):
        return float("nan")
    return float(roc_auc_score(labels, scores, sample_weight=w))


def average_precision(
    scores: np.ndarray, labels: np.ndarray, weights: np.ndarray | None = None
) -> float:
    """Area under the precision-recall curve as average precision, step-wise, no interpolation
    (`sklearn.metrics.average_precision_score`).

    AP = sum_k (R_k - R_{k-1}) P_k over the distinct score thresholds, the definition that
    does not overstate the area as trapezoidal interpolation does. NaN without positives.
    """
    from sklearn.metrics import average_precision_score

    scores, labels = _checked(scores, labels)
    w = _weights(len(scores), weights)
    if not _both_classes(labels, w)[0]:
        return float("nan")
    return float(average_precision_score(labels, scores, sample_weight=w))


def precision_recall_f1(predicted: np.ndarray, labels: np.ndarray) -> tuple[float, float, float]:
    """Unadjusted precision, recall and F1 of boolean predictions against boolean labels.

    Every sample counts once (no point adjustment). Precision is NaN when nothing is flagged,
    recall NaN when nothing is anomalous; F1 is NaN when either is.
    """
    p = np.asarray(predicted, dtype=bool)
    y = np.asarray(labels, dtype=bool)
    if p.shape != y.shape:
        raise ValueError(f"predicted and labels differ in shape: {p.shape} vs {y.shape}")
    tp = float(np.sum(p & y))
    precision = tp / p.sum() if p.any() else float("nan")
    recall = tp / y.sum() if y.any() else float("nan")
    if np.isnan(precision) or np.isnan(recall):
        return precision, recall, float("nan")
    f1 = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    return precision, recall, f1


def in_intervals(t: np.ndarray, intervals: Sequence[Interval]) -> np.ndarray:
    """(N,) bool: which times t (N,) seconds fall in any closed interval [start, end]."""
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros(t.shape, dtype=bool)
    for start, end in intervals:
        out |= (t >= start) & (t <= end)
    return out


def event_recall(
    t: np.ndarray, predicted: np.ndarray, intervals: Sequence[Interval]
) -> tuple[int, int]:
    """(detected, total) ground-truth events of one run: an event is detected when at least
    one flagged sample lies inside its interval. t: (N,) s; predicted: (N,) bool."""
    t = np.asarray(t, dtype=np.float64)
    p = np.asarray(predicted, dtype=bool)
    detected = sum(bool(np.any(p & (t >= a) & (t <= b))) for a, b in intervals)
    return detected, len(intervals)


def top_k_accuracy(ranked_joints: Sequence[Sequence[str]], truth: Sequence[str], k: int) -> float:
    """Share of runs whose true faulty joint is among the first k distinct joints ranked.

    ranked_joints: per run, joint (or channel) names, most deviating first; a channel
    `<joint>.<quantity>` counts as its joint. NaN for no runs.
    """
    if len(ranked_joints) != len(truth):
        raise ValueError(f"{len(ranked_joints)} rankings for {len(truth)} true joints")
    if not truth:
        return float("nan")
    hits = 0
    for ranking, joint in zip(ranked_joints, truth, strict=True):
        distinct: list[str] = []
        for name in ranking:
            j = str(name).split(".")[0]
            if j not in distinct:
                distinct.append(j)
        hits += joint in distinct[:k]
    return hits / len(truth)


def summary_quantiles(values: np.ndarray, qs: Sequence[float] = (0.5, 0.9)) -> list[float]:
    """Quantiles of the finite values (NaN each when there are none)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return [float("nan")] * len(qs)
    return [float(x) for x in np.quantile(v, qs)]


def bootstrap_runs(
    statistic: Callable[[np.ndarray], float],
    n_runs: int,
    *,
    n_boot: int = 500,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Percentile bootstrap over runs: (estimate, low, high).

    statistic(counts) takes (n_runs,) float multiplicities (all ones = the data as observed)
    and returns the metric on the runs repeated that often, so callers turn it into sample
    weights. Replicates where the metric is undefined (NaN) are left out of the interval.
    """
    if n_runs <= 0:
        return float("nan"), float("nan"), float("nan")
    estimate = statistic(np.ones(n_runs))
    rng = np.random.default_rng(seed)
    reps = np.empty(n_boot)
    for b in range(n_boot):
        counts = np.bincount(rng.integers(0, n_runs, n_runs), minlength=n_runs).astype(float)
        reps[b] = statistic(counts)
    reps = reps[np.isfinite(reps)]
    if reps.size == 0:
        return estimate, float("nan"), float("nan")
    alpha = (1 - level) / 2
    low, high = np.quantile(reps, [alpha, 1 - alpha])
    return estimate, float(low), float(high)


class RankedSamples:
    """Samples for many weighted ROC / PR AUCs (a bootstrap over runs), checked once.

    scores: (N,) higher = more anomalous; labels: (N,) bool; run_index: (N,) int in [0, R).
    The samples are kept sorted by score: scikit-learn's stable sort then meets sorted input,
    and the samples of runs a replicate does not draw (weight 0) are left out.
    """

    def __init__(self, scores: np.ndarray, labels: np.ndarray, run_index: np.ndarray) -> None:
        scores, labels = _checked(scores, labels)
        order = np.argsort(scores, kind="stable")
        self._scores, self._labels = scores[order], labels[order]
        self._run = np.asarray(run_index, dtype=np.int64)[order]

    def _drawn(self, run_counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = np.asarray(run_counts, dtype=float)[self._run]
        keep = w > 0
        return self._scores[keep], self._labels[keep], w[keep]

    def roc_auc(self, run_counts: np.ndarray) -> float:
        """ROC AUC with every sample weighted by its run's multiplicity run_counts (R,)."""
        return roc_auc(*self._drawn(run_counts))

    def average_precision(self, run_counts: np.ndarray) -> float:
        """Average precision with samples weighted by their run's multiplicity (R,)."""
        return average_precision(*self._drawn(run_counts))


# --- Frame-level evaluation: SCORES tables + ground truth -> the report's metrics ------------


@dataclass(frozen=True)
class RunTruth:
    """What really happened in one run, on the run's own time axis (s since its first sample).

    anomalous: the run has a fault; intervals_s: ground-truth anomalous intervals; onset_s:
    earliest fault onset (None for normal runs; may be < 0 when the fault predates the log);
    fault_joints: joints a fault acts on (empty for e.g. trips); fall: the robot fell.
    """

    anomalous: bool
    intervals_s: tuple[Interval, ...] = ()
    onset_s: float | None = None
    fault_joints: tuple[str, ...] = ()
    fall: bool = False


def _metric(value: float, ci: tuple[float, float], n: int, **extra: object) -> dict[str, object]:
    """A metric as JSON: value and interval (None where undefined), the count it rests on."""
    return {
        "value": finite_or_none(value),
        "ci": [finite_or_none(ci[0]), finite_or_none(ci[1])],
        "n": n,
        **extra,
    }


def _ratio(num: np.ndarray, den: np.ndarray) -> Callable[[np.ndarray], float]:
    def stat(counts: np.ndarray) -> float:
        d = float((counts * den).sum())
        return float((counts * num).sum()) / d if d > 0 else float("nan")

    return stat


def evaluate(
    runs: pd.DataFrame,
    samples: pd.DataFrame,
    truth: Mapping[str, RunTruth],
    *,
    nominal_run_rate: float | None = None,
    nominal_sample_rate: float | None = None,
    n_boot: int = 500,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, object]:
    """The report's metrics, each as {"value", "ci": [low, high], "n"} with a bootstrap over runs;
    shares of runs or events also carry `k` (of `n`) and an exact interval `exact_ci`.

    runs: one row per run (run_id, verdict, statistic, ...); samples: run_id, t (s), score,
    label; truth: RunTruth per run_id (runs without truth are left out). Verdict or label
    "unknown" never counts as a detection; unknown samples are left out of the per-sample
    precision / recall, and counted. Returns a JSON-ready dict.
    """
    runs = runs[runs["run_id"].isin(list(truth))].reset_index(drop=True)
    if runs.empty:
        return {}
    ev = _Evaluation.of(runs, samples, truth, {"n_boot": n_boot, "level": level, "seed": seed})
    return {
        "level": level,
        "n_boot": n_boot,
        "n_runs": ev.n_runs,
        **_run_metrics(ev),
        **_sample_metrics(ev),
        **_event_metrics(ev),
        **_attribution_metrics(ev),
        "calibration": _calibration_metrics(ev, nominal_run_rate, nominal_sample_rate),
    }


@dataclass(frozen=True)
class _Evaluation:
    """The runs with truth (R of them) and their samples (N), as aligned arrays.

    Runs: is_anom (truth), flagged (verdict anomalous), stat (run statistic), tops (top
    channels), truth. Samples: run (index into the runs), t (s), score, y (inside a truth
    interval), pred (labelled anomalous), known (not labelled unknown).
    """

    ids: list[str]
    truth: list[RunTruth]
    is_anom: np.ndarray  # (R,) bool
    flagged: np.ndarray  # (R,) bool
    stat: np.ndarray  # (R,) float
    tops: list[object]  # (R,) top channels per run, or None
    run: np.ndarray  # (N,) int in [0, R)
    t: np.ndarray  # (N,) float, s
    score: np.ndarray  # (N,) float
    y: np.ndarray  # (N,) bool
    pred: np.ndarray  # (N,) bool
    known: np.ndarray  # (N,) bool
    boot: Mapping[str, float]

    @classmethod
    def of(
        cls,
        runs: pd.DataFrame,
        samples: pd.DataFrame,
        truth: Mapping[str, RunTruth],
        boot: Mapping[str, float],
    ) -> _Evaluation:
        """The arrays of `runs` (the rows with truth) and their rows of `samples`."""
        ids = runs["run_id"].tolist()
        index = {r: i for i, r in enumerate(ids)}
        samples = samples[samples["run_id"].isin(ids)]
        run_idx = samples["run_id"].map(index).to_numpy(dtype=np.int64)
        t = samples["t"].to_numpy(dtype=np.float64)
        label = samples["label"].to_numpy()
        y = np.zeros(len(samples), dtype=bool)
        for r in ids:
            if truth[r].intervals_s:
                m = run_idx == index[r]
                y[m] = in_intervals(t[m], truth[r].intervals_s)
        return cls(
            ids=ids,
            truth=[truth[r] for r in ids],
            is_anom=np.array([truth[r].anomalous for r in ids]),
            flagged=(runs["verdict"] == ANOMALOUS).to_numpy(),
            stat=runs["statistic"].to_numpy(dtype=np.float64),
            tops=runs["top_channels"].tolist(),
            run=run_idx,
            t=t,
            score=samples["score"].to_numpy(dtype=np.float64),
            y=y,
            pred=label == ANOMALOUS,
            known=label != UNKNOWN,
            boot=boot,
        )

    @property
    def n_runs(self) -> int:
        """R, the number of runs evaluated."""
        return len(self.ids)

    @property
    def normal(self) -> np.ndarray:
        """(R,) bool: the runs whose truth is normal."""
        return ~self.is_anom

    def metric(
        self, stat: Callable[[np.ndarray], float], n: int, **extra: object
    ) -> dict[str, object]:
        """`stat` (run multiplicities -> value) with its bootstrap interval, as a metric dict."""
        return _metric(*_boot3(stat, self.n_runs, self.boot), n=n, **extra)

    def share(self, hits: np.ndarray, of: np.ndarray, **extra: object) -> dict[str, object]:
        """A share of runs (or events): sum(hits) of sum(of), (R,) counts per run, with its
        bootstrap interval and its exact (Clopper-Pearson) interval `exact_ci`, which stays
        honest with few runs; `k` and `n` are the counts."""
        k, n = round(float(hits.sum())), round(float(of.sum()))
        lo, hi = clopper_pearson(k, n, float(self.boot["level"])) if n else (None, None)
        return self.metric(_ratio(hits, of), n=n, k=k, exact_ci=[lo, hi], **extra)

    def per_run(self, weights: np.ndarray) -> np.ndarray:
        """(R,) sums of the per-sample `weights` (N,) over each run's samples."""
        return np.bincount(self.run, weights=weights, minlength=self.n_runs)


def _run_metrics(ev: _Evaluation) -> dict[str, object]:
    """Run level: the statistic's ROC AUC, detections, false alarms (share and per hour)."""
    # The AUC ranks runs by their statistic; runs without one cannot be ranked.
    ok = np.isfinite(ev.stat)

    def run_auc(counts: np.ndarray) -> float:
        c = counts[ok]
        return roc_auc(ev.stat[ok], ev.is_anom[ok], c) if c.sum() > 0 else float("nan")

    normal = ev.normal
    false_alarm = ev.flagged & normal
    duration = np.array(
        [np.ptp(ev.t[ev.run == i]) if np.any(ev.run == i) else 0.0 for i in range(ev.n_runs)]
    )
    return {
        "run_roc_auc": ev.metric(run_auc, n=int(ok.sum())),
        "detection_rate": ev.share(
            (ev.flagged & ev.is_anom).astype(float), ev.is_anom.astype(float)
        ),
        "false_alarm_rate": ev.share(
            false_alarm.astype(float), normal.astype(float), alarms=int(false_alarm.sum())
        ),
        "false_alarms_per_hour": ev.metric(
            _ratio(false_alarm, np.where(normal, duration / 3600.0, 0.0)),
            n=int(normal.sum()),
            hours=float(duration[normal].sum() / 3600.0),
        ),
    }


def _sample_metrics(ev: _Evaluation) -> dict[str, object]:
    """Per sample: PR / ROC AUC of the score on every scored sample (when both classes occur),
    unadjusted precision / recall / F1 of the labels on the known samples."""
    out: dict[str, object] = {}
    scored = np.isfinite(ev.score)
    y = ev.y[scored]
    if scored.any() and y.any() and (~y).any():
        ranked = RankedSamples(ev.score[scored], y, ev.run[scored])
        out["sample_pr_auc"] = ev.metric(ranked.average_precision, n=int(scored.sum()))
        out["sample_roc_auc"] = ev.metric(ranked.roc_auc, n=int(scored.sum()))
    known = ev.known
    tp = ev.per_run(ev.pred & ev.y & known)
    fp = ev.per_run(ev.pred & ~ev.y & known)
    pos = ev.per_run(ev.y & known)

    def f1(counts: np.ndarray) -> float:
        return precision_recall_f1_counts(
            (counts * tp).sum(), (counts * fp).sum(), (counts * pos).sum()
        )

    n_known = int(known.sum())
    out["sample_precision"] = ev.metric(_ratio(tp, tp + fp), n=n_known)
    out["sample_recall"] = ev.metric(_ratio(tp, pos), n=n_known)
    out["sample_f1"] = ev.metric(f1, n=n_known)
    out["unknown_samples"] = {"value": int((~known).sum()), "of": len(known)}
    return out


def _event_metrics(ev: _Evaluation) -> dict[str, object]:
    """Event recall and time to detection, from the samples flagged inside the truth intervals.

    Time to detection: first flagged sample at or after the onset (clipped at 0 s), on the
    detected faulty runs with a known onset.
    """
    detected = np.zeros(ev.n_runs)
    events = np.zeros(ev.n_runs)
    ttd = np.full(ev.n_runs, np.nan)
    for i, tr in enumerate(ev.truth):
        m = ev.run == i
        t, pred = ev.t[m], ev.pred[m]
        detected[i], events[i] = event_recall(t, pred, tr.intervals_s)
        if tr.anomalous and tr.onset_s is not None and ev.flagged[i]:
            onset = max(tr.onset_s, 0.0)
            hits = t[pred & (t >= onset)]
            if hits.size:
                ttd[i] = hits.min() - onset
    out = {"event_recall": ev.share(detected, events)}
    for q, name in ((0.5, "time_to_detection_median_s"), (0.9, "time_to_detection_p90_s")):
        out[name] = ev.metric(_weighted_quantile(ttd, q), n=int(np.isfinite(ttd).sum()))
    return out


def _attribution_metrics(ev: _Evaluation) -> dict[str, object]:
    """Top-1 / top-3 attribution, on detected runs whose faulty joint is known."""
    out = {}
    for k in (1, 3):
        hit = np.full(ev.n_runs, np.nan)
        for i, tr in enumerate(ev.truth):
            if ev.flagged[i] and tr.fault_joints:
                top = ev.tops[i]
                ranking = [str(c) for c in (top if top is not None else [])]
                hit[i] = max(top_k_accuracy([ranking], [j], k) for j in tr.fault_joints)
        has = np.isfinite(hit)
        out[f"top{k}_attribution"] = ev.share(np.nan_to_num(hit), has.astype(float))
    return out


def _calibration_metrics(
    ev: _Evaluation, nominal_run_rate: float | None, nominal_sample_rate: float | None
) -> dict[str, object]:
    """Calibration on normal runs: observed exceedance against the nominal rates."""
    normal = ev.normal
    exceed = ev.per_run(ev.pred & ev.known)
    known_n = ev.per_run(ev.known)
    return {
        "sample_exceedance": ev.metric(
            _ratio(np.where(normal, exceed, 0.0), np.where(normal, known_n, 0.0)),
            n=int(known_n[normal].sum()),
            nominal=nominal_sample_rate,
        ),
        "run_false_alarm": ev.share(
            (ev.flagged & normal).astype(float), normal.astype(float), nominal=nominal_run_rate
        ),
    }


def precision_recall_f1_counts(tp: float, fp: float, pos: float) -> float:
    """F1 from true positives, false positives and positives (NaN when undefined)."""
    if tp + fp <= 0 or pos <= 0:
        return float("nan")
    p, r = tp / (tp + fp), tp / pos
    return 0.0 if p + r == 0 else 2 * p * r / (p + r)


def _weighted_quantile(values: np.ndarray, q: float) -> Callable[[np.ndarray], float]:
    def stat(counts: np.ndarray) -> float:
        keep = np.isfinite(values) & (counts > 0)
        if not keep.any():
            return float("nan")
        return float(np.quantile(np.repeat(values[keep], counts[keep].astype(int)), q))

    return stat


def _boot3(
    stat: Callable[[np.ndarray], float], n_runs: int, boot: Mapping[str, float]
) -> tuple[float, tuple[float, float]]:
    est, low, high = bootstrap_runs(
        stat,
        n_runs,
        n_boot=int(boot["n_boot"]),
        level=float(boot["level"]),
        seed=int(boot["seed"]),
    )
    return est, (low, high)
