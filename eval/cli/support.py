"""What every `trajcheck` subcommand module shares: error handling, exit codes, progress bars,
the exit policy (`--fail-on`) and the quiet default.

The one place where a library error becomes one `Error: ...` line and exit status 1
(`user_errors`): the command functions themselves raise the stages' errors, so that Python
callers and tests see the error, and `trajcheck` wraps each command when it registers it.
Third-party warnings stay off stderr unless `trajcheck --verbose` (`quiet`).
"""

from __future__ import annotations

import enum
import functools
import logging
import warnings
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer

if TYPE_CHECKING:
    from rich.progress import Progress

__all__ = [
    "EXIT_FLAGGED",
    "EXIT_NOT_AVAILABLE",
    "USER_ERRORS",
    "FailOn",
    "FailOnOption",
    "FiguresOption",
    "SimulationJobsOption",
    "echo_failing",
    "not_available",
    "progress_bar",
    "quiet",
    "user_error_types",
    "user_errors",
]

#: Errors a user can act on: `user_error_types()`, built on first access (module `__getattr__`).
USER_ERRORS: tuple[type[Exception], ...]

#: Exit status for a subcommand that is planned but not built yet.
EXIT_NOT_AVAILABLE = 2

#: Exit status when `--fail-on` (or a job's `fail_on`) matches a run (1 is for errors).
EXIT_FLAGGED = 3

F = TypeVar("F", bound=Callable[..., Any])

#: `--figures/--no-figures` (`report`, `demo`).
FiguresOption = Annotated[bool, typer.Option("--figures/--no-figures", help="Draw the figures.")]

#: `--jobs/-j`, processes that simulate runs (`compare`, `demo`); each command sets its default.
SimulationJobsOption = Annotated[
    int, typer.Option("--jobs", "-j", min=1, help="Simulation processes.")
]


class FailOn(str, enum.Enum):
    """Which verdicts make `--fail-on` exit with EXIT_FLAGGED."""

    anomalous = "anomalous"
    unknown = "unknown"  # anomalous or unknown: nothing the detector could not vouch for

    def verdicts(self) -> tuple[str, ...]:
        """The verdicts that fail: ("anomalous",), or ("anomalous", "unknown")."""
        return ("anomalous",) if self is FailOn.anomalous else ("anomalous", "unknown")


#: `--fail-on anomalous|unknown` (`score`, `report`).
FailOnOption = Annotated[
    FailOn | None,
    typer.Option(
        "--fail-on",
        help=f"Exit with status {EXIT_FLAGGED} when any run is anomalous (or, with 'unknown', "
        "anomalous or unknown), naming the runs on stderr: for nightly jobs.",
    ),
]


def echo_failing(failing: Iterable[Mapping[str, Any]], verdicts: Iterable[str]) -> None:
    """Say on stderr which runs fail the exit policy: one line of counts, one line a run.

    failing: rows with run_id, verdict and name (the run's source file, `report.run_names`);
    verdicts: the policy's verdicts (`fail_on`), named in the first line.
    """
    rows = list(failing)
    policy = " or ".join(verdicts)
    typer.echo(f"Failed: {len(rows)} run(s) {policy} (fail_on {policy}):", err=True)
    for r in rows:
        name = r.get("name") or r["run_id"]
        label = name if name == r["run_id"] else f"{name} ({r['run_id']})"
        typer.echo(f"  {r['verdict']}: {label}", err=True)


def quiet(verbose: bool) -> None:
    """Keep third-party warnings and log records off stderr unless `verbose`.

    Sets the Python warning filter (torch's and pandas' warnings are Python warnings) and the
    root logger's level, in this process.
    """
    if verbose:
        warnings.simplefilter("default")
        logging.basicConfig(level=logging.INFO)
    else:
        warnings.simplefilter("ignore")
        logging.getLogger().setLevel(logging.ERROR)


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
