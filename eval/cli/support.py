"""What every `trajcheck` subcommand module shares: error handling and the exit codes."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import typer

from trajcheck.core.errors import CoreError
from trajcheck.eval.errors import EvalError
from trajcheck.ingest.errors import IngestError
from trajcheck.model.errors import ModelError
from trajcheck.simulate.errors import SimulateError

__all__ = ["EXIT_NOT_AVAILABLE", "USER_ERRORS", "not_available", "user_errors"]

#: Errors a user can act on; anything else is a bug and keeps its traceback.
USER_ERRORS = (CoreError, SimulateError, IngestError, ModelError, EvalError)

#: Exit status for a subcommand that is planned but not built yet.
EXIT_NOT_AVAILABLE = 2

F = TypeVar("F", bound=Callable[..., Any])


def user_errors(func: F) -> F:
    """Turn the stages' user-facing errors into `Error: ...` and exit status 1."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except USER_ERRORS as err:
            typer.echo(f"Error: {err}", err=True)
            raise typer.Exit(1) from err

    return wrapper  # type: ignore[return-value]


def not_available(name: str) -> None:
    """Say that subcommand `name` is planned but not built, and exit with status 2."""
    typer.echo(f"trajcheck {name}: not available yet", err=True)
    raise typer.Exit(EXIT_NOT_AVAILABLE)
