"""One model from many runs: pooled fit (eq. 5-6) with per-run time registration.

The paper pools runs on raw time; runs that are shifted against each other then smear the
model. trajcheck registers them (docs/method.md §4): each run r gets a model time
`s = scales_[r] * t + offsets_[r]`. The reference is the longest run: every other run's offset
starts from a coarse grid search over +-max_offset_s against a model of the reference alone;
then, round after round, each run is refined by Gauss-Newton on the standardised residual
against a model fitted without it (the other runs' binned moments, `binning.cell_moments`, so
a run never pulls the model towards itself), until no offset moves by more than `tol_s`; a
registration that does not get there within `n_iter` rounds says so (`converged_`, a
`RegistrationWarning`). Offsets stay within +-max_offset_s of the reference.

Gauge: offsets (and scales) are only defined up to a common shift (and stretch) of the model
axis. trajcheck fixes it to the reference run: `offsets_[reference_] = 0`,
`scales_[reference_] = 1`, so the model axis is that run's own clock and rho refers to it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from trajcheck.model.binning import bin_samples, cell_moments, sum_moments, two_point_knots
from trajcheck.model.errors import RegistrationError, RegistrationWarning
from trajcheck.model.spline import SmoothingSpline
from trajcheck.model.statespace import states_at, transitions
from trajcheck.model.threads import compute_threads
from trajcheck.model.validation import check_runs, check_samples, resolve_device

#: Points per run used by the coarse search and by Gauss-Newton (evenly subsampled).
_COARSE_POINTS = 400
_GN_POINTS = 2000
#: Coarse grid step (s), Gauss-Newton steps per re-estimation, largest step (s).
_COARSE_STEP_S = 0.02
_FINE_STEPS = 21
_GN_STEPS = 4
_GN_MAX_STEP_S = 0.05
#: Cells of the run-0 reference model that the coarse search uses.
_REFERENCE_CELLS = 400
#: Registration uses at most this many channels (those the model explains best).
_REGISTRATION_CHANNELS = 12
#: A candidate shift must keep at least this fraction of the run's points on the model.
_MIN_OVERLAP = 0.5
#: The rounds' leave-one-run-out models: cells of this width (s), at most this many.
_ROUND_CELL_S = 0.004
_ROUND_MAX_CELLS = 5000
#: Default tolerance of the rounds: the largest change of a run's model time between two
#: rounds, s (a hundredth of a 1 kHz sample period).
TOL_S = 1e-5


@dataclass
class _Run:
    t: torch.Tensor  # (N,) s, the run's own clock
    Y: torch.Tensor  # (N, C), 0 where missing
    w: torch.Tensor  # (N, C) or (N, 1), 0 = missing


@dataclass
class _LeaveOutBasis:
    """Every run's samples summed on the union of all knots and a grid (`curve_without`).

    knots: (M,) s; at: (S,) index of the grid's knots; W (M, C) or (M, 1) summed weights (one
    column where every channel of every run has the same weights: no missing values), Y
    (M, C) weighted means over all runs; index[r] (N_r,) run r's knot of each sample, w[r]
    (N_r, C) or (N_r, 1) its weights and wy[r] (N_r, C) its weighted values; steps: the
    transitions.
    """

    grid: torch.Tensor
    knots: torch.Tensor
    at: torch.Tensor
    W: torch.Tensor
    Y: torch.Tensor
    index: list[torch.Tensor]
    w: list[torch.Tensor]
    wy: list[torch.Tensor]
    steps: tuple[torch.Tensor, torch.Tensor]

    @classmethod
    def build(
        cls, fit: RunsFit, runs: Sequence[tuple[Any, Any]], grid: torch.Tensor
    ) -> _LeaveOutBasis:
        dev, spl = fit.spline.device_, fit.spline
        data = [_as_run(t, Y, dev, f"runs[{r}]") for r, (t, Y) in enumerate(runs)]
        pairs = zip(data, fit.offsets_, fit.scales_, strict=True)
        times = [float(k) * d.t + float(o) for d, o, k in pairs]
        knots = torch.unique(torch.cat([*times, grid]))
        index = [torch.searchsorted(knots, s) for s in times]
        # One weight column where the channels share their weights (the usual case): the
        # (M, C) copies of it would be most of this basis' memory and of a refit's.
        shared = all(bool((d.w == d.w[:, :1]).all()) for d in data)
        w = [(d.w[:, :1] if shared else d.w.expand_as(d.Y)).contiguous() for d in data]
        wy = [torch.where(d.w > 0, d.w * d.Y, 0.0) for d in data]
        M, C = knots.shape[0], data[0].Y.shape[1]
        W = torch.zeros((M, 1 if shared else C), dtype=torch.float64, device=dev)
        S = torch.zeros((M, C), dtype=torch.float64, device=dev)
        for i, a, b in zip(index, w, wy, strict=True):
            W.index_add_(0, i, a)
            S.index_add_(0, i, b)
        steps = transitions(spl.a_, spl.order, knots[1:] - knots[:-1])
        at = torch.searchsorted(knots, grid)
        Y = torch.where(W > 0, S / torch.where(W > 0, W, 1.0), 0.0)
        return cls(grid, knots, at, W, Y, index, w, wy, steps)

    def without(self, r: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(W, Y) (M, C) of every run but r: summed weights and weighted means (0 where none;
        W a broadcast view of one column where the channels share their weights). Only run
        r's knots change (O(N_r C) besides two copies)."""
        i = torch.unique(self.index[r])
        W = self.W.index_add(0, self.index[r], self.w[r], alpha=-1.0)
        S = (self.Y[i] * self.W[i]).index_add(
            0, torch.searchsorted(i, self.index[r]), self.wy[r], alpha=-1.0
        )
        # Knots of run r alone are exactly 0 (x - x); rounding elsewhere is at 1e-16.
        Wi = torch.where(W[i] > 1e-12 * self.W[i], W[i], 0.0)
        W[i] = Wi
        Y = self.Y.clone()
        Y[i] = torch.where(Wi > 0, S / torch.where(Wi > 0, Wi, 1.0), 0.0)
        return W.expand(-1, Y.shape[1]), Y


