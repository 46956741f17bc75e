"""`trajcheck plot`: the figure of any one scored run, normal ones included, as PNG or HTML.

`plot_run` finds the run in SCORES (by run id or by its source file's name), picks the channels
(those asked for, else the run's top channels, else the joint whose test scored highest) and
draws the same figure the report draws for flagged runs (`detector_figures.run_figure`): the
score over time against the threshold, then the channels with the training runs, the model and
its band. Without the model and the lake, the figure is the score panel alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trajcheck.core.files import write_bytes_atomic, write_text_atomic
from trajcheck.eval.errors import ReportError
from trajcheck.eval.report.detector_figures import (
    DetectorFigures,
    figure_channels,
    figure_name,
    run_figure,
    run_offsets,
)
from trajcheck.eval.report.figures import render_run_figure
from trajcheck.eval.report.pages import figure_page
from trajcheck.eval.report.render import read_with_inputs, run_names
from trajcheck.eval.report.summary import summarize, times_threshold
from trajcheck.eval.report.truth import truth_from_lake

__all__ = ["FORMATS", "Plot", "find_run", "plot_run"]

#: Output formats by file suffix.
FORMATS = (".png", ".html")


@dataclass(frozen=True)
class Plot:
    """What `plot_run` wrote: the file, the run, the channels drawn (none: the score alone)."""

    path: Path
    run_id: str
    name: str
    channels: list[str]


def _listing(items: Sequence[str], limit: int = 6) -> str:
    head = ", ".join(items[:limit])
    return head + (f", ... ({len(items) - limit} more)" if len(items) > limit else "")


def find_run(rows: Sequence[Mapping[str, Any]], run: str, where: object) -> Mapping[str, Any]:
    """The summary row of `run`: a run id, a run's name ("walk_3.parquet [key]") or its source
    file's name. ReportError naming `where` (the SCORES folder) and some of its runs otherwise,
    or when the name fits several runs."""
    exact = [r for r in rows if run in (r["run_id"], r.get("name"))]
    hits = exact or [r for r in rows if str(r.get("name", "")).split(" [")[0] == run]
    if len(hits) == 1:
        return hits[0]
    if hits:
        ids = [r["run_id"] for r in hits]
        raise ReportError(f"{where}: {run!r} names {len(hits)} runs ({_listing(ids)}); give its id")
    names = [str(r.get("name") or r["run_id"]) for r in rows]
    raise ReportError(f"{where}: no run {run!r} (it has {len(rows)}: {_listing(names)})")


def plot_run(
    scores_path: str | Path,
    run: str,
    *,
    channels: Sequence[str] | None = None,
    out: str | Path | None = None,
    lake: str | Path | None = None,
    model: str | Path | None = None,
) -> Plot:
    """Draw run `run` of SCORES into `out` (.png or .html; default `<run id>.png` here).

    lake / model: as for `report_from_paths` (default: those SCORES records). channels: the
    model's channel names to draw (default: `figure_channels`). Raises ReportError for an
    unknown run or channel, an output suffix other than FORMATS, or channels asked for without
    a model and a lake to draw them from.
    """
    if out is not None and Path(out).suffix.lower() not in FORMATS:
        raise ReportError(f"{out}: the figure is written as {' or '.join(FORMATS)}")
    scores, lake_path, model_path = read_with_inputs(scores_path, lake, model)
    truth, scenarios = truth_from_lake(lake_path) if lake_path is not None else ({}, {})
    source = _source(model_path, lake_path)
    training = source.detector.run_ids_ if source is not None else ()
    summary = summarize(scores, None, scenarios, exclude=training, names=run_names(lake_path))
    row = find_run(summary["runs"], run, scores_path)
    path = Path(out) if out is not None else Path(figure_name(row["run_id"]))
    samples = scores.samples[scores.samples["run_id"] == row["run_id"]]
    if channels:
        _check_channels(channels, source, model_path)
        drawn = list(dict.fromkeys(channels))
    else:
        drawn = figure_channels(row, samples, truth.get(row["run_id"])) if source else []
    offset = run_offsets(scores.runs).get(row["run_id"])
    figure = run_figure(row, samples, source, drawn, offset)
    png = render_run_figure(figure)
    if path.suffix.lower() == ".html":
        caption = _caption(row, [p.channel for p in figure.panels])
        write_text_atomic(path, figure_page(figure.title, caption, png))
    else:
        write_bytes_atomic(path, png)
    name = str(row.get("name") or row["run_id"])
    return Plot(path, row["run_id"], name, [p.channel for p in figure.panels])


def _source(model_path: Path | None, lake_path: Path | None) -> DetectorFigures | None:
    if model_path is None or lake_path is None:
        return None
    from trajcheck.eval.detect.estimator import Detector

    return DetectorFigures(Detector.load(model_path, device="cpu"), lake_path)


def _check_channels(
    channels: Sequence[str], source: DetectorFigures | None, model_path: Path | None
) -> None:
    """ReportError unless every channel is one the model draws."""
    if source is None:
        raise ReportError(
            "--channels needs the model and the lake (give --model and --lake, or score with "
            "`trajcheck score`, which records them in SCORES/meta.json)"
        )
    known = source.channels
    unknown = [c for c in channels if c not in known]
    if unknown:
        raise ReportError(
            f"{model_path}: no channel {unknown[0]!r} in the model (it has {len(known)}: "
            f"{_listing(known)})"
        )


def _caption(row: Mapping[str, Any], channels: Sequence[str]) -> str:
    name = row.get("name") or row["run_id"]
    what = f"then {', '.join(channels)}" if channels else "(no channel panels: no model or lake)"
    return (
        f"Run {name} ({row['run_id']}), {row.get('scenario', '?')}: {row['verdict']}, run "
        f"statistic {times_threshold(row.get('statistic'), row.get('threshold'))} its "
        f"threshold. Top: its score over time against the threshold (dashed), {what}: training "
        "runs in blue, the model in black with its band in grey, this run in red; shaded: the "
        "spans its samples were flagged."
    )
