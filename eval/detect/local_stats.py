"""The local residual distribution around the model curve (docs/method.md §5.4).

Every training sample is projected once; its residual e = alpha - r(s) lands in a cell of a
uniform grid of model time s. Per run, per cell and per group we keep sufficient statistics
(weights, sums, pairwise sums of products, with pairwise presence so that missing channels are
handled exactly); a window of +-bandwidth around a node is then a difference of cumulative sums
(the "sorted prefix sums" of docs/method.md §5.4, on a grid so that scoring is one lookup per
sample). Keeping them per run makes leave-one-run-out a subtraction and lets us count the runs that
actually contribute to each window.

Degenerate covariances (all runs agree, joint limits, d >= runs) are guarded by shrinkage towards
the diagonal and a variance floor per channel. The sample threshold is the predictive (Hotelling)
quantile `(n+1)(n-1)d / (n(n-d)) F_{d,n-d}(1-beta)` with n the contributing runs (eq. 23 with
the correction of docs/method.md §5.5 and §3: the plain chi-square is badly miscalibrated for
~10 runs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy import special, stats

#: Samples binned per step (bounds the temporaries at a few tens of MB).
_CHUNK = 20_000

__all__ = [
    "CellSums",
    "LocalStats",
    "cell_sums",
    "hotelling_quantile",
    "local_stats",
    "predictive_score",
]


@dataclass(frozen=True)
class CellSums:
    """Per-run sufficient statistics of residuals on a grid of model time.

    s0, h: first cell centre and spacing, seconds. w: (R, K, G, d, d) summed weights of samples
    where channels a and b are both present (diagonal: channel a present). e1: (R, K, G, d) summed
    weighted residuals. e2: (R, K, G, d, d) summed weighted products of residuals.
    """

    s0: float
    h: float
    w: torch.Tensor
    e1: torch.Tensor
    e2: torch.Tensor


@dataclass(frozen=True)
class LocalStats:
    """Residual distribution at each grid node, per group.

    s0, h: first node and spacing, seconds. mean: (K, G, d). cov: (K, G, d, d) after shrinkage
    and floors. precision: (K, G, d, d) its inverse. n_runs: (K, G) runs with samples in the
    window. n_total: runs the statistics were built from.
    """

    s0: float
    h: float
    mean: torch.Tensor
    cov: torch.Tensor
    precision: torch.Tensor
    n_runs: torch.Tensor
    n_total: int

    def to(self, device: torch.device | str | None) -> LocalStats:
        """The same statistics with their tensors on `device`."""
        return LocalStats(
            self.s0,
            self.h,
            self.mean.to(device),
            self.cov.to(device),
            self.precision.to(device),
            self.n_runs.to(device),
            self.n_total,
        )

    def node(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Nearest node index of model times `s` (any shape) and whether s is on the grid."""
        K = self.mean.shape[0]
        x = ((s - self.s0) / self.h).round()
        inside = (x >= 0) & (x <= K - 1)
        return x.clamp(0, K - 1).long(), inside


def cell_sums(
    s: torch.Tensor,
    e: torch.Tensor,
    run: torch.Tensor,
    weight: torch.Tensor,
    *,
    n_runs: int,
    s0: float,
    h: float,
    n_cells: int,
) -> CellSums:
    """Bin projected residuals into per-run cells.

    s: (N, G) projected model time, seconds. e: (N, G, d) residuals, NaN = missing. run: (N,)
    run index in [0, n_runs). weight: (N,) sample weight (seconds of run the sample stands for).
    """
    N, G, d = e.shape
    acc = torch.zeros(n_runs * n_cells * G, 2 * d * d + d, dtype=torch.float64)
    groups = torch.arange(G)[None, :]
    for a in range(0, N, _CHUNK):
        sb, eb, rb, wb = (
            s[a : a + _CHUNK],
            e[a : a + _CHUNK],
            run[a : a + _CHUNK],
            weight[a : a + _CHUNK],
        )
        n = sb.shape[0]
        cell = ((sb - s0) / h).round().long()
        ok = (cell >= 0) & (cell < n_cells)
        present = ~torch.isnan(eb) & ok[..., None]
        e0 = torch.where(present, eb, torch.zeros_like(eb))
        p = present.to(torch.float64) * wb[:, None, None]
        pair_w = p[..., :, None] * present[..., None, :].to(torch.float64)  # (n, G, d, d)
        e1 = p * e0
        e2 = pair_w * e0[..., :, None] * e0[..., None, :]
        flat = (rb[:, None] * n_cells + cell.clamp(0, n_cells - 1)) * G + groups
        q = torch.cat(
            [pair_w.reshape(n * G, d * d), e1.reshape(n * G, d), e2.reshape(n * G, d * d)], 1
        )
        acc.index_add_(0, flat.reshape(-1), q)
    acc = acc.reshape(n_runs, n_cells, G, -1)
    return CellSums(
        s0,
        h,
        acc[..., : d * d].reshape(n_runs, n_cells, G, d, d),
        acc[..., d * d : d * d + d],
        acc[..., d * d + d :].reshape(n_runs, n_cells, G, d, d),
    )


def _window(x: torch.Tensor, half: int) -> torch.Tensor:
    """Sum of x over cells [k - half, k + half] along dim 0 (cumulative-sum difference)."""
    K = x.shape[0]
    cs = torch.cat([torch.zeros_like(x[:1]), x.cumsum(0)], 0)
    hi = torch.arange(K) + half + 1
    lo = torch.arange(K) - half
    return cs[hi.clamp(max=K)] - cs[lo.clamp(min=0)]


