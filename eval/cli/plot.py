"""`trajcheck plot`: the figure of one scored run (any run, normal ones included)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from trajcheck.eval.cli.support import user_errors

__all__ = ["plot", "register"]


def plot(
    scores: Annotated[Path, typer.Argument(help="SCORES folder written by `trajcheck score`.")],
    run: Annotated[str, typer.Argument(help="The run: its id, or its source file's name.")],
    channels: Annotated[
        list[str] | None,
        typer.Option(
            "--channels",
            "-c",
            help="Channels to draw (repeat, or comma-separated; default: the run's top "
            "channels, or the joint that scored highest).",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="FILE.png or FILE.html (default: RUN_ID.png here)."),
    ] = None,
    lake: Annotated[
        Path | None,
        typer.Option("--lake", help="Lake of the run (default: the one SCORES records)."),
    ] = None,
    model: Annotated[
        Path | None,
        typer.Option("--model", help="Detector file (default: the one SCORES records)."),
    ] = None,
) -> None:
    """Draw one run's figure (any run, normal ones included), as PNG or HTML.

    The run's score over time against the threshold, then its channels with the training
    runs, the model and its band; the flagged spans shaded.
    \f

    A thin layer over `trajcheck.eval.report.plot.plot_run`; an unknown run or channel raises
    `ReportError` (`trajcheck` prints one `Error: ...` line, exit status 1).
    """
    from trajcheck.eval.report.plot import plot_run

    names = [c.strip() for item in channels or [] for c in item.split(",") if c.strip()]
    result = plot_run(scores, run, channels=names or None, out=out, lake=lake, model=model)
    drawn = ", ".join(result.channels) or "the score only"
    typer.echo(f"{result.name}: wrote {result.path} ({drawn})")


def register(app: typer.Typer) -> None:
    """Add the `plot` command to `app`."""
    app.command("plot")(user_errors(plot))
