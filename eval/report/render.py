"""`trajcheck report`: SCORES (+ the lake's ground truth) -> a summary, a terminal table,
`report.md` and a self-contained `report.html`.

The summary is one JSON-ready dict (`summarize`); the terminal table, the Markdown and the HTML
are renderings of it, so `--json` and the files never disagree.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import pandas as pd

from trajcheck.eval.errors import ReportError
from trajcheck.eval.report.figures import Panel, render_panels
from trajcheck.eval.report.metrics import RunTruth, evaluate

if TYPE_CHECKING:
    from rich.console import Console

__all__ = [
    "REPORT_SCHEMA",
    "DetectorFigures",
    "FigureSource",
    "Report",
    "ReportError",
    "Scores",
    "build_report",
    "flagged_figures",
    "metric_table",
    "nominal_rates",
    "print_summary",
    "read_scores",
    "report_from_paths",
    "run_table",
    "summarize",
    "summary_json",
    "truth_from_lake",
    "truth_from_runs_table",
    "write_report",
]

REPORT_SCHEMA = "trajcheck.report/1"
SAMPLE_COLUMNS = ("run_id", "t", "score", "label")
RUN_COLUMNS = ("run_id", "verdict", "statistic", "threshold", "first_anomaly_s", "top_channels")
VERDICTS = ("normal", "anomalous", "unknown")
#: Channels drawn for falls (the paper's Fig. 6-7: CoM height and vertical velocity).
FALL_CHANNELS = ("com.z", "com.vz")


@dataclass
class Scores:
    """A SCORES folder read into memory: samples (run_id, t, score, label, per-joint columns),
    runs (one row per run) and whatever the detector recorded about itself in `meta`."""

    path: Path
    samples: pd.DataFrame
    runs: pd.DataFrame
    meta: dict[str, Any] = field(default_factory=dict)


def read_scores(path: str | Path, *, columns: Sequence[str] | None = None) -> Scores:
    """Read SCORES/samples/ and SCORES/runs.parquet, checking the fixed layout.

    columns: sample columns to read besides run_id, t, score, label (None = all).
    """
    path = Path(path)
    runs_file, samples_dir = path / "runs.parquet", path / "samples"
    if not path.is_dir():
        raise ReportError(f"{path}: no such SCORES folder (write one with `trajcheck score`)")
    if not runs_file.is_file():
        raise ReportError(f"{path}: runs.parquet is missing; is this a SCORES folder?")
    if not samples_dir.exists():
        raise ReportError(f"{path}: samples/ is missing; is this a SCORES folder?")
    try:
        runs = pd.read_parquet(runs_file)
        cols = None if columns is None else list(dict.fromkeys([*SAMPLE_COLUMNS, *columns]))
        samples = pd.read_parquet(samples_dir, columns=cols)
    except (OSError, ValueError) as err:  # pyarrow's errors derive from these
        raise ReportError(f"{path}: cannot read the SCORES Parquet files: {err}") from err
    for name, frame, need in (
        ("runs.parquet", runs, RUN_COLUMNS),
        ("samples/", samples, SAMPLE_COLUMNS),
    ):
        missing = [c for c in need if c not in frame.columns]
        if missing:
            raise ReportError(f"{path / name}: missing column(s) {', '.join(missing)}")
    bad = sorted(set(runs["verdict"].astype(str)) - set(VERDICTS))
    if bad:
        raise ReportError(
            f"{runs_file}: verdict must be one of {', '.join(VERDICTS)}; found {', '.join(bad)}"
        )
    samples["run_id"] = samples["run_id"].astype(str)
    runs["run_id"] = runs["run_id"].astype(str)
    return Scores(path=path, samples=samples, runs=runs, meta=_read_meta(path, runs_file))


def _read_meta(path: Path, runs_file: Path) -> dict[str, Any]:
    """The detector's own record (lake, model, nominal rates), wherever it left one."""
    meta: dict[str, Any] = {}
    for name in ("meta.json", "scores.json"):
        if (path / name).is_file():
            try:
                meta.update(json.loads((path / name).read_text()))
            except json.JSONDecodeError as err:
                raise ReportError(f"{path / name}: not valid JSON: {err}") from err
    import pyarrow.parquet as pq

    kv = pq.read_schema(runs_file).metadata or {}
    for key, value in kv.items():
        k = key.decode(errors="replace")
        if k.startswith("trajcheck"):
            try:
                parsed = json.loads(value)
            except json.JSONDecodeError:
                parsed = value.decode(errors="replace")
            if isinstance(parsed, dict):
                meta.update(parsed)
            else:
                meta[k] = parsed
    return meta


