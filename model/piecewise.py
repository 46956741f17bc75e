"""Piecewise-cubic form of the order-2 integrator spline, for O(log M) evaluation.

For n = 2 and a = 0 the fit `r(t) = sum_j tau_j K(t, s_j) + beta_0 + beta_1 t` is a natural
cubic spline with knots s_j (docs/method.md §2.5): `K(., s_j)` is cubic left of s_j and linear
right of it. Its values f_j and second derivatives `f''_j = sum_{l > j} tau_l (s_l - s_j)` at
the knots fix every piece in closed form; outside [s_0, s_{M-1}] it continues as a straight
line (the natural boundary conditions, `f'' = 0` at both ends).
"""

from __future__ import annotations

import torch

#: Query points evaluated per chunk (bounds the (P, 4, C) gather).
_CHUNK = 1 << 14


def cubic_coefficients(
    knots: torch.Tensor, tau: torch.Tensor, beta: torch.Tensor, G: torch.Tensor
) -> torch.Tensor:
    """Coefficients of every piece, with the two straight extrapolation pieces included.

    knots (M,) s from the origin, tau (M, C), beta (2, C), G (M, M) the Gramian on the knots
    -> (M + 1, 4, C): piece 0 is the line left of s_0 (anchored at s_0), piece k (1..M-1) the
    cubic on [s_{k-1}, s_k] (anchored at s_{k-1}), piece M the line right of s_{M-1}; on each,
    r = c0 + c1 h + c2 h^2 + c3 h^3 with h = t - anchor.
    """
    f = G @ tau + beta[0:1] + knots[:, None] * beta[1:2]
    # Suffix sums: f''_j = sum_{l >= j} tau_l s_l - s_j sum_{l >= j} tau_l.
    suffix_ts = torch.flip(torch.cumsum(torch.flip(tau * knots[:, None], [0]), 0), [0])
    suffix_t = torch.flip(torch.cumsum(torch.flip(tau, [0]), 0), [0])
    f2 = suffix_ts - knots[:, None] * suffix_t
    f2[0] = 0.0  # natural end conditions hold exactly (T^T tau = 0); drop rounding
    f2[-1] = 0.0
    h = (knots[1:] - knots[:-1])[:, None]
    c0 = f[:-1]
    c1 = (f[1:] - f[:-1]) / h - h * (2.0 * f2[:-1] + f2[1:]) / 6.0
    c2 = f2[:-1] / 2.0
    c3 = (f2[1:] - f2[:-1]) / (6.0 * h)
    hl = h[-1]
    end_slope = c1[-1] + hl * (2.0 * c2[-1] + 3.0 * hl * c3[-1])
    zero = torch.zeros_like(f[:1])
    left = torch.stack([f[:1], c1[:1], zero, zero], dim=1)
    right = torch.stack([f[-1:], end_slope[None], zero, zero], dim=1)
    inner = torch.stack([c0, c1, c2, c3], dim=1)
    return torch.cat([left, inner, right], dim=0)


def _derivative_table(coef: torch.Tensor, derivative: int) -> torch.Tensor:
    """Polynomial coefficients of the k-th derivative of every piece: (P, 4, C) -> same."""
    c = coef
    for _ in range(derivative):
        c = torch.stack([c[:, 1], 2.0 * c[:, 2], 3.0 * c[:, 3], torch.zeros_like(c[:, 3])], dim=1)
    return c


def anchors(knots: torch.Tensor) -> torch.Tensor:
    """Anchor of every piece of `cubic_coefficients`: knots (M,) -> (M + 1,)."""
    return torch.cat([knots[:1], knots])


def evaluate_cubic(
    knots: torch.Tensor, coef: torch.Tensor, t: torch.Tensor, derivatives: tuple[int, ...]
) -> list[torch.Tensor]:
    """Evaluate the pieces' derivatives (each 0..3) at t (P,) s from the origin -> [(P, C)].

    One binary search per point, shared by all derivatives, then Horner: O(log M) per point.
    """
    tables = [_derivative_table(coef, k) for k in derivatives]
    anchor = anchors(knots)
    outs = [
        torch.empty((t.shape[0], coef.shape[2]), dtype=coef.dtype, device=coef.device)
        for _ in derivatives
    ]
    for start in range(0, t.shape[0], _CHUNK):
        tc = t[start : start + _CHUNK].contiguous()
        idx = torch.searchsorted(knots, tc, right=True)
        h = (tc - anchor[idx])[:, None]
        for out, table in zip(outs, tables, strict=True):
            c = table[idx]  # (P, 4, C)
            out[start : start + tc.shape[0]] = c[:, 0] + h * (c[:, 1] + h * (c[:, 2] + h * c[:, 3]))
    return outs
