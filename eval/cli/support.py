"""What every `trajcheck` subcommand module shares: error handling, exit codes, progress bars.

The one place where a library error becomes one `Error: ...` line and exit status 1
(`user_errors`): the command functions themselves raise the stages' errors, so that Python
callers and tests see the error, and `trajcheck` wraps each command when it registers it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer

if TYPE_CHECKING:
    from rich.progress import Progress

__all__ = [
    "EXIT_NOT_AVAILABLE",
    "USER_ERRORS",
    "FiguresOption",
    "SimulationJobsOption",
    "not_available",
    "progress_bar",
    "user_error_types",
    "user_errors",
]

#: Errors a user can act on: `user_error_types()`, built on first access (module `__getattr__`).
USER_ERRORS: tuple[type[Exception], ...]

#: Exit status for a subcommand that is planned but not built yet.
EXIT_NOT_AVAILABLE = 2

F = TypeVar("F", bound=Callable[..., Any])

#: `--figures/--no-figures` (`report`, `demo`).
FiguresOption = Annotated[bool, typer.Option("--figures/--no-figures", help="Draw the figures.")]

#: `--jobs/-j`, processes that simulate runs (`compare`, `demo`); each command sets its default.
SimulationJobsOption = Annotated[
    int, typer.Option("--jobs", "-j", min=1, help="Simulation processes.")
]


def user_error_types() -> tuple[type[Exception], ...]:
    """The errors a user can act on (`USER_ERRORS`); anything else is a bug and keeps its traceback.

    The base error of each package: core, simulate, ingest, model, eval. Imported on first
    use, so that `trajcheck --help` does not load torch through the packages' `__init__`.
    """
    from trajcheck.core.errors import CoreError
    from trajcheck.eval.errors import EvalError
    from trajcheck.ingest.errors import IngestError
    from trajcheck.model.errors import ModelError
    from trajcheck.simulate.errors import SimulateError

    return (CoreError, SimulateError, IngestError, ModelError, EvalError)


def __getattr__(name: str) -> Any:
    """`USER_ERRORS`, the tuple `user_error_types()` returns, built on first access (PEP 562)."""
    if name == "USER_ERRORS":
        return user_error_types()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def user_errors(func: F) -> F:
    """Turn the stages' user-facing errors into `Error: ...` on stderr and exit status 1."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except Exception as err:
            if not isinstance(err, user_error_types()):
                raise
            typer.echo(f"Error: {err}", err=True)
            raise typer.Exit(1) from err

    return wrapper  # type: ignore[return-value]


def not_available(name: str) -> None:
    """Say that subcommand `name` is planned but not built, and exit with status 2."""
    typer.echo(f"trajcheck {name}: not available yet", err=True)
    raise typer.Exit(EXIT_NOT_AVAILABLE)


def progress_bar(**options: Any) -> Progress:
    """The commands' progress bar: description, bar, done / total, time elapsed.

    `options` go to `rich.progress.Progress` (`console=`, `transient=`).
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        **options,
    )
