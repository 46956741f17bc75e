"""The report's summary: SCORES and the ground truth -> one JSON-ready dict, and its tables.

The terminal table, the Markdown and the HTML are renderings of this one dict (`summarize`),
so `--json` and the files never disagree.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from trajcheck.core.jsonio import to_json
from trajcheck.eval.detect.attribution import TIE_RATIO
from trajcheck.eval.detect.labels import ANOMALOUS, NORMAL, VERDICTS
from trajcheck.eval.report.metrics import RunTruth, evaluate
from trajcheck.eval.report.scores import Scores
from trajcheck.eval.report.values import finite_or_none, first_finite

__all__ = [
    "METRIC_HEADERS",
    "METRIC_ROWS",
    "MIN_BOOTSTRAP_RUNS",
    "REPORT_SCHEMA",
    "RUN_HEADERS",
    "metric_table",
    "nominal_rates",
    "run_table",
    "summarize",
    "summary_json",
    "times_threshold",
]

REPORT_SCHEMA = "trajcheck.report/1"


def summarize(
    scores: Scores,
    truth: Mapping[str, RunTruth] | None = None,
    scenarios: Mapping[str, str] | None = None,
    *,
    exclude: Iterable[str] = (),
    names: Mapping[str, str] | None = None,
    nominal_run_rate: float | None = None,
    nominal_sample_rate: float | None = None,
    n_boot: int = 500,
    seed: int = 0,
) -> dict[str, Any]:
    """Everything the report says, as one JSON-ready dict.

    truth / scenarios: from `truth_from_runs_table` (None = no ground truth: the table only);
    exclude: run_ids left out of the metrics (the training runs: calibration is judged on
    held-out normal runs only); names: run_id -> the run's source file (`render.run_names`;
    a run without one is named by its id). Nominal rates default to the detector's record in
    SCORES.
    """
    truth = dict(truth or {})
    excluded = set(exclude)
    meta = scores.meta
    rows = _run_rows(scores, truth, dict(scenarios or {}), excluded)
    for row in rows:
        row["name"] = (names or {}).get(row["run_id"]) or row["run_id"]
    evaluated = {k: v for k, v in truth.items() if k not in excluded}
    metrics = (
        evaluate(
            scores.runs,
            scores.samples,
            evaluated,
            nominal_run_rate=first_finite(
                nominal_run_rate, meta.get("false_alarm_rate"), meta.get("alpha")
            ),
            nominal_sample_rate=first_finite(
                nominal_sample_rate, meta.get("sample_rate_nominal"), meta.get("sample_alpha")
            ),
            n_boot=n_boot,
            seed=seed,
        )
        if evaluated
        else {}
    )
    return {
        "schema": REPORT_SCHEMA,
        "scores": str(scores.path),
        "lake": meta.get("lake"),
        "model": meta.get("model"),
        "n_runs": len(rows),
        "n_anomalous": sum(r["verdict"] == ANOMALOUS for r in rows),
        "scenarios": _per_scenario(rows),
        "runs": rows,
        "metrics": metrics or None,
    }


def _run_rows(
    scores: Scores,
    truth: Mapping[str, RunTruth],
    scenarios: Mapping[str, str],
    excluded: set[str],
) -> list[dict[str, Any]]:
    """One JSON-ready row per scored run, sorted by (scenario, run_id)."""
    rows = []
    for r in scores.runs.to_dict("records"):
        run_id = str(r["run_id"])
        tr = truth.get(run_id)
        rows.append(
            {
                "run_id": run_id,
                "scenario": scenarios.get(run_id, r.get("scenario") or "?"),
                "verdict": str(r["verdict"]),
                "statistic": finite_or_none(r["statistic"]),
                "threshold": finite_or_none(r["threshold"]),
                "first_anomaly_s": finite_or_none(r["first_anomaly_s"]),
                "top_channels": [
                    str(c) for c in (r["top_channels"] if r["top_channels"] is not None else [])
                ],
                "top_joints": _top_joints(r),
                "reason": _text_or_none(r.get("reason")),
                "truth": None if tr is None else (ANOMALOUS if tr.anomalous else NORMAL),
                "fault_onset_s": None if tr is None else tr.onset_s,
                "training": run_id in excluded,
            }
        )
    rows.sort(key=lambda x: (x["scenario"], x["run_id"]))
    return rows


def joint_ranking(top: Sequence[Sequence[object]]) -> str:
    """The joints most likely at fault with their evidence, "l_leg_kny (412), l_leg_hpy (35)";
    joints within the attribution's tie ratio of the first are marked "not told apart"
    (docs/method.md §7.4). top: [[joint, score], ...], most likely first."""
    if not top:
        return ""
    shown = [f"{j} ({s:.0f})" if isinstance(s, int | float) else str(j) for j, s in top[:3]]
    first = top[0][1]
    tied = [j for j, s in top[1:] if isinstance(s, int | float) and isinstance(first, int | float)
            and s >= TIE_RATIO * first]  # fmt: skip
    note = f"; not told apart from {', '.join(tied)}" if tied else ""
    return ", ".join(shown) + note


def _top_joints(r: Mapping[str, Any]) -> list[list[object]]:
    """[[joint, score], ...] of a SCORES run row (docs/method.md §7.2); [] where it has none
    (a baseline's row, an older SCORES)."""
    names, scores = r.get("top_joints"), r.get("top_joint_scores")
    if names is None or scores is None:
        return []
    return [[str(j), finite_or_none(s)] for j, s in zip(names, scores, strict=False)]


def _text_or_none(value: object) -> str | None:
    """A SCORES text cell as str; None for null, NaN or an empty string (no reason given)."""
    return value if isinstance(value, str) and value else None


def _per_scenario(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Runs and verdict counts per scenario, in the rows' order."""
    per_scenario: dict[str, dict[str, Any]] = {}
    for row in rows:
        s = per_scenario.setdefault(
            row["scenario"], {"scenario": row["scenario"], "runs": 0, **dict.fromkeys(VERDICTS, 0)}
        )
        s["runs"] += 1
        s[row["verdict"]] += 1
    return list(per_scenario.values())


def summary_json(summary: Mapping[str, Any]) -> str:
    """The summary as JSON text (NaN-free: undefined values are null)."""
    return to_json(summary, indent=2, allow_nan=False)


def nominal_rates(detector: Any) -> dict[str, float]:
    """The detector's stated rates: run false alarms and the per-sample tail probability."""
    return {
        "nominal_run_rate": float(detector.false_alarm_rate),
        "nominal_sample_rate": float(detector.sample_alpha),
    }


# --- the summary as tables of text ---------------------------------------------------------

#: (key, label, kind) of the headline metrics, in the order the report lists them.
METRIC_ROWS: tuple[tuple[str, str, str], ...] = (
    ("run_roc_auc", "Run-level ROC AUC (run statistic)", "ratio"),
    ("detection_rate", "Detection rate at the operating point (faulty runs flagged)", "pct"),
    ("false_alarm_rate", "False alarms on normal runs (share flagged)", "pct"),
    ("false_alarms_per_hour", "False alarms per hour of normal data", "rate"),
    ("sample_pr_auc", "Per-sample PR AUC (average precision)", "ratio"),
    ("sample_roc_auc", "Per-sample ROC AUC", "ratio"),
    ("sample_precision", "Per-sample precision (unadjusted)", "ratio"),
    ("sample_recall", "Per-sample recall (unadjusted)", "ratio"),
    ("sample_f1", "Per-sample F1 (unadjusted)", "ratio"),
    ("event_recall", "Event recall (truth intervals with a flagged sample)", "pct"),
    ("time_to_detection_median_s", "Time to detection, median (s)", "sec"),
    ("time_to_detection_p90_s", "Time to detection, 90th percentile (s)", "sec"),
    ("top1_attribution", "Top-1 attribution accuracy (faulty joint known)", "pct"),
    ("top3_attribution", "Top-3 attribution accuracy", "pct"),
)

#: (key, label) of the calibration checks, listed after the headline metrics.
CALIBRATION_ROWS: tuple[tuple[str, str], ...] = (
    ("sample_exceedance", "Calibration: per-sample exceedance on held-out normal runs"),
    ("run_false_alarm", "Calibration: run false-alarm rate on held-out normal runs"),
)

RUN_HEADERS = [
    "scenario",
    "run",
    "verdict",
    "x threshold",
    "first anomaly (s)",
    "top channels",
    "top joints",
    "truth",
    "reason",
    "run id",
]
METRIC_HEADERS = ["metric", "value", "interval", "n"]

#: Fewest runs with truth for a bootstrap interval over runs to be shown (with fewer, the
#: resampled runs repeat a handful of values and the interval says nothing).
MIN_BOOTSTRAP_RUNS = 5


def _fmt(x: float | None, kind: str, n: int | None = None) -> str:
    """A metric's number as text; n: what it rests on (fewer digits for small counts: a
    share of 20 runs moves in steps of 5 %, an AUC of 6 runs in steps of about 0.1)."""
    if x is None:
        return "n/a"
    small = n is not None and n < 100
    if kind == "pct":
        if small:
            return f"{100 * x:.0f} %"
        return f"{100 * x:.2f} %" if 0 < x < 0.01 else f"{100 * x:.1f} %"
    if kind == "sec":
        return f"{x:.3f}"
    if kind == "rate":
        return f"{x:.2f}"
    return f"{x:.2f}" if small else f"{x:.3f}"


def _interval(m: Mapping[str, Any], kind: str, level: int, n_runs: int) -> str:
    """The metric's interval as text: exact where it is a share with counts (`exact_ci`), a
    bootstrap over runs where there are at least MIN_BOOTSTRAP_RUNS runs, else none."""
    exact = m.get("exact_ci")
    if exact is not None and exact[0] is not None:
        n = m.get("n")
        return f"{level} % [{_fmt(exact[0], kind, n)}, {_fmt(exact[1], kind, n)}] (exact)"
    lo, hi = m["ci"]
    if n_runs < MIN_BOOTSTRAP_RUNS:
        return f"none ({n_runs} runs)"
    if lo is None:
        return "n/a"
    n = None if kind == "pct" else n_runs  # a share of samples keeps its digits
    return f"{level} % [{_fmt(lo, kind, n)}, {_fmt(hi, kind, n)}] (bootstrap)"


def _value(m: Mapping[str, Any], kind: str, n_runs: int) -> str:
    """A metric's value: "k of n (share)" for shares with counts, else the number."""
    if "k" in m and m["n"]:
        return f"{m['k']} of {m['n']} ({_fmt(m['value'], kind, m['n'])})"
    return _fmt(m["value"], kind, n_runs if kind != "pct" else m.get("n"))


def metric_table(summary: Mapping[str, Any]) -> list[list[str]]:
    """Rows (metric, value, interval, n) of the summary's metrics; empty without truth."""
    metrics = summary.get("metrics") or {}
    level = round(100 * float(metrics.get("level", 0.95)))
    n_runs = int(metrics.get("n_runs", MIN_BOOTSTRAP_RUNS))
    out = []
    for key, label, kind in METRIC_ROWS:
        m = metrics.get(key)
        if m is None:
            continue
        extra = ""
        if key == "false_alarms_per_hour":
            extra = f" over {m['hours']:.3f} h"
        elif key == "false_alarm_rate":
            extra = f", {m['alarms']} alarm(s)"
        interval = _interval(m, kind, level, n_runs)
        out.append([label, _value(m, kind, n_runs), interval, f"{m['n']}{extra}"])
    cal = metrics.get("calibration")
    if cal:
        out += [
            _calibration_row(key, label, cal[key], level, n_runs) for key, label in CALIBRATION_ROWS
        ]
    return out


def _calibration_row(
    key: str, label: str, m: Mapping[str, Any], level: int, n_runs: int
) -> list[str]:
    """One calibration check as a metric-table row: observed rate against the nominal one."""
    nominal = "unknown" if m["nominal"] is None else f"{100 * m['nominal']:g} %"
    if key == "sample_exceedance" and m["nominal"] is not None:
        # A sample's label is the max over its joint tests: up to G x alpha overall.
        nominal += " per joint test"
    return [
        label,
        f"{_value(m, 'pct', n_runs)} (nominal {nominal})",
        _interval(m, "pct", level, n_runs),
        str(m["n"]),
    ]


def times_threshold(statistic: float | None, threshold: float | None) -> str:
    """A run statistic as a multiple of its threshold ("2.35x"; over 1x means anomalous)."""
    if statistic is None or threshold is None or threshold <= 0:
        return "n/a"
    ratio = statistic / threshold
    return f"{ratio:.2f}x" if ratio < 100 else f"{ratio:.0f}x"


def run_table(summary: Mapping[str, Any]) -> list[list[str]]:
    """Rows (scenario, run, verdict, statistic as a multiple of the threshold, first anomaly,
    top channels, truth, reason, run id); run: the source file (`summarize`'s names); top
    channels only for runs not normal (a normal run's "top" channels are noise a reader would
    take for a finding; the JSON keeps them); reason is empty where SCORES gives none
    (`runs.parquet`'s `reason` column)."""
    out = []
    for r in summary["runs"]:
        first = "" if r["first_anomaly_s"] is None else f"{r['first_anomaly_s']:.3f}"
        truth = r["truth"] or "?"
        if r["training"]:
            truth += " (training)"
        out.append(
            [
                r["scenario"],
                r.get("name") or r["run_id"],
                r["verdict"],
                times_threshold(r["statistic"], r["threshold"]),
                first,
                "" if r["verdict"] == NORMAL else ", ".join(r["top_channels"][:3]),
                "" if r["verdict"] == NORMAL else joint_ranking(r.get("top_joints") or []),
                truth,
                r["reason"] or "",
                r["run_id"],
            ]
        )
    return out
