"""`trajcheck report`: SCORES (+ the lake's ground truth) -> a summary, a terminal table,
`report.md` and a self-contained `report.html`.

The summary is one JSON-ready dict (`trajcheck.eval.report.summary.summarize`); the terminal
table, the Markdown and the HTML here are renderings of it, so `--json` and the files never
disagree. The names that moved to the sibling modules (scores, truth, summary,
detector_figures) stay importable from here.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trajcheck.core.files import write_bytes_atomic, write_text_atomic
from trajcheck.core.jsonio import to_json
from trajcheck.eval.errors import ReportError
from trajcheck.eval.report.detector_figures import DetectorFigures, FigureSource, flagged_figures
from trajcheck.eval.report.metrics import RunTruth
from trajcheck.eval.report.scores import Scores, read_scores
from trajcheck.eval.report.summary import (
    METRIC_HEADERS,
    REPORT_SCHEMA,
    RUN_HEADERS,
    metric_table,
    nominal_rates,
    run_table,
    summarize,
    summary_json,
)
from trajcheck.eval.report.truth import truth_from_lake, truth_from_runs_table

if TYPE_CHECKING:
    from rich.console import Console

__all__ = [
    "NOTES",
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


@dataclass
class Report:
    """What `build_report` wrote: the summary and the two files."""

    summary: dict[str, Any]
    markdown: Path
    html: Path
    figures: list[Path]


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
        paths.append(write_bytes_atomic(fig_dir / name, png))
    md = out / "report.md"
    page = out / "report.html"
    write_text_atomic(md, _markdown(summary, figures))  # never a half-written report
    write_text_atomic(page, _html(summary, figures))
    return Report(summary=dict(summary), markdown=md, html=page, figures=paths)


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
        + html.escape(to_json(summary))
        + "</script></body></html>"
    )
    return "\n".join(parts) + "\n"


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
