"""Ground truth for a report: what really happened in each run, from the lake's runs table.

The simulator writes each run's truth (faults, anomalous intervals on the stamp clock, the fall)
into the lake's runs/ rows; here it becomes one `RunTruth` per run on the run's own t axis.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from trajcheck.eval.errors import ReportError
from trajcheck.eval.report.metrics import RunTruth
from trajcheck.eval.report.values import finite_or_none

__all__ = ["RunTruth", "truth_from_lake", "truth_from_runs_table"]


def _link_parent_joints() -> dict[str, str]:
    """Link name -> the joint that moves it, from the project's robot (a fault on link `l_lleg`
    is attributed to `l_leg_kny`, the joint whose torque carries it)."""
    try:
        from trajcheck.core.robot import JOINTS
    except ImportError:  # the simulator is optional for reading reports
        return {}
    return {j.child: j.name for j in JOINTS}


def truth_from_runs_table(
    runs: pd.DataFrame, t0_ns: Mapping[str, int] | None = None
) -> tuple[dict[str, RunTruth], dict[str, str]]:
    """Ground truth per run from the lake's runs/ rows: ({run_id: RunTruth}, {run_id: scenario}).

    runs: columns run_id, scenario, truth (JSON string or null), fault_onset_s, fall_start_s;
    t0_ns: each run's first sample stamp (ns), to put `anomalous_intervals_ns` (stamp clock) on
    the run's t axis. Runs whose truth is null have no entry in the first dict.
    """
    link_joint = _link_parent_joints()
    truths: dict[str, RunTruth] = {}
    scenarios: dict[str, str] = {}
    for row in runs.to_dict("records"):
        run_id = str(row["run_id"])
        scenarios[run_id] = str(row.get("scenario") or "?")
        doc = _truth_doc(run_id, row.get("truth"))
        if doc is not None:
            truths[run_id] = _run_truth(run_id, row, doc, link_joint, t0_ns)
    return truths, scenarios


def _truth_doc(run_id: str, raw: object) -> dict[str, Any] | None:
    """The run's truth record (a JSON string or a mapping); None when the lake has none."""
    if raw is None or (isinstance(raw, float) and math.isnan(raw)):
        return None
    try:
        return json.loads(raw) if isinstance(raw, str) else dict(raw)  # type: ignore[call-overload]
    except (TypeError, ValueError) as err:
        raise ReportError(f"run {run_id}: truth is not valid JSON: {err}") from err


def _run_truth(
    run_id: str,
    row: Mapping[str, Any],
    doc: Mapping[str, Any],
    link_joint: Mapping[str, str],
    t0_ns: Mapping[str, int] | None,
) -> RunTruth:
    """One run's RunTruth from its runs/ row and truth record."""
    faults = doc.get("faults") or []
    intervals = _intervals_s(run_id, doc, t0_ns)
    onset = finite_or_none(row.get("fault_onset_s"))
    fall = finite_or_none(row.get("fall_start_s")) is not None or bool(doc.get("fall_start_ns"))
    anomalous = bool(faults) or bool(intervals) or fall
    if anomalous and onset is None and intervals:
        onset = min(a for a, _ in intervals)
    return RunTruth(
        anomalous=anomalous,
        intervals_s=tuple(intervals),
        onset_s=onset,
        fault_joints=tuple(dict.fromkeys(_fault_joints(faults, link_joint))),
        fall=fall,
    )


def _fault_joints(faults: Sequence[Mapping[str, Any]], link_joint: Mapping[str, str]) -> list[str]:
    """The joint each fault acts on: its own joint, else the parent joint of its link."""
    joints: list[str] = []
    for f in faults:
        if f.get("joint"):
            joints.append(str(f["joint"]))
        elif f.get("link") and f["link"] in link_joint:
            joints.append(link_joint[f["link"]])
    return joints


def _intervals_s(
    run_id: str, doc: Mapping[str, Any], t0_ns: Mapping[str, int] | None
) -> list[tuple[float, float]]:
    """The truth's anomalous intervals (stamp clock, ns) on the run's t axis (s)."""
    if not doc.get("anomalous_intervals_ns"):
        return []
    if t0_ns is None or run_id not in t0_ns:
        raise ReportError(
            f"run {run_id}: truth has anomalous_intervals_ns but the run's first stamp "
            "is unknown; pass the lake so its t_ns can place them"
        )
    base = int(t0_ns[run_id])
    return [((a - base) * 1e-9, (b - base) * 1e-9) for a, b in doc["anomalous_intervals_ns"]]


def truth_from_lake(lake: Any) -> tuple[dict[str, RunTruth], dict[str, str]]:
    """Ground truth and scenario of every run in `lake` (a `trajcheck.ingest.Lake` or a path).

    The lake's `t_start_ns` (the run's first stamp) places the truth's stamp-clock intervals
    on the run's t axis.
    """
    from trajcheck.ingest import Lake

    lake = lake if isinstance(lake, Lake) else Lake(lake)
    runs = lake.runs()
    t0 = {
        str(r): int(v)
        for r, v in zip(runs["run_id"], runs["t_start_ns"], strict=True)
        if v is not None and not pd.isna(v)
    }
    return truth_from_runs_table(runs, t0)