@dataclass
class RunsFit:
    """Result of `fit_runs`.

    spline: the model on the model time axis. offsets_, scales_: (R,), model time
    `s = scales_[r] * t + offsets_[r]`. channel_scale_: (C,) standard deviation used to
    standardise channels in the registration cost. history_: offsets after the coarse search
    and after each round. reference_: the reference run (the longest; the gauge).
    converged_: the last round moved no run's model time by more than tol_s; rounds_: rounds
    run; change_s_: the largest change of a run's model time in the last round, s (0 without
    rounds). clamped_: (R,) bool, offsets held at +-max_offset_s.
    """

    spline: SmoothingSpline
    offsets_: np.ndarray
    scales_: np.ndarray
    channel_scale_: np.ndarray
    max_offset_s: float
    time_scale: bool
    history_: list[np.ndarray] = field(default_factory=list)
    reference_: int = 0
    converged_: bool = True
    rounds_: int = 0
    change_s_: float = 0.0
    tol_s: float = TOL_S
    clamped_: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    _basis: _LeaveOutBasis | None = field(default=None, repr=False, compare=False)

    def report(self) -> dict[str, Any]:
        """The registration in plain JSON types (for fit reports and model files)."""
        return {
            "reference": int(self.reference_),
            "converged": bool(self.converged_),
            "rounds": int(self.rounds_),
            "change_s": float(self.change_s_),
            "tol_s": float(self.tol_s),
            "max_offset_s": float(self.max_offset_s),
            "clamped": [int(r) for r in np.nonzero(self.clamped_)[0]],
        }

    def model_time(self, run: int, t: Any) -> np.ndarray:
        """Model time of run `run`'s own times t (N,) s -> (N,) s."""
        return self.scales_[run] * np.asarray(t, dtype=np.float64) + self.offsets_[run]

    def refit_without(self, runs: Sequence[tuple[Any, Any]], leave_out: int) -> SmoothingSpline:
        """The model without run `leave_out`, for leave-one-run-out (docs/method.md §2.9).

        runs: the same runs `fit_runs` was given. Reuses what does not depend on the left-out
        run's samples being in the fit: the other runs' registration (offsets_, scales_, so the
        refit lives on this model's time axis) and the per-channel rho of the full fit; the
        spline itself is exact for the remaining runs (order, knots, a and method as the full
        fit). One fit, no registration rounds.
        """
        if not 0 <= leave_out < len(self.offsets_) or len(runs) != len(self.offsets_):
            raise RegistrationError(
                f"refit_without: leave_out={leave_out} with {len(runs)} runs, but this model was "
                f"fitted on {len(self.offsets_)}"
            )
        keep = [r for r in range(len(runs)) if r != leave_out]
        spl = self.spline
        return fit_registered(
            [runs[r] for r in keep],
            self.offsets_[keep],
            self.scales_[keep],
            order=spl.order,
            rho=spl.rho_,
            a=spl.a,
            knots=spl.knots,
            method=spl.method,
            device=spl.device_,
        )

    def curve_without(
        self, runs: Sequence[tuple[Any, Any]], leave_out: int, grid: Any
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Value and slope of `refit_without(runs, leave_out)` at grid (S,) s (model time):
        two (S, C) tensors, the same curve to rounding (docs/method.md §2.9).

        What does not depend on the left-out run is built once per grid and kept: every run's
        samples on the union of all runs' knots and the grid (`_LeaveOutBasis`: per-run summed
        weights and values, the transitions); a refit then takes run r's sums out (its knots
        keep weight 0, which leaves the spline of the others as it is) and stores only the
        grid's states. Falls back to `refit_without` where that does not apply (order 1, a
        fixed-knot or dense fit).
        """
        spl = self.spline
        if spl.order < 2 or spl.knots is not None or spl.method != "statespace":
            fit = self.refit_without(runs, leave_out)
            value, slope = fit.predict_derivatives(grid, (0, 1))
            return value.reshape(value.shape[0], -1), slope.reshape(slope.shape[0], -1)
        if not 0 <= leave_out < len(self.offsets_) or len(runs) != len(self.offsets_):
            self.refit_without(runs, leave_out)  # raises the error refit_without raises
        g = torch.as_tensor(grid, dtype=torch.float64, device=spl.device_).reshape(-1)
        basis = self._basis
        if basis is None or basis.grid.shape != g.shape or not bool((basis.grid == g).all()):
            basis = self._basis = _LeaveOutBasis.build(self, runs, g)
        W, Y = basis.without(leave_out)
        states = states_at(basis.knots, W, Y, spl.rho_, spl.order, spl.a_, basis.at, basis.steps)
        return states[:, 0], states[:, 1]

    def register(self, t: Any, Y: Any) -> tuple[float, float]:
        """Register a new run (t (N,) s, Y (N,) or (N, C), NaN = missing) against the model.

        Returns (offset, scale) with model time `s = scale * t + offset`; the offset is searched
        within +-max_offset_s, the scale stays 1 unless the fit used time_scale.
        """
        run = _as_run(t, Y, self.spline.device_, "the run")
        scale = torch.as_tensor(self.channel_scale_, device=self.spline.device_)
        offset = _coarse_offset(self.spline, run, scale, self.max_offset_s, "the run")
        return _refine(self.spline, run, scale, offset, 1.0, self.time_scale)


def _as_run(t: Any, Y: Any, device: torch.device, name: str) -> _Run:
    t_, Y_, w, _ = check_samples(t, Y, None, device)
    if t_.shape[0] < 4:
        raise RegistrationError(f"{name} has {t_.shape[0]} samples; registration needs at least 4")
    return _Run(t=t_, Y=Y_, w=w.expand_as(Y_))


def _subsample(run: _Run, count: int) -> _Run:
    if run.t.shape[0] <= count:
        return run
    idx = torch.linspace(0, run.t.shape[0] - 1, count, device=run.t.device).round().long()
    return _Run(t=run.t[idx], Y=run.Y[idx], w=run.w[idx])


def _cost(spline: SmoothingSpline, run: _Run, scale: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Mean standardised squared residual per candidate: s (G, N) -> (G,), inf if no overlap."""
    lo, hi = float(spline.knots_[0]), float(spline.knots_[-1])
    G, N = s.shape
    r = spline.predict(s.reshape(-1)).reshape(G, N, -1)
    e2 = ((run.Y[None] - r) / scale) ** 2 * (run.w[None] > 0)
    inside = (s >= lo) & (s <= hi)
    total = (e2.sum(-1) * inside).sum(1)
    count = ((run.w > 0).sum(-1)[None] * inside).sum(1)
    cost = total / torch.clamp(count, min=1)
    return torch.where(inside.float().mean(1) >= _MIN_OVERLAP, cost, torch.inf)


