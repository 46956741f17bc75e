"""`trajcheck export --mcap`: each run's scores and flagged intervals as a ROS2 MCAP file, to open
in Foxglove beside the original log (both on the log's own clock).

Written with rosbags (ROS2 Humble message definitions, CDR), standard message types only:

    <ns>/score        std_msgs/msg/Float64    per sample: the sample score (1 = the sample
                                              threshold; NaN = unknown), at the sample's stamp
    <ns>/<joint>/score  std_msgs/msg/Float64  the same, of each joint among the top channels
    <ns>/label        std_msgs/msg/String     "normal" / "anomalous" / "unknown", at the first
                                              sample and at every change (a state-transition
                                              panel draws it)
    <ns>/anomalies    diagnostic_msgs/msg/DiagnosticArray   at the start of each flagged
                      interval (level ERROR, message and values: start and end, s of the run
                      and stamp ns) and at its end (level OK)
    <ns>/verdict      diagnostic_msgs/msg/DiagnosticArray   once, at the first sample: the run's
                      verdict, its statistic over the threshold, first anomaly, top channels

`<ns>` is `/trajcheck` when the file holds one run, else `/trajcheck/<run_id>`. Every message's
log time is its sample's stamp (the lake's `t_ns`: the message's header stamp in the original
log), so Foxglove lines it up with the log's own topics. A flagged interval is a maximal run of
consecutive samples labelled anomalous. The file is written to a temporary name and renamed
into place: a crash leaves no partial file.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from trajcheck.eval.detect.labels import ANOMALOUS, NORMAL, UNKNOWN
from trajcheck.eval.errors import ReportError
from trajcheck.eval.report.plot import find_run
from trajcheck.eval.report.render import read_with_inputs, run_names
from trajcheck.eval.report.summary import summarize, times_threshold

__all__ = ["MCAP_TOPICS", "Export", "export_mcap", "flagged_intervals"]

#: Topic suffixes and their message types.
MCAP_TOPICS = {
    "score": "std_msgs/msg/Float64",
    "label": "std_msgs/msg/String",
    "anomalies": "diagnostic_msgs/msg/DiagnosticArray",
    "verdict": "diagnostic_msgs/msg/DiagnosticArray",
}

_LEVEL = {NORMAL: 0, ANOMALOUS: 2, UNKNOWN: 3}  # DiagnosticStatus OK, ERROR, STALE


@dataclass(frozen=True)
class Export:
    """What `export_mcap` wrote: the file, the runs, the messages and flagged intervals."""

    path: Path
    run_ids: list[str]
    messages: int
    intervals: int


def flagged_intervals(t: np.ndarray, flagged: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) sample indices of each maximal run of consecutive flagged samples.

    t: (N,) sorted (only its length is used); flagged: (N,) bool."""
    f = np.asarray(flagged, dtype=bool)
    if len(t) != len(f):
        raise ValueError(f"t and flagged differ in length: {len(t)} vs {len(f)}")
    edges = np.diff(np.r_[0, f.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def export_mcap(
    scores_path: str | Path,
    out: str | Path,
    *,
    runs: Sequence[str] | None = None,
    lake: str | Path | None = None,
) -> Export:
    """Write the scores and flagged intervals of SCORES' runs (`runs`: ids or source names;
    None = all) as the MCAP file `out`. lake: where the runs' clocks are (`t_start_ns`;
    default: the lake SCORES records), unless SCORES samples carry `t_ns`. Raises ReportError
    for an unknown run, a run with no clock, or an output name not ending in .mcap."""
    path = Path(out)
    if path.suffix != ".mcap":
        raise ReportError(f"{path}: the export is written as an .mcap file")
    scores, lake_path, _ = read_with_inputs(scores_path, lake, None)
    summary = summarize(scores, None, names=run_names(lake_path))
    rows = (
        [find_run(summary["runs"], r, scores_path) for r in dict.fromkeys(runs)]
        if runs
        else summary["runs"]
    )
    if not rows:
        raise ReportError(f"{scores_path}: no runs to export")
    starts = _start_ns(lake_path)
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    messages: list[tuple[int, str, str, bytes]] = []
    n_intervals = 0
    for row in rows:
        samples = scores.samples[scores.samples["run_id"] == row["run_id"]]
        samples = samples.sort_values("t", kind="stable")
        stamps = _stamps(samples, starts.get(row["run_id"]), row, scores_path)
        ns = "/trajcheck" if len(rows) == 1 else f"/trajcheck/{row['run_id']}"
        run_messages, k = _run_messages(ts, ns, row, samples, stamps)
        messages += run_messages
        n_intervals += k
    messages.sort(key=lambda m: m[0])  # log-time order
    _write(ts, path, messages)
    return Export(path, [r["run_id"] for r in rows], len(messages), n_intervals)


def _start_ns(lake_path: Path | None) -> dict[str, int]:
    """run_id -> the stamp (ns) of its first sample, from the lake's runs table."""
    if lake_path is None:
        return {}
    from trajcheck.ingest import Lake

    table = Lake(lake_path).runs()
    return {
        str(r): int(v)
        for r, v in zip(table["run_id"], table["t_start_ns"], strict=True)
        if v is not None and not pd.isna(v)
    }


def _stamps(
    samples: pd.DataFrame, start_ns: int | None, row: Mapping[str, Any], where: object
) -> np.ndarray:
    """(N,) int64 stamp (ns) of each sample: SCORES' t_ns, else the run's start + t."""
    if "t_ns" in samples.columns:
        return samples["t_ns"].to_numpy(dtype=np.int64)
    if start_ns is None:
        raise ReportError(
            f"{where}: run {row.get('name') or row['run_id']} has no clock: its samples carry no "
            "t_ns and no lake with its start is known (give --lake)"
        )
    return start_ns + np.round(samples["t"].to_numpy(np.float64) * 1e9).astype(np.int64)


def _run_messages(
    ts: Any, ns: str, row: Mapping[str, Any], samples: pd.DataFrame, stamps: np.ndarray
) -> tuple[list[tuple[int, str, str, bytes]], int]:
    """(log ns, topic, type, CDR bytes) of one run's messages; and its flagged intervals."""
    Float64 = ts.types["std_msgs/msg/Float64"]
    String = ts.types["std_msgs/msg/String"]
    out: list[tuple[int, str, str, bytes]] = []

    def add(stamp: int, topic: str, msgtype: str, msg: Any) -> None:
        out.append((int(stamp), topic, msgtype, bytes(ts.serialize_cdr(msg, msgtype))))

    t = samples["t"].to_numpy(np.float64)
    label = samples["label"].astype(str).to_numpy()
    score_cols = {"score": "score"} | {
        f"{g}/score": f"{g}.score"
        for g in dict.fromkeys(c.rpartition(".")[0] for c in row["top_channels"])
        if f"{g}.score" in samples.columns
    }
    for topic, col in score_cols.items():
        for stamp, v in zip(stamps, samples[col].to_numpy(np.float64), strict=True):
            add(stamp, f"{ns}/{topic}", "std_msgs/msg/Float64", Float64(data=float(v)))
    change = np.flatnonzero(np.r_[True, label[1:] != label[:-1]]) if len(label) else []
    for i in change:
        add(stamps[i], f"{ns}/label", "std_msgs/msg/String", String(data=str(label[i])))
    intervals = flagged_intervals(t, label == ANOMALOUS)
    for a, b in intervals:
        end = min(b + 1, len(t) - 1)  # the first sample after it, where there is one
        for stamp, level, text, values in (
            (stamps[a], 2, f"anomalous from {t[a]:.3f} s to {t[b]:.3f} s (run time)", True),
            (stamps[end], 0, f"normal again after {t[b]:.3f} s (run time)", False),
        ):
            extra = _interval_values(t, stamps, a, b) if values else {}
            msg = _diagnostic(ts, stamp, row, level, text, extra)
            add(stamp, f"{ns}/anomalies", "diagnostic_msgs/msg/DiagnosticArray", msg)
    if len(t):
        msg = _diagnostic(ts, stamps[0], row, _LEVEL.get(row["verdict"], 3), _verdict(row), {})
        add(stamps[0], f"{ns}/verdict", "diagnostic_msgs/msg/DiagnosticArray", msg)
    return out, len(intervals)


def _interval_values(t: np.ndarray, stamps: np.ndarray, a: int, b: int) -> dict[str, str]:
    return {
        "start_s": f"{t[a]:.6f}",
        "end_s": f"{t[b]:.6f}",
        "start_ns": str(int(stamps[a])),
        "end_ns": str(int(stamps[b])),
        "samples": str(b - a + 1),
    }


def _verdict(row: Mapping[str, Any]) -> str:
    first = row.get("first_anomaly_s")
    parts = [
        f"{row['verdict']}: run statistic {times_threshold(row['statistic'], row['threshold'])} "
        "its threshold"
    ]
    if first is not None:
        parts.append(f"first anomaly {first:.3f} s")
    if row["top_channels"]:
        parts.append("top channels " + ", ".join(row["top_channels"]))
    if row.get("reason"):
        parts.append(str(row["reason"]))
    return "; ".join(parts)


def _diagnostic(
    ts: Any, stamp: int, row: Mapping[str, Any], level: int, text: str, values: Mapping[str, str]
) -> Any:
    """A DiagnosticArray of one status about run `row`, stamped `stamp` (ns)."""
    T = ts.types
    sec, nsec = divmod(int(stamp), 1_000_000_000)
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=""
    )
    kv = T["diagnostic_msgs/msg/KeyValue"]
    status = T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=int(level),
        name=f"trajcheck: {row.get('name') or row['run_id']}",
        message=text,
        hardware_id=str(row["run_id"]),
        values=[kv(key=k, value=v) for k, v in values.items()],
    )
    return T["diagnostic_msgs/msg/DiagnosticArray"](header=header, status=[status])


def _write(ts: Any, path: Path, messages: Sequence[tuple[int, str, str, bytes]]) -> None:
    """The messages as one MCAP file at `path`: a rosbag2 folder in a temporary place, whose
    .mcap file is renamed into place (the folder's metadata.yaml is not needed to read it)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    except OSError as err:
        raise ReportError(f"{path}: cannot write the export: {err}") from err
    try:
        bag = tmp / "bag"
        with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {}
            for _, topic, msgtype, _ in messages:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            for stamp, topic, _, data in messages:
                writer.write(conns[topic], stamp, data)
        os.replace(bag / "bag.mcap", path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
