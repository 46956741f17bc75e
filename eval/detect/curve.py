"""The model curve as the detector stores it: cubic Hermite pieces on a uniform time grid.

A fitted order-2 smoothing spline is piecewise cubic (docs/method.md §2.5, §5.1), so sampling
its value and slope on a fine uniform grid and joining the nodes with cubic Hermite pieces
reproduces it to O(h^4 r'''') between its own knots. That makes `r, r', r''` closed-form and O(1)
per point (the normal projection needs all three, docs/method.md §5.3) and keeps the detector
file independent of how the spline was fitted.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["GridCurve", "curve_grid", "horner", "piece", "sample_curve", "standardised_curve"]


@dataclass(frozen=True)
class GridCurve:
    """Values and slopes of C channels on a uniform grid of model time.

    s0: first node, seconds (model time). h: node spacing, seconds.
    value: (K, C) r at the nodes (standardised units). slope: (K, C) r' (units per second).
    """

    s0: float
    h: float
    value: torch.Tensor
    slope: torch.Tensor

    @property
    def s_end(self) -> float:
        """Last node, seconds."""
        return self.s0 + self.h * (self.value.shape[0] - 1)

    def to(self, device: torch.device | str | None) -> GridCurve:
        """The same curve with its tensors on `device`."""
        return GridCurve(self.s0, self.h, self.value.to(device), self.slope.to(device))

    def coefficients(self) -> torch.Tensor:
        """(K - 1, C, 4) cubic coefficients a0..a3 of each piece in u = (s - s_k) / h."""
        v0, v1 = self.value[:-1], self.value[1:]
        m0, m1 = self.slope[:-1] * self.h, self.slope[1:] * self.h
        a2 = -3 * v0 - 2 * m0 + 3 * v1 - m1
        a3 = 2 * v0 + m0 - 2 * v1 + m1
        return torch.stack([v0, m0, a2, a3], dim=-1)

    def evaluate(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """r, r', r'' at model times s: (...,) seconds -> three (..., C) tensors.

        Times outside the grid are clamped to its ends (the caller decides what support means).
        """
        coef = self.coefficients()
        k, u = piece(s, self.s0, self.h, coef.shape[0])
        a = coef.reshape(coef.shape[0], -1).index_select(0, k.reshape(-1))
        a = a.reshape(*k.shape, coef.shape[1], 4)
        return horner(a, u.unsqueeze(-1), self.h)


def piece(s: torch.Tensor, s0: float, h: float, n_pieces: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Piece index k (long) and local coordinate u in [0, 1] of times s on a uniform grid."""
    x = ((s - s0) / h).clamp(0.0, float(n_pieces))
    k = x.floor().clamp(max=n_pieces - 1)
    return k.long(), x - k


def horner(
    a: torch.Tensor, u: torch.Tensor, h: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Value, first and second derivative (per second) of cubics a (..., 4) at u (...)."""
    a0, a1, a2, a3 = a.unbind(-1)
    r = ((a3 * u + a2) * u + a1) * u + a0
    dr = ((3 * a3) * u + 2 * a2) * u + a1
    ddr = (6 * a3) * u + 2 * a2
    return r, dr / h, ddr / (h * h)


def curve_grid(s_start: float, s_end: float, h: float) -> torch.Tensor:
    """The nodes of a stored curve over [s_start, s_end] (seconds) at spacing h: (K,) s."""
    K = max(round((s_end - s_start) / h) + 1, 2)
    return s_start + h * torch.arange(K, dtype=torch.float64)


def standardised_curve(
    s0: float,
    h: float,
    value: torch.Tensor,
    slope: torch.Tensor,
    *,
    mean: torch.Tensor,
    scale: torch.Tensor,
) -> GridCurve:
    """A `GridCurve` (first node s0, spacing h, seconds) from raw values and slopes (K, C) at
    the nodes `curve_grid` gave; mean, scale (C,): value -> (value - mean) / scale."""
    value = torch.as_tensor(value, dtype=torch.float64)
    K = value.shape[0]
    value = value.reshape(K, -1).cpu()
    slope = torch.as_tensor(slope, dtype=torch.float64).reshape(K, -1).cpu()
    return GridCurve(float(s0), float(h), (value - mean.cpu()) / scale.cpu(), slope / scale.cpu())


def sample_curve(
    predict: object,
    s_start: float,
    s_end: float,
    h: float,
    *,
    mean: torch.Tensor,
    scale: torch.Tensor,
) -> GridCurve:
    """Sample a fitted spline onto a `GridCurve` in standardised units.

    predict: an object with `predict(t, derivative=k) -> (M, C)` (the model's SmoothingSpline).
    s_start, s_end: model-time span, seconds. h: node spacing, seconds.
    mean, scale: (C,) per-channel standardisation, value -> (value - mean) / scale.
    """
    grid = curve_grid(s_start, s_end, h)
    both = getattr(predict, "predict_derivatives", None)
    if both is not None:  # one search per node for both
        value, slope = both(grid, (0, 1))
    else:
        value = predict.predict(grid, derivative=0)  # type: ignore[attr-defined]
        slope = predict.predict(grid, derivative=1)  # type: ignore[attr-defined]
    return standardised_curve(s_start, h, value, slope, mean=mean, scale=scale)
