"""What a report says about itself and its model: trajcheck's version, the date, and the model
in a few numbers (`trajcheck info MODEL` prints the same, in full).

`model_summary` reads a fitted detector into a JSON-ready dict: what it was fitted on
(training runs, selection, robot, behaviour), its channels and groups, the two run thresholds,
the stated rates, the decision rule (and its calibration) and the file's format version.
`about_lines` turns a report summary's "about" entry into the lines at the top of the page.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from trajcheck.core.version import tool_version

__all__ = ["about", "about_lines", "model_summary", "rule_text"]


def rule_text(det: Any) -> str:
    """The run rule of `det` in words (docs/method.md §6): from its recorded calibration
    (`calibration_`: rule, nominal and delivered rate) where the model file has one, else the
    rule of older files (the larger of a log-normal bound and a margin on the largest
    leave-one-run-out statistic)."""
    cal = getattr(det, "calibration_", None)
    if cal is None:
        return (
            "anomalous when the windowed or the whole-run statistic is over its threshold; "
            "each threshold is the larger of the log-normal predictive (1 - rate/2) bound of "
            f"the leave-one-run-out statistics and {det.loo_margin:g} x the largest of them"
        )
    if cal.rule == "conformal":
        how = (
            f"conformal: over the {cal.k}-th largest of {cal.n_runs} leave-one-run-out "
            f"statistics, false-alarm rate at most {100 * cal.rate:.3g} % (guaranteed)"
        )
    else:
        how = (
            f"parametric (log-normal leave-one-run-out statistics, assumed): false-alarm rate "
            f"{100 * cal.rate:.3g} % for {100 * cal.nominal:.3g} % asked"
        )
    margin = f", thresholds x {cal.margin:g}" if cal.margin != 1 else ""
    return f"anomalous when a run statistic is over its threshold; {how}{margin}"


def model_summary(det: Any, path: str | Path | None = None) -> dict[str, Any]:
    """A fitted detector in a few numbers, JSON-ready: path, hash, format version, robot,
    behaviour, training runs (ids, count, selection, lake), channels and groups, the run
    thresholds (window, whole run), rates, min_runs, support (s), the rule in words and its
    calibration record (None for files that have none)."""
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
            "whole_run": float(det.thresholds_[-1]),
        },
        "false_alarm_rate": float(det.false_alarm_rate),
        "sample_alpha": float(det.sample_alpha),
        "min_runs": int(det.min_runs_),
        "support_s": [float(det.support_[0]), float(det.support_[1])],
        "rule": rule_text(det),
        "calibration": _calibration(det),
    }


def _calibration(det: Any) -> dict[str, Any] | None:
    cal = getattr(det, "calibration_", None)
    return None if cal is None else dict(cal.as_dict())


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


def _same(x: str) -> str:
    return x


def about_lines(
    summary: Mapping[str, Any],
    code: Callable[[str], str] = _same,
    text: Callable[[str], str] = _same,
) -> list[str]:
    """The lines at the top of a report: who wrote it and when, and the model in one line.

    code(path) and text(name) format what comes from files for the page (`pages`: Markdown or
    HTML escaping); by default the text is left as it is.
    """
    info = summary.get("about")
    if not info:
        return []
    lines = [f"trajcheck {text(str(info['trajcheck']))}, report of {text(str(info['date']))}."]
    m = info.get("model")
    if m:
        sel = ", ".join(f"{k}={v}" for k, v in m["where"].items()) or "all runs"
        th = m["thresholds"]
        lines.append(
            f"Model {code(Path(m['path']).name if m['path'] else '?')}: fitted on "
            f"{m['n_runs']} runs ({text(sel)}), behaviour {text(str(m['behavior'] or '?'))}, "
            f"robot {text(str(m['robot'] or '?'))}; {len(m['channels'])} channels in "
            f"{len(m['groups'])} groups; run thresholds {th['window']:.3g} (window) and "
            f"{th['whole_run']:.3g} (whole run) for {_pct(m['false_alarm_rate'])} false "
            f"alarms; per-sample tail probability {_pct(m['sample_alpha'])}."
        )
    return lines
