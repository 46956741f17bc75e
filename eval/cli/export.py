"""`trajcheck export`: scores back into the user's tools (an MCAP file for Foxglove)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from trajcheck.eval.cli.support import user_errors

__all__ = ["export", "register"]


def export(
    scores: Annotated[Path, typer.Argument(help="SCORES folder written by `trajcheck score`.")],
    mcap: Annotated[
        Path,
        typer.Option(
            "--mcap", help="Write the scores and flagged intervals as this ROS2 MCAP file."
        ),
    ],
    run: Annotated[
        list[str] | None,
        typer.Option("--run", help="Only this run (id or source file name); repeatable."),
    ] = None,
    lake: Annotated[
        Path | None,
        typer.Option("--lake", help="Lake of the runs' clocks (default: the one SCORES records)."),
    ] = None,
) -> None:
    """Write each run's scores and flagged intervals as an MCAP file (Foxglove).

    Open it in Foxglove beside the original log: its messages are on the log's own clock.
    \f

    A thin layer over `trajcheck.eval.report.mcap_export.export_mcap`; an unknown run raises
    `ReportError` (`trajcheck` prints one `Error: ...` line, exit status 1).
    """
    from trajcheck.eval.report.mcap_export import export_mcap

    result = export_mcap(scores, mcap, runs=run or None, lake=lake)
    typer.echo(
        f"exported {len(result.run_ids)} run(s), {result.intervals} flagged interval(s), "
        f"{result.messages} messages; wrote {result.path}"
    )


def register(app: typer.Typer) -> None:
    """Add the `export` command to `app`."""
    app.command("export")(user_errors(export))