# --- ground truth --------------------------------------------------------------------------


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
        raw = row.get("truth")
        if raw is None or (isinstance(raw, float) and math.isnan(raw)):
            continue
        try:
            doc = json.loads(raw) if isinstance(raw, str) else dict(raw)
        except (TypeError, ValueError) as err:
            raise ReportError(f"run {run_id}: truth is not valid JSON: {err}") from err
        faults = doc.get("faults") or []
        joints: list[str] = []
        for f in faults:
            if f.get("joint"):
                joints.append(str(f["joint"]))
            elif f.get("link") and f["link"] in link_joint:
                joints.append(link_joint[f["link"]])
        intervals: list[tuple[float, float]] = []
        if doc.get("anomalous_intervals_ns"):
            if t0_ns is None or run_id not in t0_ns:
                raise ReportError(
                    f"run {run_id}: truth has anomalous_intervals_ns but the run's first stamp "
                    "is unknown; pass the lake so its t_ns can place them"
                )
            base = int(t0_ns[run_id])
            intervals = [
                ((a - base) * 1e-9, (b - base) * 1e-9) for a, b in doc["anomalous_intervals_ns"]
            ]
        onset = _float_or_none(row.get("fault_onset_s"))
        fall = _float_or_none(row.get("fall_start_s")) is not None or bool(doc.get("fall_start_ns"))
        anomalous = bool(faults) or bool(intervals) or fall
        if anomalous and onset is None and intervals:
            onset = min(a for a, _ in intervals)
        truths[run_id] = RunTruth(
            anomalous=anomalous,
            intervals_s=tuple(intervals),
            onset_s=onset,
            fault_joints=tuple(dict.fromkeys(joints)),
            fall=fall,
        )
    return truths, scenarios


def _float_or_none(x: object) -> float | None:
    if x is None:
        return None
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


