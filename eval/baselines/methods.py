"""Three established detectors, on uniformly resampled, standardised runs.

Each method is fitted on training runs `(L_r, C)` (grid samples x channels, standardised) and
scores a run `(L, C)` per grid point: `score(X) -> (overall (L,), per_channel (L, C) or None)`,
higher = more anomalous. The heavy libraries (stumpy, dtw-python, PyOD) are the optional extra
`trajcheck[baselines]`; each is imported only when its method is used.

- `MatrixProfile`: stumpy's AB-join matrix profile of the run against the training runs, one
  channel at a time, with `normalize=False` (z-normalised subsequences would hide exactly the
  amplitude faults we look for: a heavier shank shifts the knee torque, it does not reshape it).
- `DTWNearest`: dynamic time warping (dtw-python) against every training run; the nearest one
  by normalised distance gives the residual of each aligned sample.
- `WindowLOF`: PyOD's local outlier factor on sliding windows of all channels.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from trajcheck.eval.errors import BaselineDependencyError

__all__ = [
    "METHODS",
    "BaselineDependencyError",
    "DTWNearest",
    "MatrixProfile",
    "Method",
    "WindowLOF",
    "make_method",
    "require_module",
]


def require_module(module: str, package: str) -> Any:
    """Import `module` (from the pip package `package`); BaselineDependencyError if missing."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise BaselineDependencyError(
            f"the baseline needs {package}, which is not installed; install the extra with "
            f"`pip install -e '.[baselines]'` (or `pip install {package}`)"
        ) from err


