"""`trajcheck report`: what engineers read."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from trajcheck.eval.cli.support import user_errors

#: Exit status of `--fail-on` when a run matches (1 is for errors, 2 for unbuilt commands).
EXIT_FLAGGED = 3


class FailOn(str, Enum):
    """Which verdicts make `--fail-on` exit non-zero."""

    anomalous = "anomalous"
    unknown = "unknown"  # anomalous or unknown: nothing the detector could not vouch for


def register(app: typer.Typer) -> None:
    """Add the `report` command to `app`."""

    @app.command("report")
    @user_errors
    def report(
        scores: Path = typer.Argument(..., help="SCORES folder written by `trajcheck score`."),
        out: Path = typer.Option(..., "--out", "-o", help="Folder for report.md and report.html."),
        lake: Path | None = typer.Option(
            None,
            "--lake",
            help="Lake with the runs' ground truth (default: the one SCORES records).",
        ),
        model: Path | None = typer.Option(
            None,
            "--model",
            help="Detector file: draws the model band, leaves its training runs out of the "
            "metrics (default: the one SCORES records).",
        ),
        fail_on: FailOn | None = typer.Option(
            None,
            "--fail-on",
            help=f"Exit with status {EXIT_FLAGGED} when any run is anomalous (or, with "
            "'unknown', anomalous or unknown): for nightly jobs.",
        ),
        as_json: bool = typer.Option(
            False, "--json", help="Print the summary as JSON instead of the table."
        ),
        figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the figures."),
        bootstrap: int = typer.Option(
            500, "--bootstrap", min=0, help="Bootstrap replicates over runs for the intervals."
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap."),
    ) -> None:
        """Summarise scores as a terminal table, Markdown and a self-contained HTML page.

        Where the lake has ground truth, adds the metrics with bootstrap intervals over runs.
        """
        from trajcheck.eval.report.render import print_summary, report_from_paths, summary_json

        result = report_from_paths(
            scores, out, lake=lake, model=model, figures=figures, n_boot=bootstrap, seed=seed
        )
        if as_json:
            typer.echo(summary_json(result.summary))
        else:
            print_summary(result.summary)
            typer.echo(f"Report: {result.html} and {result.markdown}")
        verdicts = {r["verdict"] for r in result.summary["runs"]}
        bad = {"anomalous"} if fail_on is FailOn.anomalous else {"anomalous", "unknown"}
        if fail_on is not None and verdicts & bad:
            raise typer.Exit(EXIT_FLAGGED)
