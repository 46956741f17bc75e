"""Errors raised by trajcheck.eval; each names the input and says what to do.

One module for the whole stage (detector, engines, report, experiment, baselines): a caller
catches `EvalError` for any of them, or the built-in each also derives from. "Not fitted" is
the model's `NotFittedError` (one class for a spline and a detector), re-exported here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from trajcheck.model.errors import NotFittedError

if TYPE_CHECKING:
    import threading

__all__ = [
    "BaselineDataError",
    "BaselineDependencyError",
    "DetectorFileError",
    "EmptySelectionError",
    "EvalError",
    "IncompatibleModelError",
    "JobError",
    "MissingChannelsError",
    "NotFittedError",
    "OutputFolderError",
    "RayConnectError",
    "RayEngineError",
    "RayNotInstalledError",
    "RayTimeoutError",
    "RecipeError",
    "ReportError",
    "TrainingDataError",
]


class EvalError(Exception):
    """Base class of every error trajcheck.eval raises for bad input or bad use."""


class TrainingDataError(EvalError, ValueError):
    """The runs given to `fit` cannot make a model (too few runs, no channels, no samples)."""


class EmptySelectionError(EvalError, LookupError):
    """A `--where` selection matched no runs in the lake."""


class MissingChannelsError(EvalError, KeyError):
    """Runs to score lack channels the model was fitted on."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class IncompatibleModelError(EvalError, ValueError):
    """A model file was fitted for another robot, behaviour or lake schema version."""


class DetectorFileError(EvalError, ValueError):
    """A model file is unreadable, not a trajcheck detector, or of another format version."""


class OutputFolderError(EvalError, ValueError):
    """An output folder (SCORES) is inside a lake, or the lake is inside it."""


class RayEngineError(EvalError, RuntimeError):
    """The Ray engine could not run (Ray missing, no cluster, a timeout)."""


class RayNotInstalledError(RayEngineError, ImportError):
    """`--engine ray` without Ray installed."""


class RayConnectError(RayEngineError, ConnectionError):
    """No Ray cluster at the given address."""


class RayTimeoutError(RayEngineError, TimeoutError):
    """Scoring on Ray took longer than the given timeout.

    running: on a Ray the engine did not start (which it leaves running), the thread still
    consuming the pipeline, which ends with it; None where the engine stopped its own Ray.
    """

    def __init__(self, message: str, running: threading.Thread | None = None) -> None:
        super().__init__(message)
        self.running = running


class ReportError(EvalError, ValueError):
    """SCORES or the report's inputs are missing, malformed or inconsistent."""


class RecipeError(EvalError, ValueError):
    """A recipe file is missing, not TOML, or has a field that is wrong."""


class JobError(EvalError, ValueError):
    """A job file (`trajcheck run`) is missing, not TOML, or has a field that is wrong."""


class BaselineDataError(EvalError, ValueError):
    """The runs given to a baseline lack channels or are too few / too short."""


class BaselineDependencyError(EvalError, ImportError):
    """A baseline's library is not installed (they are the optional extra `baselines`)."""
