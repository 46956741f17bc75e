"""What a report says about itself and its model: trajcheck's version, the date, and the model
in a few numbers (`trajcheck info MODEL` prints the same, in full).

`model_summary` reads a fitted detector into a JSON-ready dict: what it was fitted on
(training runs, selection, robot, behaviour), its channels and groups, the two run thresholds
and how each was set, the stated rates, the decision rule and the file's format version.
`about_lines` turns a report summary's "about" entry into the lines at the top of the page.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from trajcheck.core.version import tool_version

__all__ = ["about", "about_lines", "model_summary", "rule_text"]


def rule_text(det: Any) -> str:
    """The run rule of `det` in words (docs/method.md §6): the model file's own description
    when it records one (`rule_`), else the rule this trajcheck calibrates."""
    recorded = getattr(det, "rule_", None)
    if isinstance(recorded, str) and recorded:
        return recorded
    if isinstance(recorded, Mapping) and recorded.get("text"):
        return str(recorded["text"])
    return (
        "anomalous when the windowed or the whole-run statistic is over its threshold; each "
        f"threshold is the larger of the log-normal predictive (1 - rate/2) bound of the "
        f"leave-one-run-out statistics and {det.loo_margin:g} x the largest of them"
    )


def _threshold_source(det: Any, k: int) -> str:
    """Which term set run threshold k (0 window, 1 whole run): the margin or the bound."""
    loo = np.asarray(getattr(det, "loo_statistics_", np.empty((0, 2))), dtype=np.float64)
    if loo.ndim != 2 or loo.shape[0] == 0:
        return "unknown"
    by_margin = float(det.loo_margin) * float(loo[:, k].max())
    return "margin" if np.isclose(by_margin, float(det.thresholds_[k])) else "log-normal bound"


def model_summary(det: Any, path: str | Path | None = None) -> dict[str, Any]:
    """A fitted detector in a few numbers, JSON-ready: path, hash, format version, robot,
    behaviour, training runs (ids, count, selection, lake), channels and groups, the run
    thresholds (window, whole run) with what set each, rates, min_runs, support (s), rule."""
    from trajcheck.eval.detect.model_file import FORMAT_VERSION

    fitted_on = dict(getattr(det, "fitted_on_", {}) or {})
    return {
        "path": None if path is None else str(path),
        "hash": getattr(det, "hash_", None),
        "format_version": FORMAT_VERSION,
        "robot": det.robot_,
        "behavior": det.behavior_,
        "n_runs": int(det.n_runs_),
        "run_ids": list(det.run_ids_),
        "where": dict(fitted_on.get("where") or {}),
        "lake": fitted_on.get("source"),
        "channels": list(det.channels_),
        "groups": list(det.groups_),
        "thresholds": {
            "window": float(det.thresholds_[0]),
            "whole_run": float(det.thresholds_[1]),
            "set_by": [_threshold_source(det, 0), _threshold_source(det, 1)],
        },
        "false_alarm_rate": float(det.false_alarm_rate),
        "sample_alpha": float(det.sample_alpha),
        "min_runs": int(det.min_runs_),
        "support_s": [float(det.support_[0]), float(det.support_[1])],
        "rule": rule_text(det),
    }


def about(model: Mapping[str, Any] | None, date: dt.date | str | None = None) -> dict[str, Any]:
    """A report summary's "about" entry: trajcheck's version, the date (ISO; default today)
    and the model's summary (`model_summary`, or None when the report has no model)."""
    day = date or dt.date.today()
    return {
        "trajcheck": tool_version(),
        "date": day if isinstance(day, str) else day.isoformat(),
        "model": None if model is None else dict(model),
    }


def _pct(x: float) -> str:
    return f"{100 * x:g} %"


def about_lines(summary: Mapping[str, Any]) -> list[str]:
    """The lines at the top of a report: who wrote it and when, and the model in one line."""
    info = summary.get("about")
    if not info:
        return []
    lines = [f"trajcheck {info['trajcheck']}, report of {info['date']}."]
    m = info.get("model")
    if m:
        sel = ", ".join(f"{k}={v}" for k, v in m["where"].items()) or "all runs"
        th = m["thresholds"]
        lines.append(
            f"Model `{Path(m['path']).name if m['path'] else '?'}`: fitted on {m['n_runs']} "
            f"runs ({sel}) of {m['behavior'] or '?'} by {m['robot'] or '?'}; "
            f"{len(m['channels'])} channels in {len(m['groups'])} groups; run thresholds "
            f"{th['window']:.3g} (window) and {th['whole_run']:.3g} (whole run) for "
            f"{_pct(m['false_alarm_rate'])} false alarms; per-sample tail probability "
            f"{_pct(m['sample_alpha'])}."
        )
    return lines
