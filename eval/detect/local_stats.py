"""The local residual distribution around the model curve (docs/method.md §5.4, §5.5).

Every training sample is projected once; its residual e = alpha - r(s) lands in a cell of a
uniform grid of model time s. Per run, per cell and per group we keep sufficient statistics
(weights, sums, pairwise sums of products, with pairwise presence so that missing channels are
handled exactly); a window of +-bandwidth around a node is then a difference of cumulative sums
(on a grid, so that scoring is one lookup per sample). Keeping them per run makes
leave-one-run-out a subtraction and gives each run's own window mean.

What varies (docs/method.md §5.5): a run's residual near a node is its own offset b_r (run to
run) plus within-run scatter. From the per-run window means (n runs, n - 1 degrees of freedom)
we estimate the run-to-run covariance B, shrunk towards its diagonal with an intensity estimated
from the data (Schafer-Strimmer's Ledoit-Wolf-type estimate); from the scatter about each run's
own mean the within-run covariance W (many degrees of freedom). A new run's sample deviates from
the estimated mean by (1 + 1/n) B + W, the predictive covariance; its Wishart degrees of freedom
are approximated by the Nel-van der Merwe (multivariate Satterthwaite) formula, and the tail
probability of the squared Mahalanobis distance is that of Hotelling's T^2 with those degrees of
freedom (an F law). The covariance is made positive definite (eigenvalues clipped at the variance
floor), so a distance is never negative.

The F law assumes Gaussian run offsets; gait runs are not (late in a walk a few runs end in
another posture). So the tail is checked against the training runs themselves: every training
run, scored leave-one-out, gives per group the share of its samples below each tail
probability; `tail_table` turns these shares into a monotone map from the model's p to the
share of leave-one-out samples that were at least as extreme (a rank, as conformal p-values
are), and `calibrated_score` applies it (docs/method.md §5.5).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import torch
from scipy import special, stats

#: Samples binned per step (bounds the temporaries at ~60 MB for 31 groups of 3).
_CHUNK = 5_000

#: A distance below -this (rounding aside) is not a distance: its score is unknown, not 0.
_NEGATIVE_D2 = 1e-9

#: Tail probabilities at which the leave-one-out tail table is kept: 8 per decade (uniform in
#: log p), from 1 down to 1e-300, where p is floored: the leave-one-out samples of a gait group
#: reach far past the model's 1e-6 (a run ending in another posture), and a table that stopped
#: there put every alpha below its last share on the model's own tail (docs/method.md §5.5).
TAIL_KNOTS = 10.0 ** (-np.arange(2401) / 8.0)

__all__ = [
    "TAIL_KNOTS",
    "CellSums",
    "LocalStats",
    "calibrated_score",
    "cell_sums",
    "hotelling_quantile",
    "local_stats",
    "predictive_quantile",
    "predictive_score",
    "shrinkage_intensity",
    "tail_counts",
    "tail_table",
    "wishart_dof",
]


@dataclass(frozen=True)
class CellSums:
    """Per-run sufficient statistics of residuals on a grid of model time.

    s0, h: first cell centre and spacing, seconds. w: (R, K, G, d, d) summed weights of samples
    where channels a and b are both present (diagonal: channel a present). e1: (R, K, G, d) summed
    weighted residuals. e2: (R, K, G, d, d) summed weighted products of residuals.
    windows: each run's window moments by (run, half-width in cells), filled by `local_stats`
    (the full model's and every leave-one-out model's statistics take the same runs' windows).
    """

    s0: float
    h: float
    w: torch.Tensor
    e1: torch.Tensor
    e2: torch.Tensor
    windows: dict[tuple[int, int], _RunWindow] = field(
        default_factory=dict, repr=False, compare=False
    )


@dataclass(frozen=True)
class LocalStats:
    """Predictive residual distribution at each grid node, per group (docs/method.md §5.5).

    s0, h: first node and spacing, seconds. mean: (K, G, d) mean of the runs' window means.
    cov: (K, G, d, d) predictive covariance (1 + 1/n) B + W, positive definite, floored.
    precision: (K, G, d, d) its inverse. n_runs: (K, G) runs with samples in the window.
    n_total: runs the statistics were built from. dof: (K, G) effective Wishart degrees of
    freedom of cov (Nel-van der Merwe); dof_channel: (K, G, d) each channel's own (Satterthwaite);
    shrinkage: (K, G) the correlation shrinkage intensity of B used at each node. tail: (G, J)
    log of the calibrated tail probability at each of TAIL_KNOTS (`tail_table`; log TAIL_KNOTS
    = the model's p unchanged).
    """

    s0: float
    h: float
    mean: torch.Tensor
    cov: torch.Tensor
    precision: torch.Tensor
    n_runs: torch.Tensor
    n_total: int
    dof: torch.Tensor
    dof_channel: torch.Tensor
    shrinkage: torch.Tensor
    tail: torch.Tensor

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
            self.dof.to(device),
            self.dof_channel.to(device),
            self.shrinkage.to(device),
            self.tail.to(device),
        )

    def with_tail(self, tail: torch.Tensor) -> LocalStats:
        """The same statistics with the tail table `tail` (G, J) (`tail_table`)."""
        return replace(self, tail=tail.to(self.mean.device))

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


@dataclass(frozen=True)
class _RunMoments:
    """Window moments of the kept runs at every node (docs/method.md §5.4).

    means: (R', K, G, d) each run's window mean (0 where absent); present: (R', K, G, d) run has
    the channel in the window; within: (K, G, d, d) pooled within-run covariance; within_dof:
    (K, G) its degrees of freedom (occupied cells per run minus one, summed); n_runs: (K, G).
    """

    means: torch.Tensor
    present: torch.Tensor
    within: torch.Tensor
    within_dof: torch.Tensor
    n_runs: torch.Tensor


@dataclass(frozen=True)
class _RunWindow:
    """One run's moments in the window of every node (K, G, ...): mean (d), present (d),
    scatter about its own mean and pairwise weights (d, d), occupied cells minus one, and
    whether it has any."""

    mean: torch.Tensor
    present: torch.Tensor
    scatter: torch.Tensor
    pair_w: torch.Tensor
    dof: torch.Tensor
    occupied: torch.Tensor


def _run_window(sums: CellSums, r: int, half: int) -> _RunWindow:
    """Run r's window moments, computed once per (r, half) and kept in `sums.windows`."""
    key = (r, half)
    if key not in sums.windows:
        w = _window(sums.w[r], half)  # (K, G, d, d)
        e1 = _window(sums.e1[r], half)
        e2 = _window(sums.e2[r], half)
        wd = torch.diagonal(w, dim1=-2, dim2=-1)  # (K, G, d)
        m = torch.where(wd > 0, e1 / wd.clamp(min=1e-300), torch.zeros_like(e1))
        cells = _window((sums.w[r].diagonal(dim1=-2, dim2=-1).amax(-1) > 0).double(), half)
        sums.windows[key] = _RunWindow(
            m, wd > 0, e2 - w * m[..., :, None] * m[..., None, :], w,
            (cells - 1).clamp(min=0), (cells > 0).long(),
        )  # fmt: skip
    return sums.windows[key]


def _run_moments(sums: CellSums, keep: torch.Tensor, half: int) -> _RunMoments:
    """Per-run window means and the pooled within-run covariance of the runs in `keep`."""
    K, G, d = sums.e1.shape[1:]
    means, present = [], []
    scatter = torch.zeros(K, G, d, d, dtype=torch.float64)
    pair_w = torch.zeros(K, G, d, d, dtype=torch.float64)
    within_dof = torch.zeros(K, G, dtype=torch.float64)
    n_runs = torch.zeros(K, G, dtype=torch.long)
    for r in torch.nonzero(keep).flatten().tolist():
        win = _run_window(sums, r, half)
        scatter += win.scatter
        pair_w += win.pair_w
        within_dof += win.dof
        n_runs += win.occupied
        means.append(win.mean)
        present.append(win.present)
    within = torch.where(pair_w > 0, scatter / pair_w.clamp(min=1e-300), torch.zeros_like(scatter))
    return _RunMoments(
        torch.stack(means) if means else torch.zeros(0, K, G, d, dtype=torch.float64),
        torch.stack(present) if present else torch.zeros(0, K, G, d, dtype=torch.bool),
        within,
        within_dof,
        n_runs,
    )


def _between(means: torch.Tensor, present: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean (K, G, d) of the run means and their covariance B (K, G, d, d), pairwise present.

    means, present: (R, K, G, d). B_ab = sum over runs with a and b of (m_a - mu_a)(m_b - mu_b),
    over (n_ab - 1); 0 where fewer than 2 runs have both.
    """
    p = present.double()
    n_a = p.sum(0)
    mu = (means * p).sum(0) / n_a.clamp(min=1)
    dev = (means - mu) * p
    n_ab = torch.einsum("rkga,rkgb->kgab", p, p)
    cross = torch.einsum("rkga,rkgb->kgab", dev, dev)
    B = torch.where(n_ab > 1, cross / (n_ab - 1).clamp(min=1), torch.zeros_like(cross))
    return mu, B


def shrinkage_intensity(
    means: torch.Tensor, present: torch.Tensor, mu: torch.Tensor
) -> torch.Tensor:
    """(K, G) data-driven intensity lambda of shrinking B's correlations towards 0.

    Schafer & Strimmer (2005), target "D" (diagonal, variances kept), the Ledoit-Wolf-type
    estimate lambda = sum_{a != b} Var(r_ab) / sum_{a != b} r_ab^2 with
    Var(r_ab) = n / (n - 1)^3 sum_r (w_rab - mean w_ab)^2 over the n runs with both channels,
    w_rab = x_ra x_rb of the standardised run means; clipped to [0, 1]; 0 where d = 1.
    means, present: (R, K, G, d); mu: (K, G, d).
    """
    p = present.double()
    n_a = p.sum(0)
    dev = (means - mu) * p
    sd = ((dev * dev).sum(0) / (n_a - 1).clamp(min=1)).sqrt()
    x = torch.where(sd > 0, dev / sd.clamp(min=1e-300), torch.zeros_like(dev))
    w = x[..., :, None] * x[..., None, :]  # (R, K, G, d, d)
    n_ab = torch.einsum("rkga,rkgb->kgab", p, p)
    w_mean = w.sum(0) / n_ab.clamp(min=1)
    w_ss = (w * w).sum(0) - n_ab * w_mean * w_mean
    ok = n_ab > 2
    var_r = torch.where(ok, n_ab / (n_ab - 1).clamp(min=1) ** 3 * w_ss, torch.zeros_like(w_ss))
    r = torch.where(ok, n_ab / (n_ab - 1).clamp(min=1) * w_mean, torch.zeros_like(w_mean))
    off = 1.0 - torch.eye(means.shape[-1], dtype=torch.float64)
    num = (var_r * off).sum((-2, -1))
    den = (r * r * off).sum((-2, -1))
    lam = torch.where(den > 0, num / den.clamp(min=1e-300), torch.ones_like(num))
    return lam.clamp(0.0, 1.0)


def wishart_dof(parts: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    """Effective Wishart degrees of freedom of a sum of independent Wishart-like estimates.

    parts: (V_i (..., d, d), nu_i (...)) with V_i the i-th term of the sum and nu_i its degrees
    of freedom. Nel & van der Merwe (1986): nu = (tr V^2 + (tr V)^2) /
    sum_i (tr V_i^2 + (tr V_i)^2) / nu_i, V = sum_i V_i; for d = 1 this is Satterthwaite's
    (sum v_i)^2 / sum v_i^2 / nu_i. Terms with nu_i <= 0 must be zero matrices.
    """

    def tr_terms(v: torch.Tensor) -> torch.Tensor:
        tr = torch.diagonal(v, dim1=-2, dim2=-1).sum(-1)
        return (v * v.transpose(-1, -2)).sum((-2, -1)) + tr * tr

    total = sum(v for v, _ in parts)
    den = sum(tr_terms(v) / nu.clamp(min=1e-300) for v, nu in parts)
    return torch.where(den > 0, tr_terms(total) / den.clamp(min=1e-300), torch.zeros_like(den))


def _positive_definite(cov: torch.Tensor, floor: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Covariance (K, G, d, d) made positive definite, its variances floored; and its inverse.

    Eigenvalues are clipped at the group's smallest variance floor (pairwise-present moments
    can be indefinite), then each variance is raised to its channel's floor (G, d) keeping the
    correlations, so no direction and no channel is tighter than the floor.
    """
    vals, vecs = torch.linalg.eigh(cov)
    vals = torch.maximum(vals, floor.amin(-1)[None, :, None])
    cov = (vecs * vals[..., None, :]) @ vecs.transpose(-1, -2)
    cov = 0.5 * (cov + cov.transpose(-1, -2))
    sd_raw = torch.diagonal(cov, dim1=-2, dim2=-1).sqrt()
    sd = torch.maximum(sd_raw, floor[None].sqrt())
    corr = cov / (sd_raw[..., :, None] * sd_raw[..., None, :])
    cov = corr * sd[..., :, None] * sd[..., None, :]
    return cov, torch.linalg.inv(cov)


def local_stats(
    sums: CellSums,
    *,
    bandwidth_s: float,
    shrinkage: float | str,
    floor: torch.Tensor,
    exclude: int | None = None,
    shift: torch.Tensor | None = None,
) -> LocalStats:
    """Predictive residual distribution and run support around every grid node (§5.4-5.5).

    bandwidth_s: half-width of the window, seconds. shrinkage: "auto" (estimated per node,
    `shrinkage_intensity`) or a fixed lambda in [0, 1] for B's correlations. floor: (G, d)
    variance floor per channel (standardised units squared). exclude: a run index left out
    (leave-one-run-out), or None. shift: (K, G, d) added to every run's residuals (the
    difference between the curve the residuals were taken about and the curve scored against;
    leave-one-run-out, docs/method.md §6.2), or None.
    """
    R = sums.w.shape[0]
    keep = torch.ones(R, dtype=torch.bool)
    if exclude is not None:
        keep[exclude] = False
    half = max(round(bandwidth_s / sums.h), 0)
    mom = _run_moments(sums, keep, half)
    means = mom.means if shift is None else (mom.means + shift) * mom.present
    mu, B = _between(means, mom.present)
    lam = (
        shrinkage_intensity(means, mom.present, mu)
        if shrinkage == "auto"
        else torch.full(mu.shape[:2], float(shrinkage), dtype=torch.float64)
    )
    eye = torch.eye(B.shape[-1], dtype=torch.float64)
    B = B * (eye + (1.0 - lam)[..., None, None] * (1 - eye))
    n = mom.n_runs.double()
    between = (1.0 + 1.0 / n.clamp(min=1))[..., None, None] * B
    dof = wishart_dof([(between, n - 1), (mom.within, mom.within_dof)])
    vb = torch.diagonal(between, dim1=-2, dim2=-1)[..., None, None]
    vw = torch.diagonal(mom.within, dim1=-2, dim2=-1)[..., None, None]
    nb = (n - 1)[..., None].expand_as(vb[..., 0, 0])
    nw = mom.within_dof[..., None].expand_as(vb[..., 0, 0])
    dof_channel = wishart_dof([(vb, nb), (vw, nw)])
    cov, precision = _positive_definite(between + mom.within, floor)
    tail = torch.as_tensor(np.log(TAIL_KNOTS)).expand(mu.shape[1], -1).clone()
    return LocalStats(
        sums.s0, sums.h, mu, cov, precision, mom.n_runs, int(keep.sum()), dof, dof_channel, lam,
        tail,
    )  # fmt: skip


def diag_w_runs(w: torch.Tensor) -> torch.Tensor:
    """(R, K, G) summed sample weight per run, cell and group (any channel present)."""
    return torch.diagonal(w, dim1=-2, dim2=-1).amax(-1)


def predictive_quantile(dof: np.ndarray | float, d: np.ndarray | int, beta: float) -> np.ndarray:
    """(1 - beta) quantile of D^2 = u' S^-1 u with S Wishart(dof)/dof about u's covariance.

    Hotelling: D^2 (dof - d + 1) / (dof d) ~ F(d, dof - d + 1), so the quantile is
    dof d / (dof - d + 1) F_{d, dof-d+1}(1 - beta). Infinite where dof <= d - 1 or d = 0.
    """
    nu, dd = np.broadcast_arrays(np.asarray(dof, np.float64), np.asarray(d, np.float64))
    out = np.full(nu.shape, np.inf)
    ok = (nu > dd - 1) & (dd > 0)
    v, k = nu[ok], dd[ok]
    out[ok] = v * k / (v - k + 1) * stats.f.ppf(1.0 - beta, k, v - k + 1)
    return out


def hotelling_quantile(n: np.ndarray | int, d: np.ndarray | int, beta: float) -> np.ndarray:
    """Predictive quantile of the squared Mahalanobis distance of a new observation.

    With mean and covariance estimated from n observations in d dimensions, a new one satisfies
    (n (n - d)) / ((n + 1)(n - 1) d) D^2 ~ F(d, n - d), so the (1 - beta) quantile of D^2 is
    (n+1)(n-1)d / (n(n-d)) F_{d,n-d}(1 - beta): `predictive_quantile` with dof = n - 1, times
    the (1 + 1/n) of the mean's own error. Infinite where n <= d (no judgement possible).
    """
    n_arr, d_arr = np.broadcast_arrays(np.asarray(n, np.float64), np.asarray(d, np.float64))
    out = np.full(n_arr.shape, np.inf)
    ok = (n_arr > d_arr) & (d_arr > 0)
    nn = n_arr[ok]
    out[ok] = (1 + 1 / nn) * predictive_quantile(nn - 1, d_arr[ok], beta)
    return out


def predictive_score(d2: np.ndarray, dof: np.ndarray, d: np.ndarray, beta: float) -> np.ndarray:
    """Sample score log(p) / log(beta) from the predictive tail probability p of D^2.

    p = P(F_{d, dof-d+1} > D^2 (dof - d + 1) / (dof d)) (`predictive_quantile`'s law), so score
    > 1 exactly when D^2 exceeds the predictive (1 - beta) quantile. p is uniform under the
    model whatever dof, so run statistics of models with different runs (the leave-one-run-out
    models have one fewer) are on one scale. NaN where dof <= d - 1, d = 0, D^2 is not finite
    or D^2 is negative beyond rounding (never p = 1 for a broken distance).
    d2, dof, d: arrays of one shape (dof: degrees of freedom, d: present channels).
    """
    nu = np.asarray(dof, np.float64)
    dd = np.asarray(d, np.float64)
    ok = (nu > dd - 1) & (dd > 0) & np.isfinite(d2) & (d2 >= -_NEGATIVE_D2)
    out = np.full(d2.shape, np.nan)
    v, k = nu[ok], dd[ok]
    x = np.maximum(d2[ok], 0.0) * (v - k + 1) / (v * k)
    p = special.fdtrc(k, v - k + 1, x)
    out[ok] = -np.log(np.maximum(p, 1e-300)) / -np.log(beta)
    return out


def tail_counts(score: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """Per group, how many known samples have p <= each TAIL_KNOTS value, and how many are known.

    score: (N, G) sample scores log(p) / log(beta) of one run, NaN = unknown. Returns
    (counts (G, J), known (G,)); the counts of several runs add up (leave-one-out: subtract).
    """
    limit = np.log(TAIL_KNOTS) / np.log(beta) - 1e-12  # p <= knot  <=>  score >= limit
    known = np.isfinite(score)
    counts = np.empty((score.shape[1], TAIL_KNOTS.size), dtype=np.int64)
    for g in range(score.shape[1]):
        ranked = np.sort(score[known[:, g], g])
        counts[g] = ranked.size - np.searchsorted(ranked, limit, side="left")
    return counts, known.sum(0)


def tail_table(counts: np.ndarray, known: np.ndarray) -> np.ndarray:
    """(..., J) log calibrated tail probability at TAIL_KNOTS: log((count + 1) / (known + 1)).

    counts (..., J), known (...): summed `tail_counts` of the leave-one-out runs. The share of
    leave-one-out samples at least as extreme as the knot, with the conformal +1, so it is
    never 0, down to the deepest knot some sample reached; past it the model's p times the
    share / knot ratio there. Where nothing is known the table is the identity (log TAIL_KNOTS).
    """
    share = (counts + 1.0) / (known[..., None] + 1.0)
    table = np.log(np.minimum(share, 1.0))
    table = np.maximum.accumulate(table[..., ::-1], axis=-1)[..., ::-1]
    # Past the deepest knot any leave-one-out sample reached, the model's tail, scaled to meet
    # the table there (not the flat 1 / (known + 1), which would cap every score).
    lk = np.log(TAIL_KNOTS)
    reached = np.where(counts > 0, np.arange(lk.size), 0).max(-1)  # (...)
    at = np.take_along_axis(table, reached[..., None], -1)
    beyond = np.arange(lk.size) > reached[..., None]
    table = np.where(beyond, at + (lk - lk[reached][..., None]), table)
    ident = np.broadcast_to(lk, table.shape)
    return np.where(known[..., None] > 0, table, ident)


def calibrated_score(score: np.ndarray, tail: np.ndarray, beta: float) -> np.ndarray:
    """Sample scores (N, G) with p mapped through each group's tail table (G, J).

    Between knots the map is linear in log p; below the last knot it keeps the model's
    slope (p scaled by the last knot's ratio), so scores stay ordered as the model's are.
    NaN stays NaN (unknown). Returns log(p_cal) / log(beta).
    """
    lb = np.log(beta)
    lk = np.log(TAIL_KNOTS)
    out = np.full(score.shape, np.nan)
    for g in range(score.shape[1]):
        x = score[:, g]
        ok = np.isfinite(x)
        lp = x[ok] * lb
        y = np.interp(-lp, -lk, tail[g])
        deep = lp < lk[-1]
        y[deep] = tail[g, -1] + (lp[deep] - lk[-1])
        out[ok, g] = np.minimum(y, 0.0) / lb
    return out
