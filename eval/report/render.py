"""`trajcheck report`: SCORES (+ the lake's ground truth) -> report.md, report.html and the
figures beside them, in one folder.

`write_report` writes the pages (`pages.py`) of a summary (`summary.py`); `build_report` and
`report_from_paths` do the whole job from SCORES (and the lake and model file). The names other
modules import from here (`read_scores`, `summarize`, `print_summary`, ...) stay importable.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trajcheck.core.files import write_bytes_atomic, write_text_atomic
from trajcheck.eval.errors import ReportError
from trajcheck.eval.report.about import about, model_summary
from trajcheck.eval.report.detector_figures import DetectorFigures, FigureSource, flagged_figures
from trajcheck.eval.report.metrics import RunTruth
from trajcheck.eval.report.pages import html_page, markdown_page, print_summary
from trajcheck.eval.report.scores import Scores, read_scores
from trajcheck.eval.report.summary import nominal_rates, summarize, summary_json
from trajcheck.eval.report.truth import truth_from_lake

__all__ = [
    "DetectorFigures",
    "Report",
    "ReportError",
    "Scores",
    "build_report",
    "flagged_figures",
    "nominal_rates",
    "print_summary",
    "read_scores",
    "read_with_inputs",
    "recorded_path",
    "report_from_paths",
    "run_label",
    "run_names",
    "summarize",
    "summary_json",
    "truth_from_lake",
    "write_report",
]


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
    write_text_atomic(md, markdown_page(summary, figures))  # never a half-written report
    write_text_atomic(page, html_page(summary, figures))
    return Report(summary=dict(summary), markdown=md, html=page, figures=paths)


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
    date: dt.date | str | None = None,
) -> Report:
    """`trajcheck report`'s whole job: paths in, report files out.

    lake: the lake holding the runs' ground truth and source files (default: the lake SCORES
    records; none = no metrics, runs named by id). model: the detector file, to draw the model
    band, to leave its training runs out of the metrics and to summarise it at the top
    (default: the model SCORES records, if that file exists). date: the report's date (default
    today; tests pin it).
    """
    scores, lake_path, model_path = read_with_inputs(scores_path, lake, model)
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
        scores,
        truth,
        scenarios,
        exclude=exclude,
        names=run_names(lake_path),
        n_boot=n_boot,
        seed=seed,
        **nominal,
    )
    summary["lake"] = None if lake_path is None else str(lake_path)
    summary["model"] = None if model_path is None else str(model_path)
    summary["about"] = about(
        None if detector is None else model_summary(detector, model_path), date
    )
    source = (
        DetectorFigures(detector, lake_path)
        if figures and detector is not None and lake_path is not None
        else None
    )
    drawn = flagged_figures(summary, scores, truth, source) if source is not None else []
    return write_report(summary, out_dir, drawn)


def run_label(source_path: object, run_key: object = None) -> str:
    """How a report names a run: its source file's name, and the run key of a multi-run file
    ("fleet.parquet [walk_3]"); "" when the source is unknown."""
    name = Path(str(source_path)).name if isinstance(source_path, str) and source_path else ""
    if name and isinstance(run_key, str) and run_key:
        return f"{name} [{run_key}]"
    return name


def run_names(lake: str | Path | None) -> dict[str, str]:
    """run_id -> `run_label` of every run in the lake at `lake` ({} when there is no lake)."""
    if lake is None or not Path(lake).is_dir():
        return {}
    from trajcheck.ingest import Lake

    runs = Lake(lake).runs()
    keys = runs["run_key"] if "run_key" in runs else [None] * len(runs)
    names = {
        str(rid): run_label(src, key)
        for rid, src, key in zip(runs["run_id"], runs["source_path"], keys, strict=True)
    }
    return {rid: name for rid, name in names.items() if name}


def read_with_inputs(
    scores_path: str | Path, lake: str | Path | None, model: str | Path | None
) -> tuple[Scores, Path | None, Path | None]:
    """SCORES read, and the lake and model to use with it: those given (ReportError where they
    do not exist), else those SCORES/meta.json records where they still exist, else None."""
    scores = read_scores(scores_path)
    base = Path(scores_path)
    if lake is not None and not Path(lake).is_dir():
        raise ReportError(f"{lake}: no such lake folder")
    if model is not None and not Path(model).is_file():
        raise ReportError(f"{model}: no such model file")
    lake_path = recorded_path(lake, scores.meta.get("lake"), base)
    return scores, lake_path, recorded_path(model, scores.meta.get("model"), base)


def recorded_path(given: str | Path | None, recorded: object, base: Path) -> Path | None:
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