class Method(Protocol):
    """What every baseline method offers."""

    name: str

    def fit(self, runs: Sequence[np.ndarray]) -> Method:
        """Learn from training runs, each (L_r, C) standardised grid samples."""
        ...

    def score(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(L,) overall and (L, C) per-channel scores (or None) of one run X (L, C)."""
        ...


def _centred(values: np.ndarray, length: int, width: int) -> np.ndarray:
    """Spread per-subsequence values (L - width + 1, ...) onto the L points: each point takes
    the subsequence centred on it (clipped at the ends)."""
    idx = np.clip(np.arange(length) - width // 2, 0, values.shape[0] - 1)
    return values[idx]


def _fill(X: np.ndarray) -> np.ndarray:
    # A channel that is missing in a whole run sits at the training mean (0 once standardised).
    return np.nan_to_num(np.asarray(X, dtype=np.float64), nan=0.0)


class MatrixProfile:
    """Non-normalised matrix profile (stumpy.stump, normalize=False) against the training runs.

    m: subsequence length in grid points. Per channel, the distance of each subsequence of the
    run to its nearest training subsequence, divided by sqrt(m) (so it is a root-mean-square
    deviation in standard units); the overall score is the maximum over channels.
    """

    name = "stumpy-mp"

    def __init__(self, *, m: int = 12) -> None:
        self.m = m

    def fit(self, runs: Sequence[np.ndarray]) -> MatrixProfile:
        """Learn from training runs, each (L_r, C) standardised grid samples (`Method.fit`)."""
        require_module("stumpy", "stumpy")
        gap = np.full((self.m, runs[0].shape[1]), np.nan)
        # NaN gaps between runs: subsequences that straddle two runs are never matched.
        parts: list[np.ndarray] = []
        for r in runs:
            parts += [np.asarray(r, dtype=np.float64), gap]
        self.reference_ = np.concatenate(parts[:-1])
        return self

    def score(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(L,) overall and (L, C) per-channel distances of run X (L, C) (`Method.score`)."""
        stumpy = require_module("stumpy", "stumpy")
        X = np.asarray(X, dtype=np.float64)
        L, C = X.shape
        per = np.full((L, C), np.nan)
        if self.m > L:
            return per[:, 0], per
        for c in range(C):
            if not np.isfinite(X[:, c]).all() or not np.isfinite(self.reference_[:, c]).any():
                continue
            mp = stumpy.stump(
                X[:, c], self.m, self.reference_[:, c], ignore_trivial=False, normalize=False
            )
            d = mp[:, 0].astype(np.float64) / np.sqrt(self.m)
            per[:, c] = _centred(d, L, self.m)
        with np.errstate(invalid="ignore"):
            overall = np.nanmax(np.where(np.isfinite(per), per, np.nan), axis=1)
        return overall, per


class DTWNearest:
    """DTW nearest-neighbour residual (dtw-python).

    The run is aligned to each training run (asymmetric steps, open begin and end, so a
    shifted or truncated run matches part of a reference; Sakoe-Chiba band of `window` grid
    points plus the length difference). The reference with the smallest normalised distance
    is the nearest neighbour; each grid point's per-channel score is |x - y| at its aligned
    reference point, the overall score the maximum over channels.
    """

    name = "dtw-nn"

    def __init__(self, *, window: int = 25) -> None:
        self.window = window

    def fit(self, runs: Sequence[np.ndarray]) -> DTWNearest:
        """Learn from training runs, each (L_r, C) standardised grid samples (`Method.fit`)."""
        require_module("dtw", "dtw-python")
        self.references_ = [_fill(r) for r in runs]
        return self

    def score(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(L,) overall and (L, C) per-channel residuals of run X (L, C) (`Method.score`)."""
        dtw = require_module("dtw", "dtw-python")
        X = _fill(X)
        best: tuple[float, np.ndarray] | None = None
        for Y in self.references_:
            band = self.window + abs(len(X) - len(Y))
            try:
                al = dtw.dtw(
                    X,
                    Y,
                    dist_method="euclidean",
                    step_pattern="asymmetric",
                    open_begin=True,
                    open_end=True,
                    window_type="sakoechiba",
                    window_args={"window_size": band},
                )
            except ValueError:  # no warping path inside the band: not a neighbour
                continue
            if best is None or al.normalizedDistance < best[0]:
                resid = np.zeros_like(X)
                count = np.zeros(len(X))
                np.add.at(resid, al.index1, np.abs(X[al.index1] - Y[al.index2]))
                np.add.at(count, al.index1, 1.0)
                best = (float(al.normalizedDistance), resid / np.maximum(count, 1)[:, None])
        if best is None:
            per = np.full(X.shape, np.nan)
            return per[:, 0], per
        return best[1].max(axis=1), best[1]


class WindowLOF:
    """Local outlier factor (PyOD) on sliding windows of all channels.

    width: window length in grid points; every `step`-th point of a window is a feature, so a
    window of C channels has C * ceil(width / step) features. Novelty mode: fitted on the
    training windows, scoring a run's windows; each point takes the window centred on it.
    """

    name = "pyod-lof"

    def __init__(self, *, width: int = 12, step: int = 3, n_neighbors: int = 20) -> None:
        self.width = width
        self.step = step
        self.n_neighbors = n_neighbors

    def _windows(self, X: np.ndarray) -> np.ndarray:
        w = np.lib.stride_tricks.sliding_window_view(_fill(X), self.width, axis=0)
        return w[:, :, :: self.step].reshape(w.shape[0], -1)

    def fit(self, runs: Sequence[np.ndarray]) -> WindowLOF:
        """Learn from training runs, each (L_r, C) standardised grid samples (`Method.fit`)."""
        lof = require_module("pyod.models.lof", "pyod")
        windows = np.concatenate([self._windows(r) for r in runs if len(r) >= self.width])
        k = min(self.n_neighbors, len(windows) - 1)
        self.model_ = lof.LOF(n_neighbors=k, novelty=True).fit(windows)
        return self

    def score(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(L,) outlier scores of run X (L, C), no per-channel score (`Method.score`)."""
        L = len(X)
        if self.width > L:
            return np.full(L, np.nan), None
        s = self.model_.decision_function(self._windows(X))
        return _centred(np.asarray(s, dtype=np.float64), L, self.width), None


#: Method name -> class, for recipes and the CLI.
METHODS: dict[str, type] = {
    MatrixProfile.name: MatrixProfile,
    DTWNearest.name: DTWNearest,
    WindowLOF.name: WindowLOF,
}


def make_method(name: str, **params: Any) -> Method:
    """A fresh, unfitted method by name (see METHODS), with keyword parameters."""
    if name not in METHODS:
        raise ValueError(f"unknown baseline {name!r}; expected one of {', '.join(METHODS)}")
    return METHODS[name](**params)
