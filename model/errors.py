"""Errors raised by trajcheck.model; each names the input and says what to do."""

from __future__ import annotations


class ModelError(Exception):
    """Base class of every error trajcheck.model raises for bad input or bad use."""


class ModelInputError(ModelError, ValueError):
    """An argument or data array has the wrong shape, type or values."""


class NotFittedError(ModelError, ValueError, AttributeError):
    """A method that needs a fitted model was called before `fit`."""


class ModelFileError(ModelError, ValueError):
    """A saved model file is missing, truncated, tampered with or not a trajcheck model."""


class ModelVersionError(ModelFileError):
    """A saved model file has a format version this trajcheck cannot read."""


class RegistrationError(ModelError, ValueError):
    """A run cannot be registered against the model (no overlap, too few samples)."""


class RegistrationWarning(UserWarning):
    """Registration stopped before its rounds converged to the stated tolerance."""