# --- the summary ---------------------------------------------------------------------------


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
    scenarios = dict(scenarios or {})
    excluded = set(exclude)
    meta = scores.meta
    nominal_run_rate = _first(nominal_run_rate, meta.get("false_alarm_rate"), meta.get("alpha"))
    nominal_sample_rate = _first(
        nominal_sample_rate, meta.get("sample_rate_nominal"), meta.get("sample_alpha")
    )
    runs = scores.runs
    rows = []
    for r in runs.to_dict("records"):
        run_id = str(r["run_id"])
        tr = truth.get(run_id)
        rows.append(
            {
                "run_id": run_id,
                "scenario": scenarios.get(run_id, r.get("scenario") or "?"),
                "verdict": str(r["verdict"]),
                "statistic": _float_or_none(r["statistic"]),
                "threshold": _float_or_none(r["threshold"]),
                "first_anomaly_s": _float_or_none(r["first_anomaly_s"]),
                "top_channels": [
                    str(c) for c in (r["top_channels"] if r["top_channels"] is not None else [])
                ],
                "truth": None if tr is None else ("anomalous" if tr.anomalous else "normal"),
                "fault_onset_s": None if tr is None else tr.onset_s,
                "training": run_id in excluded,
            }
        )
    rows.sort(key=lambda x: (x["scenario"], x["run_id"]))
    per_scenario: dict[str, dict[str, Any]] = {}
    for row in rows:
        s = per_scenario.setdefault(
            row["scenario"], {"scenario": row["scenario"], "runs": 0, **dict.fromkeys(VERDICTS, 0)}
        )
        s["runs"] += 1
        s[row["verdict"]] += 1
    evaluated = {k: v for k, v in truth.items() if k not in excluded}
    metrics = (
        evaluate(
            runs,
            scores.samples,
            evaluated,
            nominal_run_rate=nominal_run_rate,
            nominal_sample_rate=nominal_sample_rate,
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
        "n_anomalous": sum(r["verdict"] == "anomalous" for r in rows),
        "scenarios": list(per_scenario.values()),
        "runs": rows,
        "metrics": metrics or None,
    }


def _first(*values: object) -> float | None:
    for v in values:
        f = _float_or_none(v)
        if f is not None:
            return f
    return None


# --- renderings ----------------------------------------------------------------------------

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


def metric_table(summary: Mapping[str, Any]) -> list[list[str]]:
    """Rows (metric, value, interval, n) of the summary's metrics; empty without truth."""
    metrics = summary.get("metrics") or {}
    level = round(100 * float(metrics.get("level", 0.95)))
    out = []
    for key, label, kind in METRIC_ROWS:
        m = metrics.get(key)
        if m is None:
            continue
        lo, hi = m["ci"]
        ci = f"[{_fmt(lo, kind)}, {_fmt(hi, kind)}]" if lo is not None else "n/a"
        extra = ""
        if key == "false_alarms_per_hour":
            extra = f" over {m['hours']:.3f} h"
        elif key == "false_alarm_rate":
            extra = f", {m['alarms']} alarm(s)"
        out.append([label, _fmt(m["value"], kind), f"{level} % {ci}", f"{m['n']}{extra}"])
    cal = metrics.get("calibration")
    if cal:
        for key, label in (
            ("sample_exceedance", "Calibration: per-sample exceedance on held-out normal runs"),
            ("run_false_alarm", "Calibration: run false-alarm rate on held-out normal runs"),
        ):
            m = cal[key]
            nominal = "unknown" if m["nominal"] is None else _fmt(m["nominal"], "pct")
            if key == "sample_exceedance" and m["nominal"] is not None:
                # A sample's label is the max over its joint tests: up to G x alpha overall.
                nominal += " per joint test"
            lo, hi = m["ci"]
            ci = f"[{_fmt(lo, 'pct')}, {_fmt(hi, 'pct')}]" if lo is not None else "n/a"
            out.append(
                [
                    label,
                    f"{_fmt(m['value'], 'pct')} (nominal {nominal})",
                    f"{level} % {ci}",
                    str(m["n"]),
                ]
            )
    return out


def run_table(summary: Mapping[str, Any]) -> list[list[str]]:
    """Rows (scenario, run, verdict, statistic / threshold, first anomaly, top channels, truth)."""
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
            ]
        )
    return out


RUN_HEADERS = [
    "scenario",
    "run",
    "verdict",
    "statistic / threshold",
    "first anomaly (s)",
    "top channels",
    "truth",
]
METRIC_HEADERS = ["metric", "value", "bootstrap interval over runs", "n"]


def print_summary(summary: Mapping[str, Any], console: Console | None = None) -> None:
    """The terminal table (rich): runs per scenario, then the metrics where truth exists."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    table = Table(
        title=f"trajcheck report: {summary['n_anomalous']} of {summary['n_runs']} runs anomalous"
    )
    for h in RUN_HEADERS:
        table.add_column(h, overflow="fold")
    style = {"anomalous": "bold red", "normal": "green", "unknown": "yellow"}
    previous = None
    for row in run_table(summary):
        if previous is not None and row[0] != previous:
            table.add_section()
        previous = row[0]
        table.add_row(*row[:2], f"[{style[row[2]]}]{row[2]}[/]", *row[3:])
    console.print(table)
    rows = metric_table(summary)
    if rows:
        mt = Table(title="Metrics against ground truth (training runs excluded)")
        for h in METRIC_HEADERS:
            mt.add_column(h, overflow="fold")
        for row in rows:
            mt.add_row(*row)
        console.print(mt)
    else:
        console.print("No ground truth for these runs: metrics not computed.")


class FigureSource(Protocol):
    """Supplies the curves of a run's figure (training runs, model band, run) per channel."""

    def panels(
        self, run_id: str, channels: Sequence[str], flagged: pd.DataFrame
    ) -> list[Panel]:  # pragma: no cover - protocol
        """Panels for `channels` of run `run_id`; flagged: that run's scored samples."""
        ...


