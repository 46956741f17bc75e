"""Established detectors to compare trajcheck with, on the same runs and the same metrics.

They need uniformly sampled input (trajcheck does not): `resample` makes it and maps scores
back to the raw timestamps; `methods` holds stumpy's matrix profile, a DTW nearest-neighbour
residual and PyOD's LOF; `calibrated` gives each trajcheck's thresholds and SCORES layout.
The libraries are the optional extra `trajcheck[baselines]`.
"""

from __future__ import annotations

from trajcheck.eval.baselines.calibrated import (
    CALIBRATION_PARAMS,
    BaselineDataError,
    CalibratedBaseline,
    RunArrays,
    calibration_defaults,
    run_arrays,
)
from trajcheck.eval.baselines.methods import (
    METHODS,
    BaselineDependencyError,
    DTWNearest,
    MatrixProfile,
    Method,
    WindowLOF,
    make_method,
    require_module,
)
from trajcheck.eval.baselines.resample import grid_of, resample, to_samples

__all__ = [
    "CALIBRATION_PARAMS",
    "METHODS",
    "BaselineDataError",
    "BaselineDependencyError",
    "CalibratedBaseline",
    "DTWNearest",
    "MatrixProfile",
    "Method",
    "RunArrays",
    "WindowLOF",
    "calibration_defaults",
    "grid_of",
    "make_method",
    "require_module",
    "resample",
    "run_arrays",
    "to_samples",
]
