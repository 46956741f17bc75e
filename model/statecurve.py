"""The state-space spline between and beyond its knots (docs/method.md §2.9).

A fit by the state-space smoother (`model.statespace`) is stored as the smoothed states
x_k (the spline's value and first n-1 derivatives at knot k) and the costates lambda_k of the
intervals [s_k, s_{k+1}]. Given both ends, the path in between does not depend on the data, so
the spline there is the mean of the bridge:

    x(t) = Phi(tau) x_k + Q(tau) mu(t),   mu(t) = Phi(h_k - tau)^T lambda_k,   tau = t - s_k,

with the control `u(t) = B^T mu(t)`; it is exact for the spline (for order 2 a cubic, for
integrators a polynomial of degree 2n-1 per interval). Outside the knots the control is 0 and
the spline continues as the null-space solution `x(t) = Phi(t - s) x` from the nearest end.
Derivatives: `r^(d) = C A^d x` for d < n, and for n <= d <= 2n-1
`r^(d) = C A^d x + sum_{i <= d-n} (C A^(d-1-i) B) (-1)^i (A^i B)^T mu`.
"""

from __future__ import annotations

import torch

from trajcheck.model.gramian import companion
from trajcheck.model.statespace import transitions

#: Query points evaluated per chunk (bounds the (P, n, C) gathers).
_CHUNK = 1 << 14


def _locate(
    knots: torch.Tensor, t: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(knot index k (P,), tau = t - s_k (P,), inner (P,) bool: inside [s_0, s_{M-1}))."""
    M = knots.shape[0]
    k = torch.searchsorted(knots, t.contiguous(), right=True) - 1
    inner = (k >= 0) & (k < M - 1)
    k = k.clamp(0, M - 1)
    return k, t - knots[k], inner


def _bridge(
    knots: torch.Tensor,
    states: torch.Tensor,
    costates: torch.Tensor,
    A: torch.Tensor | None,
    t: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """State x(t) and costate mu(t) at t (P,) s: each (P, n, C)."""
    n = states.shape[1]
    k, tau, inner = _locate(knots, t)
    h = torch.cat([knots[1:] - knots[:-1], knots.new_zeros(1)])[k]
    rest = torch.where(inner, h - tau, 0.0)
    Phi_t, _ = transitions(A, n, tau)
    _, Q_t = transitions(A, n, torch.where(inner, tau, 0.0))
    Phi_r, _ = transitions(A, n, rest)
    lam = costates[k] * inner[:, None, None]
    mu = torch.einsum("pji,pjc->pic", Phi_r, lam)
    x = torch.einsum("pij,pjc->pic", Phi_t, states[k]) + torch.einsum("pij,pjc->pic", Q_t, mu)
    return x, mu


def _derivative(x: torch.Tensor, mu: torch.Tensor, Ac: torch.Tensor, d: int) -> torch.Tensor:
    """r^(d) from the state and costate (module docstring): (P, n, C) -> (P, C)."""
    n = Ac.shape[0]
    power = torch.linalg.matrix_power
    out = torch.einsum("j,pjc->pc", power(Ac, d)[0], x)
    for i in range(d - n + 1):
        gain = float(power(Ac, d - 1 - i)[0, n - 1]) * (-1.0) ** i
        out = out + gain * torch.einsum("j,pjc->pc", power(Ac, i)[:, n - 1], mu)
    return out


def evaluate_states(
    knots: torch.Tensor,
    states: torch.Tensor,
    costates: torch.Tensor,
    A: torch.Tensor | None,
    t: torch.Tensor,
    derivatives: tuple[int, ...],
) -> list[torch.Tensor]:
    """Derivatives (each 0..2n-1) of the spline at t (P,) s -> [(P, C)].

    knots (M,) s, states and costates (M, n, C) as `statespace.solve_statespace` returns
    them (knots and t on one axis, any origin); A: (n, n) companion matrix or None for a
    chain of integrators. O(log M) per point (one binary search, then n x n algebra).
    """
    n, C = states.shape[1], states.shape[2]
    Ac = A if A is not None else companion(torch.zeros(n, dtype=states.dtype, device=states.device))
    outs = [states.new_empty((t.shape[0], C)) for _ in derivatives]
    for start in range(0, t.shape[0], _CHUNK):
        part = t[start : start + _CHUNK]
        x, mu = _bridge(knots, states, costates, A, part)
        for out, d in zip(outs, derivatives, strict=True):
            out[start : start + part.shape[0]] = _derivative(x, mu, Ac, d)
    return outs
