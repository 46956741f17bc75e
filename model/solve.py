"""Batched solve of the corrected, bordered system of eq. 18 on M knots, for C channels.

With `D = diag(W)` (summed weights per knot) docs/method.md §2.4 gives

    [[G + rho D^-1, T], [T^T, 0]] [tau; beta] = [alpha; 0].

Substituting `tau = S sigma` with `S = D^(1/2)` makes it `(S G S + rho I) sigma + S T beta
= S alpha`, `(S T)^T sigma = 0`, which also holds for zero weights (sigma = 0 there). A QR
factorisation `S T = Q [R; 0]` projects out the null space: with `Q^T S G S Q = [[K11, K12],
[K21, K22]]` and `Q^T S alpha = [b1; b2]`,

    (K22 + rho I) gamma = b2,   sigma = Q [0; gamma],   R beta = b1 - K12 gamma.

K22 is symmetric positive semi-definite and shared by every channel with the same weights, so
one eigendecomposition `K22 = V diag(lam) V^T` solves every channel and every candidate rho
in O(M^2) (docs/method.md §2.6). This also gives generalised cross-validation for free: the
weighted residual is `S (alpha - r) = rho sigma`, so `RSS(rho) = rho^2 sum z^2 / (lam + rho)^2`
with `z = V^T b2`, and `trace(hat) = n + sum lam / (lam + rho)`.

Channels that share weights are solved together; weight groups are a batch of systems.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

#: Fixed-rho groups with at most this many distinct rho values use batched Cholesky;
#: more distinct values make one eigendecomposition cheaper.
_MAX_CHOLESKY_RHOS = 4

#: Memory for one batch of projected weight-group systems (U, M, M), in bytes.
_BATCH_BYTES = 1 << 29

#: Coarse GCV grid (decades around the spectrum) and the refinement between its neighbours.
_GCV_COARSE = 57
_GCV_FINE = 41


@dataclass(frozen=True)
class GcvStats:
    """Per-channel data that the binned GCV needs beyond the binned system.

    n_raw: (C,) number of raw samples with positive weight; rss_within: (C,) weighted scatter of
    the raw samples that no spline through the knots can remove (0 on the exact path).
    """

    n_raw: torch.Tensor
    rss_within: torch.Tensor


@dataclass(frozen=True)
class Solution:
    """tau: (M, C), beta: (n, C), rho: (C,), gcv: (C,) score at the chosen rho (NaN if fixed),
    at_edge: (C,) bool, True where the coarse GCV minimum is the first or last grid point."""

    tau: torch.Tensor
    beta: torch.Tensor
    rho: torch.Tensor
    gcv: torch.Tensor
    at_edge: torch.Tensor


def weight_groups(W: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Group channels by identical weight columns: W (M, C) -> (unique (M, U), inverse (C,))."""
    unique, inverse = torch.unique(W.T, dim=0, return_inverse=True)
    return unique.T.contiguous(), inverse


