"""`trajcheck report`: what engineers read."""

from __future__ import annotations

from collections.abc import Iterable
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from trajcheck.eval.cli.support import FiguresOption, user_errors

__all__ = ["EXIT_FLAGGED", "FailOn", "flagged", "register", "report"]

#: Exit status of `--fail-on` when a run matches (1 is for errors, 2 for unbuilt commands).
EXIT_FLAGGED = 3


class FailOn(str, Enum):
    """Which verdicts make `--fail-on` exit non-zero."""

    anomalous = "anomalous"
    unknown = "unknown"  # anomalous or unknown: nothing the detector could not vouch for


def flagged(verdicts: Iterable[str], fail_on: FailOn | None) -> bool:
    """Whether `--fail-on fail_on` fails on runs with these verdicts (never without it).

    `anomalous` fails on an anomalous run; `unknown` on an anomalous or unknown one.
    """
    if fail_on is None:
        return False
    bad = {"anomalous"} if fail_on is FailOn.anomalous else {"anomalous", "unknown"}
    return not bad.isdisjoint(verdicts)


def report(
    scores: Annotated[Path, typer.Argument(help="SCORES folder written by `trajcheck score`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for report.md and report.html.")],
    lake: Annotated[
        Path | None,
        typer.Option(
            "--lake",
            help="Lake with the runs' ground truth (default: the one SCORES records).",
        ),
    ] = None,
    model: Annotated[
        Path | None,
        typer.Option(
            "--model",
            help="Detector file: draws the model band, leaves its training runs out of the "
            "metrics (default: the one SCORES records).",
        ),
    ] = None,
    fail_on: Annotated[
        FailOn | None,
        typer.Option(
            "--fail-on",
            help=f"Exit with status {EXIT_FLAGGED} when any run is anomalous (or, with "
            "'unknown', anomalous or unknown): for nightly jobs.",
        ),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the summary as JSON instead of the table.")
    ] = False,
    figures: FiguresOption = True,
    bootstrap: Annotated[
        int,
        typer.Option(
            "--bootstrap", min=0, help="Bootstrap replicates over runs for the intervals."
        ),
    ] = 500,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the bootstrap.")] = 0,
) -> None:
    """Summarise scores as a terminal table, Markdown and a self-contained HTML page.

    Where the lake has ground truth, adds the metrics with bootstrap intervals over runs.
    \f

    Writes `out`/report.md and `out`/report.html, prints the summary (table or JSON) and
    raises `typer.Exit(EXIT_FLAGGED)` when `flagged(...)`. A missing SCORES folder, lake or
    model file raises `ReportError` (an `EvalError`; `trajcheck` prints `Error: ...`).
    """
    from trajcheck.eval.report import print_summary, report_from_paths, summary_json

    result = report_from_paths(
        scores, out, lake=lake, model=model, figures=figures, n_boot=bootstrap, seed=seed
    )
    if as_json:
        typer.echo(summary_json(result.summary))
    else:
        print_summary(result.summary)
        typer.echo(f"Report: {result.html} and {result.markdown}")
    if flagged((r["verdict"] for r in result.summary["runs"]), fail_on):
        raise typer.Exit(EXIT_FLAGGED)


def register(app: typer.Typer) -> None:
    """Add the `report` command to `app`."""
    app.command("report")(user_errors(report))