def _coarse_offset(
    spline: SmoothingSpline, run: _Run, scale: torch.Tensor, max_offset_s: float, name: str
) -> float:
    """Grid search of the offset over [-max_offset_s, max_offset_s] (scale 1): a 20 ms grid,
    then a 2 ms grid around its best point."""
    sub = _subsample(run, _COARSE_POINTS)
    kw = {"dtype": torch.float64, "device": run.t.device}
    steps = max(2, int(np.ceil(2.0 * max_offset_s / _COARSE_STEP_S)) + 1)
    grid = torch.linspace(-max_offset_s, max_offset_s, steps, **kw)
    cost = _cost(spline, sub, scale, sub.t[None, :] + grid[:, None])
    if not bool(torch.isfinite(cost).any()):
        raise RegistrationError(
            f"{name} does not overlap the model by {_MIN_OVERLAP:.0%} of its samples for any "
            f"offset within +-{max_offset_s} s; raise max_offset_s or check the run's times"
        )
    best = float(grid[int(cost.argmin())])
    fine = best + torch.linspace(-_COARSE_STEP_S, _COARSE_STEP_S, _FINE_STEPS, **kw)
    cost = _cost(spline, sub, scale, sub.t[None, :] + fine[:, None])
    return float(fine[int(cost.argmin())]) if bool(torch.isfinite(cost).any()) else best