@dataclass
class Report:
    """What `build_report` wrote: the summary and the two files."""

    summary: dict[str, Any]
    markdown: Path
    html: Path
    figures: list[Path]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)[:80]


def flagged_figures(
    summary: Mapping[str, Any],
    scores: Scores,
    truth: Mapping[str, RunTruth],
    source: FigureSource,
    max_runs: int = 8,
    max_channels: int = 3,
) -> list[tuple[str, str, bytes]]:
    """(name, caption, png) for the flagged runs, most anomalous first (statistic / threshold)."""
    flagged = [r for r in summary["runs"] if r["verdict"] == "anomalous"]

    def severity(r: Mapping[str, Any]) -> float:
        if r["statistic"] is None or not r["threshold"]:
            return 0.0
        return r["statistic"] / r["threshold"]

    flagged.sort(key=severity, reverse=True)
    out = []
    for r in flagged[:max_runs]:
        channels = list(dict.fromkeys(r["top_channels"]))[:max_channels]
        tr = truth.get(r["run_id"])
        if (tr is not None and tr.fall) or any(c in FALL_CHANNELS for c in channels):
            channels += [c for c in FALL_CHANNELS if c not in channels]
        if not channels:
            continue
        samples = scores.samples[scores.samples["run_id"] == r["run_id"]]
        panels = source.panels(r["run_id"], channels, samples)
        if not panels:
            continue
        title = f"{r['scenario']} / {r['run_id']}: flagged; top channels"
        png = render_panels(panels, title)
        caption = (
            f"Run {r['run_id']} ({r['scenario']}): training runs in blue, model and band "
            "in black/grey, this run in red, samples flagged by the joint's test marked x."
        )
        out.append((f"{_slug(r['run_id'])}.png", caption, png))
    return out


def write_report(
    summary: Mapping[str, Any],
    out_dir: str | Path,
    figures: Sequence[tuple[str, str, bytes]] = (),
) -> Report:
    """Write DIR/report.md (figures beside it in DIR/figures/) and DIR/report.html (figures
    embedded as base64 PNG, no external reference, readable offline)."""
    out = Path(out_dir)
    fig_dir = out / "figures"
    try:
        fig_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReportError(f"{out}: cannot create the report folder: {err}") from err
    for stale in fig_dir.glob("*.png"):  # figures of an earlier report of other runs
        stale.unlink()
    paths = []
    for name, _, png in figures:
        p = fig_dir / name
        p.write_bytes(png)
        paths.append(p)
    md = out / "report.md"
    page = out / "report.html"
    _atomic_write(md, _markdown(summary, figures))
    _atomic_write(page, _html(summary, figures))
    return Report(summary=dict(summary), markdown=md, html=page, figures=paths)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)  # never a half-written report


def _intro(summary: Mapping[str, Any]) -> list[str]:
    lines = [
        f"{summary['n_anomalous']} of {summary['n_runs']} runs anomalous.",
        f"Scores: `{summary['scores']}`"
        + (f"; lake: `{summary['lake']}`" if summary["lake"] else "")
        + (f"; model: `{summary['model']}`" if summary["model"] else "")
        + ".",
    ]
    scen = ", ".join(
        f"{s['scenario']}: {s['anomalous']}/{s['runs']} anomalous"
        + (f" ({s['unknown']} unknown)" if s["unknown"] else "")
        for s in summary["scenarios"]
    )
    lines.append(f"Per scenario: {scen}.")
    return lines


