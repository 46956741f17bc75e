"""`trajcheck run JOB.toml`: the nightly job in one command (`trajcheck.eval.experiment.job`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from trajcheck.eval.cli.support import EXIT_FLAGGED, echo_failing, progress_bar, user_errors

__all__ = ["register", "run"]


def run(
    job: Annotated[
        str,
        typer.Argument(help="Job file (TOML), or the name of a shipped one (e.g. nightly)."),
    ],
    work: Annotated[
        Path | None,
        typer.Option(
            "--work", "-w", help="Folder the job's relative paths start from (default: here)."
        ),
    ] = None,
    as_json: Annotated[
        bool,
        typer.Option("--json", help="Print one JSON summary instead of a line per stage."),
    ] = False,
) -> None:
    """Run a nightly job file: ingest, fit if needed, score new runs, report, exit status.

    Ingests the new files, fits the model when its training runs changed, scores the runs not
    yet scored, writes the report; exit status 3 when a run fails the job's policy (fail_on).
    Prints one line per stage (ingest, model, score, report); runs failing the policy and
    sources that failed to ingest are named on stderr. Exit status: 0; 3 when the policy
    fails; 1 on an error or a source that failed to ingest.
    \f

    Raises `typer.Exit` with the job's status when it is not 0; a bad job file raises
    `JobError` and the stages their own errors (`EvalError`, `IngestError`), which `trajcheck`
    turns into `Error: ...` and exit status 1.
    """
    from rich.console import Console

    from trajcheck.core.jsonio import to_json
    from trajcheck.eval.experiment.job import load_job, run_job

    spec = load_job(job, work=work)
    with progress_bar(console=Console(stderr=True), transient=True) as bar:
        result = run_job(
            spec, progress=bar, on_stage=None if as_json else lambda s: typer.echo(s.line)
        )
    for line in result.errors:
        typer.echo(f"Error: {line}", err=True)
    if result.failing:
        echo_failing(result.failing, spec.fail_on)
    if as_json:
        typer.echo(to_json(result.as_dict(), indent=2, allow_nan=False))
    elif result.exit_status == 0:
        typer.echo("status  ok")
    else:
        why = "policy failed" if result.exit_status == EXIT_FLAGGED else "errors"
        typer.echo(f"status  {why} (exit {result.exit_status})")
    if result.exit_status:
        raise typer.Exit(result.exit_status)


def register(app: typer.Typer) -> None:
    """Add the `run` command to `app`."""
    app.command("run")(user_errors(run))