def _refine(
    spline: SmoothingSpline,
    run: _Run,
    scale: torch.Tensor,
    offset: float,
    stretch: float,
    time_scale: bool,
) -> tuple[float, float]:
    """Gauss-Newton on the standardised residual for (offset, scale) of one run."""
    sub = _subsample(run, _GN_POINTS)
    lo, hi = float(spline.knots_[0]), float(spline.knots_[-1])
    t_mid = float(sub.t.mean())
    centre = offset + stretch * t_mid  # model time of the run's middle: decorrelates the two
    dt = sub.t - t_mid
    mask = sub.w > 0
    for _ in range(_GN_STEPS):
        s = centre + stretch * dt
        inside = ((s >= lo) & (s <= hi))[:, None] & mask
        r, dr = spline.predict_derivatives(s, (0, 1))
        e = torch.where(inside, (sub.Y - r) / scale, 0.0)
        d = torch.where(inside, dr / scale, 0.0)
        g0, h00 = float((d * e).sum()), float((d * d).sum())
        if h00 <= 0.0:
            break
        if time_scale:
            d1 = d * dt[:, None]
            h01, h11, g1 = float((d * d1).sum()), float((d1 * d1).sum()), float((d1 * e).sum())
            step = np.linalg.lstsq(
                np.array([[h00, h01], [h01, h11]]), np.array([g0, g1]), rcond=None
            )[0]
        else:
            step = np.array([g0 / h00, 0.0])
        step[0] = float(np.clip(step[0], -_GN_MAX_STEP_S, _GN_MAX_STEP_S))
        centre += step[0]
        stretch += step[1]
        if abs(step[0]) < 1e-9 and abs(step[1]) < 1e-12:
            break
    return centre - stretch * t_mid, stretch


def _pooled_fit(
    runs: list[_Run],
    offsets: np.ndarray,
    scales: np.ndarray,
    params: dict,
    scale: torch.Tensor | None = None,
) -> SmoothingSpline:
    """One fit to every run's samples on their model times (eq. 5-6); scale standardises Y."""
    pairs = zip(runs, offsets, scales, strict=True)
    t = torch.cat([float(k) * r.t + float(o) for r, o, k in pairs])
    Y = torch.cat([torch.where(r.w > 0, r.Y, torch.nan) for r in runs])
    return SmoothingSpline(**params).fit(t, Y if scale is None else Y / scale)