NOTES = (
    "Metrics use the runs with ground truth, training runs excluded. Intervals are percentile "
    "bootstraps over runs (runs resampled with replacement). Per-sample precision, recall and "
    "F1 are unadjusted: every sample counts once against the ground-truth anomalous intervals; "
    "no point adjustment. Samples labelled unknown are left out of them. Time to detection is "
    "the first flagged sample at or after the fault onset, on detected faulty runs. Attribution "
    "counts detected runs whose faulty joint is known (a link fault counts as its parent joint). "
    "A sample is anomalous when any of its joint tests is, so its nominal exceedance is up to "
    "the number of joints times the per-test rate."
)


def _md_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    def cell(x: str) -> str:
        return str(x).replace("|", "\\|")

    return [
        "| " + " | ".join(headers) + " |",
        "|" + "---|" * len(headers),
        *("| " + " | ".join(cell(c) for c in row) + " |" for row in rows),
    ]


def _markdown(summary: Mapping[str, Any], figures: Sequence[tuple[str, str, bytes]]) -> str:
    lines = ["# trajcheck report", "", *_intro(summary), "", "## Runs", ""]
    lines += _md_table(RUN_HEADERS, run_table(summary))
    rows = metric_table(summary)
    lines += ["", "## Metrics", ""]
    if rows:
        lines += [*_md_table(METRIC_HEADERS, rows), "", NOTES]
    else:
        lines.append("No ground truth for these runs: metrics not computed.")
    if figures:
        lines += ["", "## Figures", ""]
        for name, caption, _ in figures:
            lines += [f"![{caption}](figures/{name})", "", caption, ""]
    return "\n".join(lines) + "\n"


_CSS = (
    "body{font-family:system-ui,sans-serif;margin:2em;max-width:72em}"
    "table{border-collapse:collapse;margin:1em 0;font-size:.9em}"
    "td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left}"
    "th{background:#f3f3f3}.anomalous{color:#b00;font-weight:bold}.normal{color:#070}"
    ".unknown{color:#a60}img{max-width:100%}figure{margin:1.5em 0}"
)