def local_stats(
    sums: CellSums,
    *,
    bandwidth_s: float,
    shrinkage: float,
    floor: torch.Tensor,
    exclude: int | None = None,
) -> LocalStats:
    """Mean, covariance and run support of residuals around every grid node.

    bandwidth_s: half-width of the window, seconds. shrinkage: lambda in
    (1 - lambda) S + lambda diag(S). floor: (G, d) variance floor per channel (standardised
    units squared). exclude: a run index left out (leave-one-run-out), or None.
    """
    w, e1, e2 = sums.w, sums.e1, sums.e2
    R = w.shape[0]
    keep = torch.ones(R, dtype=torch.bool)
    if exclude is not None:
        keep[exclude] = False
    half = max(round(bandwidth_s / sums.h), 0)
    W = _window(w[keep].sum(0), half)  # (K, G, d, d)
    E1 = _window(e1[keep].sum(0), half)  # (K, G, d)
    E2 = _window(e2[keep].sum(0), half)
    diag_w = torch.diagonal(W, dim1=-2, dim2=-1)  # (K, G, d)
    mean = torch.where(diag_w > 0, E1 / diag_w.clamp(min=1e-300), torch.zeros_like(E1))
    second = torch.where(W > 0, E2 / W.clamp(min=1e-300), torch.zeros_like(E2))
    S = second - mean[..., :, None] * mean[..., None, :]
    S = torch.where(W > 0, S, torch.zeros_like(S))
    d = S.shape[-1]
    eye = torch.eye(d, dtype=torch.float64)
    diag = torch.diagonal(S, dim1=-2, dim2=-1).clamp(min=0.0)
    var = torch.maximum(diag, floor[None].expand_as(diag))
    # Shrink the correlation (not the variances) so the floor is never shrunk away.
    sd_raw = diag.clamp(min=1e-300).sqrt()
    corr = S / (sd_raw[..., :, None] * sd_raw[..., None, :])
    corr = torch.where(torch.isfinite(corr), corr, torch.zeros_like(corr)).clamp(-1.0, 1.0)
    corr = (1.0 - shrinkage) * corr * (1 - eye) + eye
    sd = var.sqrt()
    cov = corr * sd[..., :, None] * sd[..., None, :]
    precision = torch.linalg.inv(cov)
    # A run supports a node when it has samples in the node's window (in any channel).
    per_run = _window(diag_w_runs(w[keep]).permute(1, 0, 2), half)  # (K, R', G)
    n_runs = (per_run > 0).sum(1)
    return LocalStats(sums.s0, sums.h, mean, cov, precision, n_runs, int(keep.sum()))


def diag_w_runs(w: torch.Tensor) -> torch.Tensor:
    """(R, K, G) summed sample weight per run, cell and group (any channel present)."""
    return torch.diagonal(w, dim1=-2, dim2=-1).amax(-1)


def hotelling_quantile(n: np.ndarray | int, d: np.ndarray | int, beta: float) -> np.ndarray:
    """Predictive quantile of the squared Mahalanobis distance of a new observation.

    With mean and covariance estimated from n observations in d dimensions, a new one satisfies
    (n (n - d)) / ((n + 1)(n - 1) d) D^2 ~ F(d, n - d), so the (1 - beta) quantile of D^2 is
    (n+1)(n-1)d / (n(n-d)) F_{d,n-d}(1 - beta). Infinite where n <= d (no judgement possible).
    """
    n_arr = np.asarray(n, dtype=np.float64)
    d_arr = np.asarray(d, dtype=np.float64)
    n_arr, d_arr = np.broadcast_arrays(n_arr, d_arr)
    out = np.full(n_arr.shape, np.inf)
    ok = (n_arr > d_arr) & (d_arr > 0)
    nn, dd = n_arr[ok], d_arr[ok]
    out[ok] = (nn + 1) * (nn - 1) * dd / (nn * (nn - dd)) * stats.f.ppf(1.0 - beta, dd, nn - dd)
    return out


def predictive_score(d2: np.ndarray, n: np.ndarray, d: np.ndarray, beta: float) -> np.ndarray:
    """Sample score log(p) / log(beta) from the predictive tail probability p of D^2.

    p = P(F_{d,n-d} > D^2 n (n - d) / ((n + 1)(n - 1) d)) (the distribution behind
    `hotelling_quantile`), so score > 1 exactly when D^2 exceeds the predictive (1 - beta)
    quantile. Unlike D^2 / quantile, the score's null distribution does not depend on n (p is
    uniform for every n), so run statistics of models with different numbers of runs (the
    leave-one-run-out models have one fewer) are on the same scale. NaN where n <= d.
    d2, n, d: arrays of one shape (n, d as counts).
    """
    n = n.astype(np.float64)
    d = d.astype(np.float64)
    ok = (n > d) & (d > 0) & np.isfinite(d2)
    out = np.full(d2.shape, np.nan)
    nn, dd = n[ok], d[ok]
    x = d2[ok] * nn * (nn - dd) / ((nn + 1) * (nn - 1) * dd)
    p = special.fdtrc(dd, nn - dd, np.maximum(x, 0.0))
    out[ok] = -np.log(np.maximum(p, 1e-300)) / -np.log(beta)
    return out