@compute_threads()
def fit_registered(
    runs: Sequence[tuple[Any, Any]],
    offsets: Any,
    scales: Any = None,
    *,
    order: int = 2,
    rho: float | str | Any = "auto",
    a: Any = None,
    knots: int | str | None = None,
    method: str = "statespace",
    rho_floor: float | Any | None = None,
    device: str | torch.device | None = None,
) -> SmoothingSpline:
    """One spline through runs whose registration is known: run r's sample at t sits at model
    time `scales[r] * t + offsets[r]` (scales None = 1). No registration rounds.

    runs: (t (N_r,) s, Y (N_r, C)) pairs, NaN = missing; offsets, scales: (R,); the other
    arguments as `SmoothingSpline` (rho may be the full fit's per-channel `rho_`). This is the
    leave-one-run-out refit (`RunsFit.refit_without`): exact for its runs, on the given axis.
    """
    check_runs(runs)
    dev = resolve_device(device)
    data = [_as_run(t, Y, dev, f"runs[{r}]") for r, (t, Y) in enumerate(runs)]
    offsets = np.asarray(offsets, dtype=np.float64).reshape(-1)
    scales = np.ones_like(offsets) if scales is None else np.asarray(scales, np.float64)
    if offsets.shape[0] != len(data) or scales.reshape(-1).shape[0] != len(data):
        raise RegistrationError(
            f"{len(data)} runs, but {offsets.shape[0]} offsets and {scales.size} scales"
        )
    params = {"order": order, "rho": rho, "a": a, "knots": knots, "method": method}
    params |= {"rho_floor": rho_floor, "device": dev}
    return _pooled_fit(data, offsets, scales.reshape(-1), params)


@dataclass
class _Registration:
    offsets: np.ndarray
    scales: np.ndarray
    history: list[np.ndarray]
    reference: int
    converged: bool
    rounds: int
    change_s: float
    clamped: np.ndarray


def reference_run(runs: Sequence[Any]) -> int:
    """The longest run (time span; the first of equals): registration's reference and gauge.
    runs: objects with a `t` (N,) tensor of seconds."""
    spans = [float(r.t.max() - r.t.min()) for r in runs]
    return int(np.argmax(spans))


def _register_all(
    data: list[_Run],
    channel_scale: torch.Tensor,
    params: dict,
    max_offset_s: float,
    time_scale: bool,
    n_iter: int,
    tol_s: float,
) -> _Registration:
    """Offsets and scales of every run (gauge: the reference run, `reference_run`).

    The rounds work on standardised channels with one shared rho (chosen by GCV on the
    reference on coarse cells) and binned leave-one-run-out models (`_round_models`); only the
    caller's final fit pays for per-channel rho and the exact path.
    """
    R = len(data)
    ref = reference_run(data)
    offsets, scales = np.zeros(R), np.ones(R)
    unit = torch.ones_like(channel_scale)
    first = data[ref]
    cells = max(min(_REFERENCE_CELLS, int(torch.unique(first.t).numel()) - 1), params["order"] + 1)
    usable = _fittable(first, cells, params["order"], ref)
    if not bool(usable.all()):
        # Channels the reference lacks (or barely has) cannot shape it: register on the rest.
        data = [_Run(t=r.t, Y=r.Y[:, usable], w=r.w[:, usable]) for r in data]
        first, channel_scale, unit = data[ref], channel_scale[usable], unit[usable]
    Z0 = torch.where(first.w > 0, first.Y, torch.nan) / channel_scale
    coarse_params = {**params, "rho": "auto", "knots": cells}
    reference = SmoothingSpline(**coarse_params).fit(first.t, Z0)
    shared_rho = float(torch.median(reference.rho_))
    if Z0.shape[1] > _REGISTRATION_CHANNELS:
        # Register on the channels the model explains best (signal over noise): as precise,
        # and the rounds' re-fits and residuals cost a fraction.
        sel = _best_channels(reference, first.t, Z0, _REGISTRATION_CHANNELS)
        data = [_Run(t=r.t, Y=r.Y[:, sel], w=r.w[:, sel]) for r in data]
        channel_scale, unit, Z0 = channel_scale[sel], unit[sel], Z0[:, sel]
        reference = SmoothingSpline(**coarse_params).fit(first.t, Z0)
    scaled = [_scaled(r, channel_scale) for r in data]
    for r in range(R):
        if r != ref:
            offsets[r] = _coarse_offset(reference, scaled[r], unit, max_offset_s, f"runs[{r}]")
    history = [offsets.copy()]
    round_params = {**params, "rho": shared_rho, "knots": None, "rho_floor": None}
    half_span = 0.5 * float(first.t.max() - first.t.min())
    counts = np.array([float(r.t.shape[0]) for r in data])
    change, rounds, clamped = math.inf, 0, np.zeros(R, dtype=bool)
    while rounds < n_iter:
        rounds += 1
        # A run held at the clamp is not registered: it shapes no other run's model.
        models = _round_models(scaled, offsets, scales, round_params, ~clamped)
        previous, previous_scales = offsets.copy(), scales.copy()
        step = np.zeros((2, R))
        for r in range(R):
            # Gauge: model time = the reference run's clock, so it is held (refining it as
            # well and re-gauging makes two runs swap their error every round).
            if r != ref:
                o, k = _refine(models[r], scaled[r], unit, offsets[r], scales[r], time_scale)
                step[:, r] = o - offsets[r], k - scales[r]
        step = _joint_step(step, counts * ~clamped, ref)
        offsets, scales = offsets + step[0], scales + step[1]
        clamped = np.abs(offsets) > max_offset_s
        offsets = np.clip(offsets, -max_offset_s, max_offset_s)
        history.append(offsets.copy())
        change = float(
            np.max(np.abs(offsets - previous) + half_span * np.abs(scales - previous_scales))
        )
        if change <= tol_s:
            break
    converged = change <= tol_s if n_iter > 0 else False
    if not converged:
        warnings.warn(
            RegistrationWarning(
                f"registration did not converge: after {rounds} round(s) a run's model time "
                f"still moved by {change:.2e} s (tolerance {tol_s:.1e} s); raise n_iter or "
                "tol_s, or check runs whose offsets keep moving"
            ),
            stacklevel=4,
        )
    return _Registration(
        offsets, scales, history, ref, bool(converged), rounds, float(change), clamped
    )