def _html_table(
    headers: Sequence[str], rows: Sequence[Sequence[str]], verdict_col: int = -1
) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = []
    for row in rows:
        cells = []
        for i, c in enumerate(row):
            cls = f' class="{html.escape(c)}"' if i == verdict_col else ""
            cells.append(f"<td{cls}>{html.escape(str(c))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _inline_code(text: str) -> str:
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", html.escape(text))


def _html(summary: Mapping[str, Any], figures: Sequence[tuple[str, str, bytes]]) -> str:
    parts = [
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">',
        f"<title>trajcheck report</title><style>{_CSS}</style></head><body>",
        "<h1>trajcheck report</h1>",
        *(f"<p>{_inline_code(line)}</p>" for line in _intro(summary)),
        "<h2>Runs</h2>",
        _html_table(RUN_HEADERS, run_table(summary), verdict_col=2),
        "<h2>Metrics</h2>",
    ]
    rows = metric_table(summary)
    if rows:
        parts += [_html_table(METRIC_HEADERS, rows), f"<p>{html.escape(NOTES)}</p>"]
    else:
        parts.append("<p>No ground truth for these runs: metrics not computed.</p>")
    if figures:
        parts.append("<h2>Figures</h2>")
        for _, caption, png in figures:
            data = base64.b64encode(png).decode("ascii")
            parts.append(
                f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{html.escape(caption)}</figcaption></figure>"
            )
    parts.append(
        '<script type="application/json" id="summary">'
        + html.escape(json.dumps(summary, default=_json_default))
        + "</script></body></html>"
    )
    return "\n".join(parts) + "\n"


def _json_default(x: object) -> object:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


def summary_json(summary: Mapping[str, Any]) -> str:
    """The summary as JSON text (NaN-free: undefined values are null)."""
    return json.dumps(summary, indent=2, default=_json_default, allow_nan=False)


def build_report(
    scores_path: str | Path,
    out_dir: str | Path,
    *,
    truth: Mapping[str, RunTruth] | None = None,
    scenarios: Mapping[str, str] | None = None,
    exclude: Iterable[str] = (),
    figure_source: FigureSource | None = None,
    max_figure_runs: int = 8,
    max_channels: int = 3,
    n_boot: int = 500,
    seed: int = 0,
) -> Report:
    """Read SCORES, summarise against the truth, draw the flagged runs, write DIR/report.*."""
    scores = read_scores(scores_path)
    summary = summarize(scores, truth, scenarios, exclude=exclude, n_boot=n_boot, seed=seed)
    figures = (
        flagged_figures(summary, scores, truth or {}, figure_source, max_figure_runs, max_channels)
        if figure_source is not None
        else []
    )
    return write_report(summary, out_dir, figures)


# --- inputs from the lake and the detector --------------------------------------------------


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


class DetectorFigures:
    """A FigureSource from a fitted `Detector`, the lake of the scored runs and the lake of its
    training runs (default: the lake the detector records it was fitted on, else the same).

    Everything is drawn on the model's time axis: training run r at scales_[r] * t +
    offsets_[r], the scored run at its registered t_model, the model curve from the detector's
    grid curve, and the band as the curve plus the local residual mean +- the square root of the
    per-channel predictive quantile times the local residual sd (the 1-D version of the
    sample threshold; the real test is joint over a joint's channels, eq. 23).
    """

    def __init__(self, detector: Any, lake: Any, *, train_lake: Any = None) -> None:
        from trajcheck.ingest import Lake

        self.detector = detector
        self.lake = lake if isinstance(lake, Lake) else Lake(lake)
        if train_lake is None:
            # The detector records the lake it was fitted on; fall back to the scored lake.
            source = (getattr(detector, "fitted_on_", None) or {}).get("source")
            train_lake = source if source and Path(source).is_dir() else self.lake
        self.train_lake = train_lake if isinstance(train_lake, Lake) else Lake(train_lake)

    def _member(self, channel: str) -> tuple[int, int, int] | None:
        det = self.detector
        if channel not in det.channels_:
            return None
        ci = det.channels_.index(channel)
        cols = det.columns_.cpu().numpy()
        mask = det.mask_.cpu().numpy()
        hits = np.argwhere((cols == ci) & mask)
        if hits.size == 0:
            return None
        return ci, int(hits[0, 0]), int(hits[0, 1])

    def _model(self, ci: int, g: int, i: int) -> tuple[np.ndarray, ...]:
        det = self.detector
        curve = det.curve_
        K = curve.value.shape[0]
        s = curve.s0 + curve.h * np.arange(K)
        mean = float(det.mean_[ci])
        scale = float(det.scale_[ci])
        value = curve.value[:, ci].cpu().numpy()
        stats = det.stats_
        node = np.clip(
            np.round((s - stats.s0) / stats.h).astype(np.int64), 0, stats.mean.shape[0] - 1
        )
        resid = stats.mean[:, g, i].cpu().numpy()[node]
        sd = np.sqrt(stats.cov[:, g, i, i].cpu().numpy()[node])
        n = stats.n_runs[:, g].cpu().numpy()[node]
        q = det.quantile_.cpu().numpy()
        half = np.sqrt(q[np.clip(n, 0, q.shape[0] - 1), 1]) * sd
        half = np.where(np.isfinite(half) & (n >= det.min_runs_), half, np.nan)
        centre = value + resid
        return (
            s,
            mean + scale * value,
            mean + scale * (centre - half),
            mean + scale * (centre + half),
        )

    def panels(self, run_id: str, channels: Sequence[str], flagged: pd.DataFrame) -> list[Panel]:
        """Panels of the channels the detector models; others are skipped."""
        from trajcheck.ingest import IngestError

        det = self.detector
        members = {c: m for c in channels if (m := self._member(c)) is not None}
        if not members:
            return []
        cols = list(members)
        run = self.lake.read_run(run_id, columns=cols)
        f = flagged.sort_values("t", kind="stable")
        offset = float(np.nanmedian(f["t_model"] - f["t"])) if "t_model" in f else 0.0
        t_run = run["t"].to_numpy() + offset
        t_scored = f["t"].to_numpy()

        def flags(g: int) -> np.ndarray:
            # The channel's own joint test where SCORES has it, else the sample's label.
            col = f"{det.groups_[g]}.label"
            lab = f[col if col in f else "label"].astype(str).to_numpy()
            return np.interp(run["t"].to_numpy(), t_scored, (lab == "anomalous") * 1.0) > 0.5

        train = []
        for r, rid in enumerate(det.run_ids_):
            try:
                df = self.train_lake.read_run(rid, columns=cols)
            except IngestError:  # a training run gone from the lake: draw the others
                continue
            train.append((rid, det.scales_[r] * df["t"].to_numpy() + det.offsets_[r], df))
        out = []
        for c, (ci, g, i) in members.items():
            out.append(
                Panel(
                    channel=c,
                    run=(t_run, run[c].to_numpy(dtype=np.float64, na_value=np.nan)),
                    flagged=flags(g),
                    train=[
                        (tm, df[c].to_numpy(dtype=np.float64, na_value=np.nan))
                        for _, tm, df in train
                    ],
                    model=self._model(ci, g, i),
                )
            )
        return out


def report_from_paths(
    scores_path: str | Path,
    out_dir: str | Path,
    *,
    lake: str | Path | None = None,
    model: str | Path | None = None,
    figures: bool = True,
    n_boot: int = 500,
    seed: int = 0,
) -> Report:
    """`trajcheck report`'s whole job: paths in, report files out.

    lake: the lake holding the runs' ground truth (default: the lake SCORES records; none = no
    metrics). model: the detector file, to draw the model band and to leave its training runs
    out of the metrics (default: the model SCORES records, if that file exists).
    """
    scores = read_scores(scores_path)
    base = Path(scores_path)
    lake_path = _recorded(lake, scores.meta.get("lake"), base)
    model_path = _recorded(model, scores.meta.get("model"), base)
    if lake is not None and not Path(lake).is_dir():
        raise ReportError(f"{lake}: no such lake folder")
    if model is not None and not Path(model).is_file():
        raise ReportError(f"{model}: no such model file")
    truth: dict[str, RunTruth] = {}
    scenarios: dict[str, str] = {}
    if lake_path is not None:
        truth, scenarios = truth_from_lake(lake_path)
    detector = None
    exclude: list[str] = []
    nominal: dict[str, float] = {}
    if model_path is not None:
        from trajcheck.eval.detect.estimator import Detector

        detector = Detector.load(model_path, device="cpu")
        exclude = list(detector.run_ids_)
        nominal = nominal_rates(detector)
    summary = summarize(
        scores, truth, scenarios, exclude=exclude, n_boot=n_boot, seed=seed, **nominal
    )
    summary["lake"] = None if lake_path is None else str(lake_path)
    summary["model"] = None if model_path is None else str(model_path)
    source = (
        DetectorFigures(detector, lake_path)
        if figures and detector is not None and lake_path is not None
        else None
    )
    drawn = flagged_figures(summary, scores, truth, source) if source is not None else []
    return write_report(summary, out_dir, drawn)


def nominal_rates(detector: Any) -> dict[str, float]:
    """The detector's stated rates: run false alarms and the per-sample tail probability."""
    return {
        "nominal_run_rate": float(detector.false_alarm_rate),
        "nominal_sample_rate": float(detector.sample_alpha),
    }


def _recorded(given: str | Path | None, recorded: object, base: Path) -> Path | None:
    """The path given, else the one SCORES recorded if it still exists (relative to SCORES's
    parent when it is relative and not found from here)."""
    if given is not None:
        return Path(given)
    if not isinstance(recorded, str) or not recorded:
        return None
    for p in (Path(recorded), base.parent / recorded):
        if p.exists():
            return p
    return None
