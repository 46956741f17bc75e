"""Reports: SCORES and the ground truth -> metrics, a summary, the terminal, Markdown and HTML,
figures.

    scores.py            reading a SCORES folder for a report (Scores, read_scores)
    truth.py             ground truth per run from the lake (truth_from_lake, RunTruth)
    metrics.py           detection metrics as pure functions, `evaluate` for the report
    summary.py           the summary dict (summarize), its JSON and its tables
    detector_figures.py  a run's figure (run_figure), which flagged runs to draw, the detector's
                         curves for them
    figures.py           drawing one run's figure: score panel and channel panels (PNG bytes)
    pages.py             the summary as the terminal table, report.md and report.html text
    render.py            the report folder: write_report, build_report, report_from_paths
    plot.py              `trajcheck plot`: the figure of any one run (plot_run)
    mcap_export.py       `trajcheck export --mcap`: scores and flagged intervals for Foxglove
    browser.py           report.html rendered by a headless Chromium (screenshot)
    values.py            loose numbers as finite floats or None

Every name `trajcheck.eval.report` had when it was one module is importable from here.
"""

from __future__ import annotations

from trajcheck.eval.report.detector_figures import (
    FALL_CHANNELS,
    DetectorFigures,
    FigureSource,
    flagged_figures,
    run_figure,
)
from trajcheck.eval.report.figures import (
    Panel,
    RunFigure,
    ScorePanel,
    channel_unit,
    flagged_spans,
    render_panels,
    render_run_figure,
)
from trajcheck.eval.report.metrics import (
    Interval,
    RankedSamples,
    RunTruth,
    average_precision,
    bootstrap_runs,
    evaluate,
    event_recall,
    in_intervals,
    precision_recall_f1,
    precision_recall_f1_counts,
    roc_auc,
    summary_quantiles,
    top_k_accuracy,
)
from trajcheck.eval.report.pages import (
    NOTES,
    html_page,
    markdown_page,
    markdown_table,
    print_summary,
)
from trajcheck.eval.report.render import (
    Report,
    ReportError,
    build_report,
    report_from_paths,
    write_report,
)
from trajcheck.eval.report.scores import RUN_COLUMNS, SAMPLE_COLUMNS, VERDICTS, Scores, read_scores
from trajcheck.eval.report.summary import (
    METRIC_HEADERS,
    METRIC_ROWS,
    REPORT_SCHEMA,
    RUN_HEADERS,
    metric_table,
    nominal_rates,
    run_table,
    summarize,
    summary_json,
)
from trajcheck.eval.report.truth import truth_from_lake, truth_from_runs_table

__all__ = [
    "FALL_CHANNELS",
    "METRIC_HEADERS",
    "METRIC_ROWS",
    "NOTES",
    "REPORT_SCHEMA",
    "RUN_COLUMNS",
    "RUN_HEADERS",
    "SAMPLE_COLUMNS",
    "VERDICTS",
    "DetectorFigures",
    "FigureSource",
    "Interval",
    "Panel",
    "RankedSamples",
    "Report",
    "ReportError",
    "RunFigure",
    "RunTruth",
    "ScorePanel",
    "Scores",
    "average_precision",
    "bootstrap_runs",
    "build_report",
    "channel_unit",
    "evaluate",
    "event_recall",
    "flagged_figures",
    "flagged_spans",
    "html_page",
    "in_intervals",
    "markdown_page",
    "markdown_table",
    "metric_table",
    "nominal_rates",
    "precision_recall_f1",
    "precision_recall_f1_counts",
    "print_summary",
    "read_scores",
    "render_panels",
    "render_run_figure",
    "report_from_paths",
    "roc_auc",
    "run_figure",
    "run_table",
    "summarize",
    "summary_json",
    "summary_quantiles",
    "top_k_accuracy",
    "truth_from_lake",
    "truth_from_runs_table",
    "write_report",
]
