"""`trajcheck report`: what engineers read."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Annotated

import typer

from trajcheck.eval.cli.support import (
    EXIT_FLAGGED,
    FailOn,
    FailOnOption,
    FiguresOption,
    echo_failing,
    user_errors,
)

__all__ = ["EXIT_FLAGGED", "FailOn", "flagged", "register", "report"]


def flagged(verdicts: Iterable[str], fail_on: FailOn | None) -> bool:
    """Whether `--fail-on fail_on` fails on runs with these verdicts (never without it).

    `anomalous` fails on an anomalous run; `unknown` on an anomalous or unknown one.
    """
    return fail_on is not None and not set(fail_on.verdicts()).isdisjoint(verdicts)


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
    fail_on: FailOnOption = None,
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

    Writes `out`/report.md and `out`/report.html, prints the summary (table or JSON) and,
    when `flagged(...)`, names the failing runs on stderr and raises
    `typer.Exit(EXIT_FLAGGED)`. A missing SCORES folder, lake or model file raises
    `ReportError` (an `EvalError`; `trajcheck` prints `Error: ...`).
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
    if fail_on is not None and flagged((r["verdict"] for r in result.summary["runs"]), fail_on):
        from trajcheck.eval.experiment.job import failing_runs

        rows = result.summary["runs"]
        names = {r["run_id"]: r.get("name") or r["run_id"] for r in rows}
        echo_failing(failing_runs(rows, fail_on.verdicts(), names), fail_on.verdicts())
        raise typer.Exit(EXIT_FLAGGED)


def register(app: typer.Typer) -> None:
    """Add the `report` command to `app`."""
    app.command("report")(user_errors(report))
