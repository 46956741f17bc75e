"""Model extraction: control-theoretic smoothing splines fitted to many irregular runs."""

from __future__ import annotations

from trajcheck.model.errors import (
    ModelError,
    ModelFileError,
    ModelInputError,
    ModelVersionError,
    NotFittedError,
    RegistrationError,
    RegistrationWarning,
)
from trajcheck.model.registration import RunsFit, fit_registered, fit_runs
from trajcheck.model.spline import SmoothingSpline, rho_for_bandwidth

__all__ = [
    "ModelError",
    "ModelFileError",
    "ModelInputError",
    "ModelVersionError",
    "NotFittedError",
    "RegistrationError",
    "RegistrationWarning",
    "RunsFit",
    "SmoothingSpline",
    "fit_registered",
    "fit_runs",
    "rho_for_bandwidth",
]
