"""Errors raised by trajcheck.simulate; each names the input and says what to do."""

from __future__ import annotations

from trajcheck.core.errors import KinematicsError

__all__ = ["KinematicsError", "RecordingError", "ScenarioError", "SimulateError"]


class SimulateError(Exception):
    """Base class of every error trajcheck.simulate raises for bad input or bad use."""


class ScenarioError(SimulateError, ValueError):
    """A scenario file is malformed or names something the robot does not have."""


class RecordingError(SimulateError, ValueError):
    """Bad recording options or an unknown output format."""
