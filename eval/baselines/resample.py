"""Uniform grids for the baselines, and the way back to the raw timestamps.

trajcheck itself never resamples (docs/method.md §1). The established detectors it is
compared with need uniformly sampled input, so they get it here, and their scores are mapped
back to every raw sample so that all methods are judged on the same samples.
"""

from __future__ import annotations

import numpy as np

__all__ = ["grid_of", "resample", "to_samples"]


def grid_of(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """(L,) uniform times from the run's first to its last sample at rate_hz. t: (N,) s."""
    t = np.asarray(t, dtype=np.float64)
    if t.size == 0:
        return np.empty(0)
    start, stop = float(np.min(t)), float(np.max(t))
    n = int(np.floor((stop - start) * rate_hz + 1e-9)) + 1
    return start + np.arange(n) / rate_hz


def resample(t: np.ndarray, Y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(L, C) linear interpolation of each channel of Y (N, C) from times t (N,) s onto grid.

    Missing values (NaN) are skipped per channel; across a dropout the line is drawn straight,
    which is what these methods would see from any resampler. A channel with no finite value
    stays NaN; the caller decides what to do with it.
    """
    t = np.asarray(t, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    order = np.argsort(t, kind="stable")
    t, Y = t[order], Y[order]
    out = np.full((grid.size, Y.shape[1]), np.nan)
    for c in range(Y.shape[1]):
        ok = np.isfinite(Y[:, c])
        if ok.any():
            out[:, c] = np.interp(grid, t[ok], Y[ok, c])
    return out


def to_samples(grid: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Grid values (L,) or (L, K) read at the raw times t (N,) s by linear interpolation."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        return np.interp(t, grid, values)
    return np.stack([np.interp(t, grid, values[:, k]) for k in range(values.shape[1])], axis=1)