def _project(
    G: torch.Tensor, T: torch.Tensor, S: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """QR of `S T` and the projected `Q^T S G S Q` for a batch of weight vectors S (U, M)."""
    K = S[:, :, None] * G[None] * S[:, None, :]
    qr, tau_h = torch.geqrf(S[:, :, None] * T[None])
    P = torch.ormqr(qr, tau_h, K, left=True, transpose=True)
    P = torch.ormqr(qr, tau_h, P, left=False, transpose=False)
    return qr, tau_h, 0.5 * (P + P.transpose(1, 2))


def _gcv_choose(
    lam: torch.Tensor, z: torch.Tensor, n: int, stats: GcvStats
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per channel rho minimising GCV: lam (K,), z (K, C) -> (rho, score, at_edge), (C,) each."""
    lam = torch.clamp(lam, min=0.0)
    top = float(lam.max().clamp(min=1e-300))
    z2 = z * z
    n_raw = stats.n_raw.to(lam.dtype)

    def score(rho: torch.Tensor) -> torch.Tensor:  # rho (G, C) -> (G, C)
        frac = rho[:, None, :] / (lam[None, :, None] + rho[:, None, :])  # (G, K, C)
        rss = (frac * frac * z2[None]).sum(1) + stats.rss_within[None]
        dof = n + (1.0 - frac).sum(1)
        return n_raw * rss / torch.clamp(n_raw - dof, min=1e-12) ** 2

    exps = torch.linspace(-15.0, 1.0, _GCV_COARSE, dtype=lam.dtype, device=lam.device)
    grid = (top * 10.0**exps)[:, None].expand(-1, z.shape[1])
    coarse = score(grid)
    best = coarse.argmin(0)
    at_edge = (best == 0) | (best == _GCV_COARSE - 1)
    step = float(exps[1] - exps[0])
    centre = exps[best]  # (C,)
    offsets = torch.linspace(-step, step, _GCV_FINE, dtype=lam.dtype, device=lam.device)
    fine_grid = top * 10.0 ** (centre[None, :] + offsets[:, None])
    fine = score(fine_grid)
    idx = fine.argmin(0)
    cols = torch.arange(z.shape[1], device=lam.device)
    return fine_grid[idx, cols], fine[idx, cols], at_edge


def solve_bordered(
    G: torch.Tensor,
    T: torch.Tensor,
    W: torch.Tensor,
    Y: torch.Tensor,
    rho: torch.Tensor | None,
    stats: GcvStats | None = None,
) -> Solution:
    """Solve eq. 18 (corrected, bordered) for every channel.

    G: (M, M) Gramian on the knots; T: (M, n) null-space basis; W: (M, C) summed weights;
    Y: (M, C) weighted-mean values; rho: (C,) fixed smoothing, or None to choose it per channel
    by GCV (then `stats` is required). Returns tau (M, C), beta (n, C), rho (C,), gcv (C,).
    """
    M, n = T.shape
    C = Y.shape[1]
    dtype, device = G.dtype, G.device
    tau = torch.zeros((M, C), dtype=dtype, device=device)
    beta = torch.zeros((n, C), dtype=dtype, device=device)
    rho_out = torch.empty(C, dtype=dtype, device=device)
    gcv = torch.full((C,), float("nan"), dtype=dtype, device=device)
    at_edge = torch.zeros(C, dtype=torch.bool, device=device)
    groups, inverse = weight_groups(W)
    S_all = torch.sqrt(groups.T)  # (U, M)
    chunk = max(1, _BATCH_BYTES // (8 * M * M))
    for first in range(0, S_all.shape[0], chunk):
        qr, tau_h, P = _project(G, T, S_all[first : first + chunk])
        for local in range(qr.shape[0]):
            cols = torch.nonzero(inverse == first + local).flatten()
            sub_rho = None if rho is None else rho[cols]
            sub_stats = None
            if stats is not None:
                sub_stats = GcvStats(stats.n_raw[cols], stats.rss_within[cols])
            S = S_all[first + local]
            part = _solve_group(
                qr[local], tau_h[local], P[local], S, Y[:, cols], sub_rho, sub_stats
            )
            tau[:, cols], beta[:, cols], rho_out[cols], gcv[cols], at_edge[cols] = part
    return Solution(tau=tau, beta=beta, rho=rho_out, gcv=gcv, at_edge=at_edge)


def _solve_group(
    qr: torch.Tensor,
    tau_h: torch.Tensor,
    P: torch.Tensor,
    S: torch.Tensor,
    Y: torch.Tensor,
    rho: torch.Tensor | None,
    stats: GcvStats | None,
) -> tuple[torch.Tensor, ...]:
    """One weight group: Householder QR (qr, tau_h), projected P (M, M), S (M,), Y (M, Cg).
    Returns (tau, beta, rho, gcv, at_edge)."""
    n = qr.shape[1]
    dtype, device = P.dtype, P.device
    rhs = torch.ormqr(qr, tau_h, S[:, None] * Y, left=True, transpose=True)
    b1, b2 = rhs[:n], rhs[n:]
    K22, K12 = P[n:, n:], P[:n, n:]
    gcv = torch.full((Y.shape[1],), float("nan"), dtype=dtype, device=device)
    at_edge = torch.zeros(Y.shape[1], dtype=torch.bool, device=device)
    if rho is None:
        lam, V = torch.linalg.eigh(K22)
        z = V.T @ b2
        rho, gcv, at_edge = _gcv_choose(lam, z, n, stats)
        gamma = V @ (z / (torch.clamp(lam, min=0.0)[:, None] + rho[None, :]))
    else:
        gamma = _solve_fixed(K22, b2, rho)
    R = torch.triu(qr[:n, :n])
    beta = torch.linalg.solve_triangular(R, b1 - K12 @ gamma, upper=True)
    sigma = torch.cat([torch.zeros((n, Y.shape[1]), dtype=dtype, device=device), gamma])
    sigma = torch.ormqr(qr, tau_h, sigma, left=True, transpose=False)
    return S[:, None] * sigma, beta, rho, gcv, at_edge


def _solve_fixed(K22: torch.Tensor, b2: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
    """Solve `(K22 + rho_c I) gamma_c = b2_c` for each channel c: b2 (K, C) -> (K, C)."""
    values, which = torch.unique(rho, return_inverse=True)
    eye = torch.eye(K22.shape[0], dtype=K22.dtype, device=K22.device)
    if values.shape[0] > _MAX_CHOLESKY_RHOS:
        lam, V = torch.linalg.eigh(K22)
        return V @ ((V.T @ b2) / (torch.clamp(lam, min=0.0)[:, None] + rho[None, :]))
    L = torch.linalg.cholesky(K22[None] + values[:, None, None] * eye[None])
    gamma = torch.empty_like(b2)
    for u in range(values.shape[0]):
        cols = torch.nonzero(which == u).flatten()
        gamma[:, cols] = torch.cholesky_solve(b2[:, cols], L[u])
    return gamma