def _joint_step(step: np.ndarray, counts: np.ndarray, ref: int) -> np.ndarray:
    """The rounds' joint correction from each run's own (2, R) step against its model.

    Run r's model without it is the others' samples, so it sits at their count-weighted mean
    error: r's own step only removes its error relative to that mean (c = -(I - A) e with
    A[r, j] = n_j / sum_{k != r} n_k), and alone would shrink the errors by (R - 2) / (R - 1)
    a round. Solving for e (the reference's error is 0 by the gauge) gives every run its whole
    correction at once; what is left is the model's non-linearity.
    """
    R = counts.shape[0]
    free = np.array([r for r in range(R) if r != ref])
    if free.shape[0] == 0:
        return step
    A = np.tile(counts, (R, 1))
    np.fill_diagonal(A, 0.0)
    A /= A.sum(1, keepdims=True)
    system = np.eye(free.shape[0]) - A[np.ix_(free, free)]
    out = np.zeros_like(step)
    out[:, free] = np.linalg.solve(system, step[:, free].T).T
    return out


def _round_models(
    runs: list[_Run], offsets: np.ndarray, scales: np.ndarray, params: dict, active: np.ndarray
) -> list[SmoothingSpline]:
    """Per run r, the model of every other active run (active (R,) bool) at the current
    registration (docs/method.md §4).

    Each run is reduced once to moments on common cells of the model axis (`_ROUND_CELL_S`);
    the model without r fits the two-point reduction of the other runs' summed moments, so a
    round costs one pass over the samples and R fits on a few thousand knots.
    """
    times = [float(k) * r.t + float(o) for r, o, k in zip(runs, offsets, scales, strict=True)]
    lo = min(float(s.min()) for s in times)
    hi = max(float(s.max()) for s in times)
    K = int(min(_ROUND_MAX_CELLS, max(params["order"] + 2, math.ceil((hi - lo) / _ROUND_CELL_S))))
    width = max((hi - lo) / K, 1e-12)
    dev = runs[0].t.device
    centre = lo + width * (torch.arange(K, dtype=torch.float64, device=dev) + 0.5)
    zero = torch.zeros(runs[0].Y.shape[1], dtype=torch.float64, device=dev)
    parts = []
    for run, s in zip(runs, times, strict=True):
        index = ((s - lo) / width).floor().long().clamp(0, K - 1)
        Y = torch.where(run.w > 0, run.Y, 0.0)
        parts.append(cell_moments(s, Y, run.w, index, centre, width, zero, scatter=False))
    models = []
    for r in range(len(runs)):
        chosen = [p for j, p in enumerate(parts) if j != r and active[j]]
        others = two_point_knots(sum_moments(chosen))
        models.append(SmoothingSpline(**params).fit(others.knots, others.Y, others.W))
    return models


