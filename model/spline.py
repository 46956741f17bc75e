"""`SmoothingSpline`: the control-theoretic smoothing spline of eq. 7-19, many channels at once."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from trajcheck.model.binning import bin_samples
from trajcheck.model.errors import ModelInputError, NotFittedError
from trajcheck.model.gramian import companion, general_gramian, integrator_gramian, kernel
from trajcheck.model.gramian import null_basis as _null_basis
from trajcheck.model.piecewise import cubic_coefficients, evaluate_cubic
from trajcheck.model.solve import GcvStats, solve_bordered
from trajcheck.model.threads import compute_threads
from trajcheck.model.validation import (
    as_tensor,
    check_derivative,
    check_knots,
    check_order,
    check_rho,
    check_samples,
    check_times,
    resolve_device,
)

#: knots="auto": data sets with at most this many distinct times are solved exactly.
AUTO_EXACT_MAX = 1200
#: knots="auto": target cell width in seconds, and the most cells used (two knots per cell).
AUTO_CELL_S = 0.016
AUTO_MAX_CELLS = 750

#: Query points per chunk on the general (dense kernel) evaluation path.
_GENERAL_CHUNK = 2048


def auto_cells(n_unique: int, span_s: float) -> int | None:
    """Cells for knots="auto": None (exact) for small data, else ~16 ms cells, at most 750."""
    if n_unique <= AUTO_EXACT_MAX:
        return None
    cells = min(AUTO_MAX_CELLS, max(AUTO_EXACT_MAX // 2, math.ceil(span_s / AUTO_CELL_S)))
    return None if 2 * cells >= n_unique else cells


class SmoothingSpline:
    """Smoothing spline `r(t)` minimising `sum w (r(t_i) - y_i)^2 + rho int u^2 dt` (eq. 10).

    order: n, the number of integrators / the state dimension. rho: float, one value per
    channel, or "auto" (per-channel generalised cross-validation); rho always refers to the
    caller's time axis in seconds (the fit only shifts time, never rescales it). a: None for a
    chain of integrators, else the companion coefficients a_1..a_n of eq. 8 (last row of A, so
    `x_n' = a_1 x_1 + ... + a_n x_n + u`). knots: None for the exact system on every distinct
    sample time, an int M for M equal cells of the time axis (sufficient statistics: two
    moment-matching knots per cell, see `trajcheck.model.binning`), or "auto" (exact up to 1200
    distinct times, else ~16 ms cells, at most 750, i.e. at most 1500 knots).
    device: None = CUDA when available, else CPU.

    Departures from the paper (docs/method.md §3, §2.4): eq. 18 is solved in its corrected form
    `(G + rho D^-1) tau = alpha`, and the initial state is free (bordered system), which gives
    natural boundary conditions: for order 2 the fit extrapolates linearly outside the data.

    Learned state: knots_ (M,) s, origin_ (s, the first knot), tau_ (M, C), beta_ (n, C),
    rho_ (C,), gcv_ (C,) (NaN for fixed rho), n_samples_ (C,), and for order 2 with
    integrators coef_ (M - 1, 4, C), the piecewise-cubic form used by `predict`.
    """

    def __init__(
        self,
        *,
        order: int = 2,
        rho: float | str | Any = 1e-3,
        a: Any = None,
        knots: int | str | None = None,
        device: str | torch.device | None = None,
    ) -> None:
        self.order = order
        self.rho = rho
        self.a = a
        self.knots = knots
        self.device = device

    # -- fitting -----------------------------------------------------------------------------

    @compute_threads()
    def fit(self, t: Any, y: Any, weights: Any = None) -> SmoothingSpline:
        """Fit to samples. t: (N,) s, any order, ties allowed; y: (N,) or (N, C), NaN =
        missing; weights: None, (N,) or (N, C), >= 0 (scipy's convention: not squared)."""
        device = resolve_device(self.device)
        n, a = check_order(self.order, self.a)
        mode = check_knots(self.knots, n)
        t_, Y, w, y_ndim = check_samples(t, y, weights, device)
        rho = check_rho(self.rho, Y.shape[1])
        if mode == "auto":
            kept = t_[w.sum(1) > 0]
            span = float(kept.max() - kept.min()) if kept.numel() else 0.0
            # Counting distinct times sorts; only needed when it can decide exact vs cells.
            few = kept.numel() <= 4 * AUTO_MAX_CELLS
            cells = auto_cells(int(torch.unique(kept).numel()) if few else kept.numel(), span)
        else:
            cells = mode
        binned = bin_samples(t_, Y, w, cells, scatter=rho is None)
        counts = (binned.W > 0).sum(0)
        if bool((counts <= n).any()):
            c = int(torch.nonzero(counts <= n)[0])
            raise ModelInputError(
                f"channel {c} has samples at {int(counts[c])} distinct times (knots), but "
                f"order {n} needs more than {n}"
            )
        self.origin_ = float(binned.knots[0])
        s = binned.knots - self.origin_
        A = None if a is None else companion(torch.as_tensor(a, dtype=torch.float64, device=device))
        G = integrator_gramian(s, s, n) if A is None else general_gramian(A, s)
        T = _null_basis(A, s, n)
        rho_t = None if rho is None else torch.as_tensor(rho, device=device)
        stats = GcvStats(binned.n_raw, binned.rss_within)
        sol = solve_bordered(G, T, binned.W, binned.Y, rho_t, stats)
        self.device_ = device
        self.a_ = A
        self.knots_ = binned.knots
        self.tau_ = sol.tau
        self.beta_ = sol.beta
        self.rho_ = sol.rho
        self.gcv_ = sol.gcv
        self.n_samples_ = binned.n_raw
        self.n_channels_ = int(Y.shape[1])
        self.y_ndim_ = y_ndim
        self.coef_ = cubic_coefficients(s, sol.tau, sol.beta, G) if self.is_cubic_ else None
        return self

    # -- using the fit -----------------------------------------------------------------------

    @property
    def is_cubic_(self) -> bool:
        """True when the fit is a natural cubic spline (order 2, integrators)."""
        self._check_fitted()
        return self.order == 2 and self.a_ is None

    def _check_fitted(self) -> None:
        if not hasattr(self, "tau_"):
            raise NotFittedError(
                "this SmoothingSpline is not fitted yet; call fit(t, y) or SmoothingSpline.load()"
            )

    def predict(self, t_new: Any, derivative: int = 0) -> torch.Tensor:
        """Evaluate the fit (or its derivative) at t_new: (M,) s -> (M,) or (M, C) float64.

        Order 2 with integrators: 0..3, O(log M) per point; otherwise 0..n-1, exact but
        O(M) per point. Outside the knots the fit continues as the null-space solution
        (order 2: a straight line).
        """
        return self.predict_derivatives(t_new, (derivative,))[0]

    def predict_derivatives(
        self, t_new: Any, derivatives: tuple[int, ...] = (0, 1, 2)
    ) -> list[torch.Tensor]:
        """Several derivatives at once (one search per point): t_new (M,) s -> [(M,) or (M, C)]."""
        self._check_fitted()
        ds = tuple(check_derivative(d, self.order, self.is_cubic_) for d in derivatives)
        t = check_times(as_tensor(t_new, "t_new", self.device_), "t_new")
        s = t - self.origin_
        knots = self.knots_ - self.origin_
        if self.is_cubic_:
            outs = evaluate_cubic(knots, self.coef_, s, ds)
        else:
            outs = [self._predict_general(s, knots, d) for d in ds]
        return [out[:, 0] if self.y_ndim_ == 1 else out for out in outs]

    def _predict_general(self, s: torch.Tensor, knots: torch.Tensor, d: int) -> torch.Tensor:
        out = torch.empty((s.shape[0], self.n_channels_), dtype=torch.float64, device=s.device)
        for start in range(0, s.shape[0], _GENERAL_CHUNK):
            part = s[start : start + _GENERAL_CHUNK]
            K = kernel(self.a_, part, knots, self.order, d)
            Tn = _null_basis(self.a_, part, self.order, d)
            out[start : start + part.shape[0]] = K @ self.tau_ + Tn @ self.beta_
        return out

    @property
    def n_knots_(self) -> int:
        """Number of knots the system was solved on."""
        self._check_fitted()
        return int(self.knots_.shape[0])

    def to(self, device: str | torch.device) -> SmoothingSpline:
        """Move the fitted state to `device` (in place); returns self."""
        self._check_fitted()
        device = resolve_device(device)
        for name in ("knots_", "tau_", "beta_", "rho_", "gcv_", "n_samples_", "a_", "coef_"):
            value = getattr(self, name)
            if isinstance(value, torch.Tensor):
                setattr(self, name, value.to(device))
        self.device_ = device
        return self

    # -- files -------------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write the fit to `path` (safetensors + JSON header; no pickle). Returns the path."""
        from trajcheck.model.io import save_spline

        self._check_fitted()
        return save_spline(self, path)

    @classmethod
    def load(cls, path: str | Path, device: str | torch.device | None = None) -> SmoothingSpline:
        """Read a fit written by `save`; errors name the file and what is wrong with it."""
        from trajcheck.model.io import load_spline

        return load_spline(path, device=device)

    def __repr__(self) -> str:
        a = None if self.a is None else np.asarray(self.a).tolist()
        return (
            f"SmoothingSpline(order={self.order}, rho={self.rho!r}, a={a}, knots={self.knots!r}, "
            f"device={self.device!r})"
        )
