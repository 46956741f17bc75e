"""The `trajcheck` command: a thin typer layer over the stages' Python APIs.

Each command group lives in its own module (`simulate`, `ingest`, `detect`, `report`,
`compare`, `demo`); each command is a plain function there (`detect.fit`, `ingest.ingest`, ...)
that parses options, calls the API and prints, and can be called and tested without typer.
Each module's `register(app)` adds its commands to `app`, wrapped in `support.user_errors`:
library errors become one `Error: ...` line and exit status 1, never a traceback.
Importing this package loads no stage (no torch): `trajcheck --help` starts fast.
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
