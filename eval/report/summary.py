"""The report's summary: SCORES and the ground truth -> one JSON-ready dict, and its tables.

The terminal table, the Markdown and the HTML are renderings of this one dict (`summarize`),
so `--json` and the files never disagree.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from trajcheck.core.jsonio import to_json
from trajcheck.eval.detect.labels import ANOMALOUS, NORMAL, VERDICTS
from trajcheck.eval.report.metrics import RunTruth, evaluate
from trajcheck.eval.report.scores import Scores
from trajcheck.eval.report.values import finite_or_none, first_finite

__all__ = [
    "METRIC_HEADERS",
    "METRIC_ROWS",
    "REPORT_SCHEMA",
    "RUN_HEADERS",
    "metric_table",
    "nominal_rates",
    "run_table",
    "summarize",
    "summary_json",
]

REPORT_SCHEMA = "trajcheck.report/1"


def summarize(
    scores: Scores,
    truth: Mapping[str, RunTruth] | None = None,
    scenarios: Mapping[str, str] | None = None,
    *,
    exclude: Iterable[str] = (),
    nominal_run_rate: float | None = None,
    nominal_sample_rate: float | None = None,
    n_boot: int = 500,
    seed: int = 0,
) -> dict[str, Any]:
    """Everything the report says, as one JSON-ready dict.

    truth / scenarios: from `truth_from_runs_table` (None = no ground truth: the table only);
    exclude: run_ids left out of the metrics (the training runs: calibration is judged on
    held-out normal runs only). Nominal rates default to the detector's record in SCORES.
    """
    truth = dict(truth or {})
    excluded = set(exclude)
    meta = scores.meta
    rows = _run_rows(scores, truth, dict(scenarios or {}), excluded)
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
                "reason": _text_or_none(r.get("reason")),
                "truth": None if tr is None else (ANOMALOUS if tr.anomalous else NORMAL),
                "fault_onset_s": None if tr is None else tr.onset_s,
                "training": run_id in excluded,
            }
        )
    rows.sort(key=lambda x: (x["scenario"], x["run_id"]))
    return rows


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
    "statistic / threshold",
    "first anomaly (s)",
    "top channels",
    "truth",
    "reason",
]
METRIC_HEADERS = ["metric", "value", "bootstrap interval over runs", "n"]


def _fmt(x: float | None, kind: str) -> str:
    if x is None:
        return "n/a"
    if kind == "pct":
        return f"{100 * x:.1f} %"
    if kind == "sec":
        return f"{x:.3f}"
    if kind == "rate":
        return f"{x:.2f}"
    return f"{x:.3f}"


def _interval(ci: list[float | None], kind: str) -> str:
    lo, hi = ci
    return f"[{_fmt(lo, kind)}, {_fmt(hi, kind)}]" if lo is not None else "n/a"


def metric_table(summary: Mapping[str, Any]) -> list[list[str]]:
    """Rows (metric, value, interval, n) of the summary's metrics; empty without truth."""
    metrics = summary.get("metrics") or {}
    level = round(100 * float(metrics.get("level", 0.95)))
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
        out.append(
            [
                label,
                _fmt(m["value"], kind),
                f"{level} % {_interval(m['ci'], kind)}",
                f"{m['n']}{extra}",
            ]
        )
    cal = metrics.get("calibration")
    if cal:
        out += [_calibration_row(key, label, cal[key], level) for key, label in CALIBRATION_ROWS]
    return out


def _calibration_row(key: str, label: str, m: Mapping[str, Any], level: int) -> list[str]:
    """One calibration check as a metric-table row: observed rate against the nominal one."""
    nominal = "unknown" if m["nominal"] is None else _fmt(m["nominal"], "pct")
    if key == "sample_exceedance" and m["nominal"] is not None:
        # A sample's label is the max over its joint tests: up to G x alpha overall.
        nominal += " per joint test"
    return [
        label,
        f"{_fmt(m['value'], 'pct')} (nominal {nominal})",
        f"{level} % {_interval(m['ci'], 'pct')}",
        str(m["n"]),
    ]


def run_table(summary: Mapping[str, Any]) -> list[list[str]]:
    """Rows (scenario, run, verdict, statistic / threshold, first anomaly, top channels, truth,
    reason); reason is empty where SCORES gives none (`runs.parquet`'s `reason` column)."""
    out = []
    for r in summary["runs"]:
        stat = "n/a" if r["statistic"] is None else f"{r['statistic']:.3g}"
        thr = "n/a" if r["threshold"] is None else f"{r['threshold']:.3g}"
        first = "" if r["first_anomaly_s"] is None else f"{r['first_anomaly_s']:.3f}"
        truth = r["truth"] or "?"
        if r["training"]:
            truth += " (training)"
        out.append(
            [
                r["scenario"],
                r["run_id"],
                r["verdict"],
                f"{stat} / {thr}",
                first,
                ", ".join(r["top_channels"][:3]),
                truth,
                r["reason"] or "",
            ]
        )
    return out
