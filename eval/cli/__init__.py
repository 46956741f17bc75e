"""The `trajcheck` command: a thin typer layer over the stages' Python APIs.

Each command group lives in its own module (`simulate`, `ingest`, `detect`, `report`,
`compare`, `demo`) and only parses options, calls the API and prints.
Library errors become one `Error: ...` line and a non-zero exit, never a traceback
(`support`).
"""

from __future__ import annotations

import sys

import typer

from trajcheck.eval.cli import compare, demo, detect, ingest, report, simulate
from trajcheck.eval.cli.support import EXIT_NOT_AVAILABLE, not_available, user_errors

__all__ = ["EXIT_NOT_AVAILABLE", "app", "main", "not_available", "user_errors"]

app = typer.Typer(
    name="trajcheck",
    help="Find faults in humanoid robots from their joint trajectories.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for _module in (simulate, ingest, detect, report, compare, demo):
    _module.register(app)


def main() -> None:
    """Console entry point (`trajcheck`)."""
    sys.exit(app())
