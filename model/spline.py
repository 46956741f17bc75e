"""`SmoothingSpline`: the control-theoretic smoothing spline of eq. 7-19, many channels at once."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from trajcheck.model.binning import Binned, bin_samples
from trajcheck.model.errors import ModelInputError, NotFittedError
from trajcheck.model.gramian import companion, general_gramian, integrator_gramian, kernel
from trajcheck.model.gramian import null_basis as _null_basis
from trajcheck.model.piecewise import cubic_coefficients, evaluate_cubic
from trajcheck.model.solve import GcvStats, solve_bordered
from trajcheck.model.statecurve import evaluate_states
from trajcheck.model.statespace import solve_statespace
from trajcheck.model.threads import compute_threads
from trajcheck.model.validation import (
    as_tensor,
    check_derivative,
    check_knots,
    check_method,
    check_order,
    check_rho,
    check_rho_floor,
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
#: method="dense" is refused beyond this many knots (its Gramian alone is 8 M^2 bytes).
DENSE_MAX_KNOTS = 8000


def _cells(mode: int | str | None, t: torch.Tensor, w: torch.Tensor) -> int | None:
    """Cells of the time axis for knots=mode (None = exact)."""
    if mode != "auto":
        return mode
    kept = t[w.amax(1) > 0]
    span = float(kept.max() - kept.min()) if kept.numel() else 0.0
    # Counting distinct times sorts; only needed when it can decide exact vs cells.
    few = kept.numel() <= 4 * AUTO_MAX_CELLS
    return auto_cells(int(torch.unique(kept).numel()) if few else kept.numel(), span)


def _check_counts(binned: Binned, n: int) -> None:
    """Every channel needs samples at more than n distinct knots (the free initial state)."""
    W = binned.W
    counts = (W[:, :1] > 0).sum(0).expand(W.shape[1]) if W.stride(1) == 0 else (W > 0).sum(0)
    if bool((counts <= n).any()):
        c = int(torch.nonzero(counts <= n)[0])
        raise ModelInputError(
            f"channel {c} has samples at {int(counts[c])} distinct times (knots), but "
            f"order {n} needs more than {n}"
        )


def rho_for_bandwidth(bandwidth_s: float, rate_hz: float, order: int = 2) -> float:
    """rho whose spline smooths like a kernel of half-width `bandwidth_s` (docs/method.md §2.9).

    The spline of order n on samples of unit weight arriving at `rate_hz` acts like a kernel
    smoother of bandwidth `(rho / rate)^(1/(2n))` (Silverman 1984), so
    `rho = rate * bandwidth^(2n)`: a floor for GCV (`rho_floor`) on channels it undersmooths,
    such as quantised encoders, where the bandwidth is the shortest time scale the model
    should follow. bandwidth_s: s; rate_hz: pooled samples per second.
    """
    if not (bandwidth_s > 0 and rate_hz > 0):
        raise ModelInputError(f"bandwidth_s and rate_hz must be > 0, got {bandwidth_s}, {rate_hz}")
    return float(rate_hz) * float(bandwidth_s) ** (2 * int(order))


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
    `x_n' = a_1 x_1 + ... + a_n x_n + u`). knots: None for the exact spline on every distinct
    sample time, an int M for M equal cells of the time axis (two moment-matching pseudo-samples
    per cell, see `trajcheck.model.binning`), or "auto" (exact up to 1200 distinct times, else
    ~16 ms cells, at most 750). method: how the system on the knots is solved: "statespace"
    (default; Kalman filter and smoother, exact, O(M) time and memory at any size,
    docs/method.md §2.9) or "dense" (the bordered Gramian system of §2.4, O(M^3) time and
    O(M^2) memory, kept as an oracle; refused beyond 8000 knots). rho_floor: None, or the
    smallest rho GCV may choose (one value or one per channel, statespace only), e.g.
    `rho_for_bandwidth` for quantised encoder channels (§2.9). device: None = CUDA when
    available, else CPU.

    Departures from the paper (docs/method.md §3, §2.4): eq. 18 is solved in its corrected form
    `(G + rho D^-1) tau = alpha`, and the initial state is free, which gives natural boundary
    conditions: for order 2 the fit extrapolates linearly outside the data.

    Learned state: knots_ (M,) s, origin_ (s, the first knot), rho_ (C,), gcv_ (C,) (NaN for
    fixed rho), gcv_at_edge_ (C,) bool (the GCV minimum lies at the end of the search range or
    at rho_floor: look at that channel), n_samples_ (C,), representation_ ("state" or
    "kernel"); "state": states_ (M, n, C) the spline's value and first n-1 derivatives at the
    knots, costates_ (M, n, C); "kernel" (method="dense"): tau_ (M, C), beta_ (n, C) and, for
    order 2 with integrators, coef_ (M + 1, 4, C), the piecewise-cubic form used by `predict`.
    """

    def __init__(
        self,
        *,
        order: int = 2,
        rho: float | str | Any = 1e-3,
        a: Any = None,
        knots: int | str | None = None,
        method: str = "statespace",
        rho_floor: float | Any | None = None,
        device: str | torch.device | None = None,
    ) -> None:
        self.order = order
        self.rho = rho
        self.a = a
        self.knots = knots
        self.method = method
        self.rho_floor = rho_floor
        self.device = device

    # -- fitting -----------------------------------------------------------------------------

    @compute_threads()
    def fit(self, t: Any, y: Any, weights: Any = None) -> SmoothingSpline:
        """Fit to samples. t: (N,) s, any order, ties allowed; y: (N,) or (N, C), NaN =
        missing; weights: None, (N,) or (N, C), >= 0 (scipy's convention: not squared)."""
        device = resolve_device(self.device)
        n, a = check_order(self.order, self.a)
        mode = check_knots(self.knots, n)
        method = check_method(self.method)
        t_, Y, w, y_ndim = check_samples(t, y, weights, device)
        rho = check_rho(self.rho, Y.shape[1])
        floor = check_rho_floor(self.rho_floor, Y.shape[1], method)
        binned = bin_samples(t_, Y, w, _cells(mode, t_, w), scatter=rho is None)
        _check_counts(binned, n)
        A = None if a is None else companion(torch.as_tensor(a, dtype=torch.float64, device=device))
        rho_t = None if rho is None else torch.as_tensor(rho, device=device)
        stats = GcvStats(binned.n_raw, binned.rss_within)
        self.device_ = device
        self.a_ = A
        self.origin_ = float(binned.knots[0])
        self.knots_ = binned.knots
        self.n_samples_ = binned.n_raw
        self.n_channels_ = int(Y.shape[1])
        self.y_ndim_ = y_ndim
        if method == "dense":
            self._fit_dense(binned, rho_t, stats)
        else:
            floor_t = None if floor is None else torch.as_tensor(floor, device=device)
            sol = solve_statespace(binned.knots, binned.W, binned.Y, rho_t, stats, n, A, floor_t)
            self.set_state_form(sol.states, sol.costates)
            self.rho_, self.gcv_, self.gcv_at_edge_ = sol.rho, sol.gcv, sol.at_edge
        return self

    def _fit_dense(self, binned: Binned, rho: torch.Tensor | None, stats: GcvStats) -> None:
        """The bordered system of docs/method.md §2.4 on the knots (method="dense")."""
        M, n = binned.knots.shape[0], self.order
        if M > DENSE_MAX_KNOTS:
            raise ModelInputError(
                f'method="dense" on {M} knots needs {3 * 8 * M * M / 2**30:.0f} GB or more; it '
                f'is refused beyond {DENSE_MAX_KNOTS} knots: use method="statespace" (exact, '
                "O(N)) or knots=<cells>"
            )
        s = binned.knots - self.origin_
        A = self.a_
        G = integrator_gramian(s, s, n) if A is None else general_gramian(A, s)
        sol = solve_bordered(G, _null_basis(A, s, n), binned.W, binned.Y, rho, stats)
        self.set_kernel_form(sol.tau, sol.beta, G)
        self.rho_, self.gcv_, self.gcv_at_edge_ = sol.rho, sol.gcv, sol.at_edge

    def set_state_form(self, states: torch.Tensor, costates: torch.Tensor) -> None:
        """Hold the state form (states, costates (M, n, C)); `fit` and `model.io` call it."""
        self.representation_ = "state"
        self.states_, self.costates_ = states, costates
        self.tau_ = self.beta_ = self.coef_ = None

    def set_kernel_form(
        self, tau: torch.Tensor, beta: torch.Tensor, G: torch.Tensor | None
    ) -> None:
        """Hold the kernel form (tau (M, C), beta (n, C)); G: the Gramian on the knots, for the
        cubic table (recomputed when None; order 2 only). `fit` and `model.io` call it."""
        self.representation_ = "kernel"
        self.tau_, self.beta_ = tau, beta
        self.states_ = self.costates_ = None
        self.coef_ = None
        if self.order == 2 and self.a_ is None:
            s = self.knots_ - self.origin_
            G = integrator_gramian(s, s, 2) if G is None else G
            self.coef_ = cubic_coefficients(s, tau, beta, G)

    # -- using the fit -----------------------------------------------------------------------

    @property
    def is_cubic_(self) -> bool:
        """True when the fit is a natural cubic spline (order 2, integrators)."""
        self._check_fitted()
        return self.order == 2 and self.a_ is None

    @property
    def max_derivative_(self) -> int:
        """Highest derivative `predict` gives: 2n-1 for the state form (n = order; the last one
        piecewise constant for integrators), 3 for the cubic kernel form, else n-1."""
        self._check_fitted()
        if self.representation_ == "state":
            return 2 * self.order - 1
        return 3 if self.is_cubic_ else self.order - 1

    def _check_fitted(self) -> None:
        if not hasattr(self, "knots_"):
            raise NotFittedError(
                "this SmoothingSpline is not fitted yet; call fit(t, y) or SmoothingSpline.load()"
            )

    def predict(self, t_new: Any, derivative: int = 0) -> torch.Tensor:
        """Evaluate the fit (or its derivative) at t_new: (P,) s -> (P,) or (P, C) float64.

        Derivatives 0..`max_derivative_`; O(log M) per point (the kernel form of other orders or
        general A: O(M)). Outside the knots the fit continues as the null-space solution
        (order 2: a straight line).
        """
        return self.predict_derivatives(t_new, (derivative,))[0]

    def predict_derivatives(
        self, t_new: Any, derivatives: tuple[int, ...] = (0, 1, 2)
    ) -> list[torch.Tensor]:
        """Several derivatives at once (one search per point): t_new (P,) s -> [(P,) or (P, C)]."""
        self._check_fitted()
        top = self.max_derivative_
        ds = tuple(check_derivative(d, self.order, top) for d in derivatives)
        t = check_times(as_tensor(t_new, "t_new", self.device_), "t_new")
        if self.representation_ == "state":
            outs = evaluate_states(self.knots_, self.states_, self.costates_, self.a_, t, ds)
        elif self.is_cubic_:
            outs = evaluate_cubic(self.knots_ - self.origin_, self.coef_, t - self.origin_, ds)
        else:
            knots = self.knots_ - self.origin_
            outs = [self._predict_general(t - self.origin_, knots, d) for d in ds]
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

    #: Fitted tensors that `to` moves (None where the representation has none).
    _TENSORS = (
        "knots_",
        "tau_",
        "beta_",
        "states_",
        "costates_",
        "rho_",
        "gcv_",
        "gcv_at_edge_",
        "n_samples_",
        "a_",
        "coef_",
    )

    def to(self, device: str | torch.device) -> SmoothingSpline:
        """Move the fitted state to `device` (in place); returns self."""
        self._check_fitted()
        device = resolve_device(device)
        for name in self._TENSORS:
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
            f"method={self.method!r}, rho_floor={self.rho_floor!r}, device={self.device!r})"
        )