def _fittable(run: _Run, cells: int, order: int, index: int) -> torch.Tensor:
    """(C,) bool: channels with samples in more than `order` of the run's binned knots (what a
    fit on `cells` cells needs). RegistrationError where there is none."""
    binned = bin_samples(run.t, run.Y, run.w, cells, scatter=False)
    usable = (binned.W > 0).sum(0) > order
    if not bool(usable.any()):
        raise RegistrationError(
            f"runs[{index}], the longest run, has no channel with samples at more than {order} "
            "distinct times; it cannot be the reference of the registration"
        )
    return usable


def _best_channels(
    spline: SmoothingSpline, t: torch.Tensor, Z: torch.Tensor, count: int
) -> torch.Tensor:
    """Indices of the `count` channels of Z (N, C) whose variance the fit explains best."""
    seen = ~torch.isnan(Z)
    resid = torch.where(seen, Z - spline.predict(t), 0.0)
    centred = torch.where(seen, Z - torch.nanmean(Z, 0), 0.0)
    explained = 1.0 - (resid**2).sum(0) / torch.clamp((centred**2).sum(0), min=1e-300)
    return torch.argsort(explained, descending=True)[:count]


def _scaled(run: _Run, scale: torch.Tensor) -> _Run:
    return _Run(t=run.t, Y=run.Y / scale, w=run.w)


@compute_threads()
def fit_runs(
    runs: Sequence[tuple[Any, Any]],
    *,
    order: int = 2,
    rho: float | str | Any = "auto",
    knots: int | str | None = "auto",
    register: bool = True,
    max_offset_s: float = 0.5,
    time_scale: bool = False,
    n_iter: int = 8,
    tol_s: float = TOL_S,
    device: str | torch.device | None = None,
    method: str = "statespace",
    rho_floor: float | Any | None = None,
) -> RunsFit:
    """Fit one model to several runs, registering them in time.

    runs: sequence of (t (N_r,) s, Y (N_r, C)), NaN in Y = missing for that channel; each run
    has its own start, end and rate. order, rho, knots, device, method: as `SmoothingSpline`,
    for the final fit (rho refers to the model axis = the reference run's clock); rho_floor:
    as `SmoothingSpline`, for the final fit. register: estimate per-run offsets (else all 0).
    max_offset_s: largest offset of a run against the reference (the longest run), s: the
    coarse search range and the clamp. time_scale: also estimate a per-run time scale
    (Gauss-Newton only). n_iter: most refine rounds; tol_s: they stop once no run's model
    time moves by more than this (s); otherwise a RegistrationWarning, and `converged_` False.

    The rounds use standardised channels, one shared rho (GCV on the reference), beyond 12
    channels the 12 that the reference's fit explains best, and leave-one-run-out models on
    ~4 ms cells; only the final fit uses the caller's rho, knots and every channel. Raises
    RegistrationError for a run with under 4 samples or one that cannot overlap the model by
    half its samples within +-max_offset_s.
    """
    n_channels = check_runs(runs)
    dev = resolve_device(device)
    data = [_as_run(t, Y, dev, f"runs[{r}]") for r, (t, Y) in enumerate(runs)]
    params = {"order": order, "rho": rho, "knots": knots, "device": dev, "method": method}
    R = len(data)
    stacked = torch.cat([torch.where(r.w > 0, r.Y, torch.nan) for r in data])
    channel_scale = torch.nan_to_num(
        torch.sqrt(torch.nanmean((stacked - torch.nanmean(stacked, 0)) ** 2, 0)), nan=1.0
    )
    del stacked
    channel_scale = torch.where(channel_scale > 0, channel_scale, 1.0).reshape(n_channels)
    reg = _Registration(
        np.zeros(R), np.ones(R), [], reference_run(data), True, 0, 0.0, np.zeros(R, dtype=bool)
    )
    if register and R > 1:
        reg = _register_all(data, channel_scale, params, max_offset_s, time_scale, n_iter, tol_s)
    spline = _pooled_fit(data, reg.offsets, reg.scales, {**params, "rho_floor": rho_floor})
    return RunsFit(
        spline=spline,
        offsets_=reg.offsets,
        scales_=reg.scales,
        channel_scale_=channel_scale.cpu().numpy(),
        max_offset_s=float(max_offset_s),
        time_scale=bool(time_scale),
        history_=reg.history,
        reference_=reg.reference,
        converged_=reg.converged,
        rounds_=reg.rounds,
        change_s_=reg.change_s,
        tol_s=float(tol_s),
        clamped_=reg.clamped,
    )
