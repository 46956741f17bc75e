"""The `trajcheck` command: a thin typer layer over the stages' Python APIs.

Each command group lives in its own module (`simulate`, `ingest`, `detect`, `calibrate`, `report`,
`run`, `info`, `compare`, `demo`, `robots`); each command is a plain function there (`detect.fit`,
`ingest.ingest`, ...) that parses options, calls the API and prints, and can be called and tested
without typer. Each module's `register(app)` adds its commands to `app`, wrapped in
`support.user_errors`: library errors become one `Error: ...` line and exit status 1, never a
traceback. Importing this package loads no stage (no torch): `trajcheck --help` starts fast.
Global options: `--version`, and `--verbose` (third-party warnings and log records, which stay
off stderr by default).
"""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from trajcheck.eval.cli import (
    calibrate,
    compare,
    demo,
    detect,
    export,
    info,
    ingest,
    plot,
    report,
    robots,
    run,
    simulate,
)
from trajcheck.eval.cli.support import EXIT_NOT_AVAILABLE, not_available, quiet, user_errors

__all__ = ["EXIT_NOT_AVAILABLE", "app", "main", "not_available", "user_errors"]

app = typer.Typer(
    name="trajcheck",
    help="Find faults in humanoid robots from their joint trajectories.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from trajcheck.core.version import tool_version

        typer.echo(f"trajcheck {tool_version()}")
        raise typer.Exit()


@app.callback()
def options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version."
        ),
    ] = False,
    verbose: Annotated[
        bool,
        typer.Option(
            "--verbose", "-v", help="Show third-party warnings and log messages (quiet by default)."
        ),
    ] = False,
) -> None:
    """Find faults in humanoid robots from their joint trajectories."""
    quiet(verbose)


for _module in (
    simulate,
    ingest,
    detect,
    calibrate,
    report,
    plot,
    export,
    run,
    info,
    compare,
    demo,
    robots,
):
    _module.register(app)


def main() -> None:
    """Console entry point (`trajcheck`)."""
    sys.exit(app())
