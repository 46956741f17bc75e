"""Exact smoothing spline in O(M): Kalman filter and smoother on the state space (§2.9).

The spline minimising `sum_k W_k (r(s_k) - ybar_k)^2 + rho int u^2` (eq. 10, §2.2) is the
posterior mean of the state space of §2.1 driven by white noise of unit intensity and observed
in its first state with noise variance `rho / W_k`, with a free (flat, improper) initial state:
the negative log posterior is J / 2. So the smoothed states at the knots (the spline's value and
its first n-1 derivatives) and the costates of the intervals (its control) are the spline
exactly. `model.kalman` runs the passes; this module discretises the model, groups channels by
weights and rho, and chooses rho by generalised cross-validation from the exact trace of the
smoother matrix.

Cost: O(M n^3) per gain set (one weight column with one rho) and O(M n^2) per channel; memory
O(M n^2) per gain set in a chunk. The loops run on the CPU (numba); tensors on another device
are copied there and back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from trajcheck.model import kalman
from trajcheck.model.binning import bin_samples
from trajcheck.model.gramian import van_loan
from trajcheck.model.solve import GcvStats

#: Bytes of stored gains (P, K, V, X, Finv) per chunk of gain sets.
_GAIN_BYTES = 1 << 26
#: GCV's rho is chosen on a lattice of this many decades (log10 rho a multiple of it): the
#: better of the two lattice points around the GCV minimum, so channels (and every
#: leave-one-out refit at their rho) share gain sets. On 10 gait walks (90 channels) 0.25
#: decades leave 20 distinct rho instead of 72 at a GCV at most 1.4e-4 (median 1.5e-5) above
#: its minimum (docs/method.md §2.9).
_RHO_STEP = 0.25
#: GCV search: decades below and above the scale `sum_k W_k K(s_k, s_k)`, the coarse step
#: (decades), and how finely each of the two finer grids divides the one before.
_GCV_BELOW, _GCV_ABOVE = 16.0, 1.0
_GCV_COARSE_STEP = 2.0
_GCV_REFINE = (5, 5)
#: The last (exact) stage moves at most this many finest steps to a local minimum.
_GCV_MOVES = 30
#: GCV on more knots than this runs its first two grids on a binned copy (`_PROXY_CELLS`
#: cells of the knots, §2.7), whose minimum is close; the last grid and the choice are exact.
_PROXY_KNOTS = 16_000
_PROXY_CELLS = 2_000


@dataclass(frozen=True)
class StateSolution:
    """states, costates: (M, n, C); rho, gcv: (C,) (gcv NaN for a given rho); at_edge: (C,)
    bool, True where the GCV minimum lies at the end of the search range (or at rho_floor)."""

    states: torch.Tensor
    costates: torch.Tensor
    rho: torch.Tensor
    gcv: torch.Tensor
    at_edge: torch.Tensor


def transitions(
    A: torch.Tensor | None, n: int, h: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Transition `Phi(h) = e^{A h}` and process covariance `Q(h) = int_0^h e^{As} B B^T e^{A^Ts}`.

    Integrators (A None): `Phi_ij = h^(j-i) / (j-i)!` (j >= i) and
    `Q_ij = h^(2n-1-i-j) / ((2n-1-i-j) (n-1-i)! (n-1-j)!)`; general A by Van Loan.
    h: (P,) s (any sign for Phi; h >= 0 for Q) -> (Phi (P, n, n), Q (P, n, n)).
    """
    if A is not None:
        W, E = van_loan(A, h.abs())
        E = torch.where((h < 0)[:, None, None], torch.linalg.inv(E), E)
        return E, W
    P = h.shape[0]
    Phi = torch.zeros((P, n, n), dtype=h.dtype, device=h.device)
    Q = torch.empty((P, n, n), dtype=h.dtype, device=h.device)
    for i in range(n):
        for j in range(n):
            if j >= i:
                Phi[:, i, j] = h ** (j - i) / math.factorial(j - i)
            p = 2 * n - 1 - i - j
            Q[:, i, j] = h**p / (p * math.factorial(n - 1 - i) * math.factorial(n - 1 - j))
    return Phi, Q


class _Arena:
    """Scratch arrays reused between the passes of one fit (fresh pages cost more than the
    passes on a busy machine): `take(name, shape)` is a contiguous float64 array, overwritten
    by the next `take` of the same name."""

    def __init__(self) -> None:
        self._flat: dict[str, np.ndarray] = {}

    def take(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        size = math.prod(shape)
        flat = self._flat.get(name)
        if flat is None or flat.shape[0] < size:
            flat = self._flat[name] = np.empty(size)
        return flat[:size].reshape(shape)


@dataclass
class _Problem:
    """One fit on the CPU: Phi, Q (M-1, n, n); groups (M, U) distinct weight columns; group
    (C,) the column of each channel; Y (M, C); ref (n, 1, C) a reference initial state (the
    first observed value), which keeps the regression correction small."""

    Phi: np.ndarray
    Q: np.ndarray
    groups: np.ndarray
    group: np.ndarray
    Y: np.ndarray
    ref: np.ndarray
    arena: _Arena
    source: tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]  # knots, Y, A as given

    @property
    def n(self) -> int:
        return int(self.Phi.shape[1])


@dataclass
class _Gains:
    """Stored gains of G gain sets (see `model.kalman`): W (M, G), rho (G,), P, K, Finv, V, X
    as `kalman.forward_gains` fills them, Sinv (n, n, G)."""

    W: np.ndarray
    rho: np.ndarray
    P: np.ndarray
    K: np.ndarray
    Finv: np.ndarray
    V: np.ndarray
    X: np.ndarray
    kX: int  # noqa: N815 - the knot from which V and X are 0 (kalman.forward_gains)
    Sinv: np.ndarray


def weight_groups(W: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Distinct weight columns: W (M, C) -> (columns (M, U), group of each channel (C,)).

    One comparison pass where every channel has the same weights (the usual case), else a sort.
    """
    if W.stride(1) == 0 or bool((W[:, :1] == W).all()):
        return W[:, :1], torch.zeros(W.shape[1], dtype=torch.long, device=W.device)
    unique, inverse = torch.unique(W.T, dim=0, return_inverse=True)
    return unique.T, inverse


def _problem(
    knots: torch.Tensor,
    W: torch.Tensor,
    Y: torch.Tensor,
    A: torch.Tensor | None,
    n: int,
    steps: tuple[torch.Tensor, torch.Tensor] | None = None,
):
    Phi, Q = transitions(A, n, knots[1:] - knots[:-1]) if steps is None else steps
    groups, group = weight_groups(W)
    Yn = np.ascontiguousarray(Y.cpu().numpy())
    group_np = group.cpu().numpy()
    first = (groups > 0).to(torch.uint8).argmax(0).cpu().numpy()[group_np]
    ref = np.zeros((n, 1, Yn.shape[1]))
    ref[0, 0] = Yn[first, np.arange(Yn.shape[1])]
    return _Problem(
        Phi=np.ascontiguousarray(Phi.cpu().numpy()),
        Q=np.ascontiguousarray(Q.cpu().numpy()),
        groups=np.ascontiguousarray(groups.cpu().numpy()),
        group=group_np,
        Y=Yn,
        ref=ref,
        arena=_Arena(),
        source=(knots, Y, A),
    )


def _proxy(
    prob: _Problem, u: int, channels: np.ndarray, stats: GcvStats
) -> tuple[_Problem, GcvStats] | None:
    """The channels (Cs,) of weight group u binned into `_PROXY_CELLS` cells, with the GCV
    statistics of their raw samples (N and the scatter no spline removes), or None where the
    problem is small enough to search exactly throughout."""
    knots, Y, A = prob.source
    if knots.shape[0] <= _PROXY_KNOTS:
        return None
    w = torch.as_tensor(prob.groups[:, u : u + 1], device=knots.device)
    cols = torch.as_tensor(channels, device=knots.device)
    binned = bin_samples(knots, Y[:, cols] * (w > 0), w, _PROXY_CELLS)
    within = binned.rss_within.cpu().numpy() + stats.rss_within[channels]
    proxy_stats = GcvStats(stats.n_raw[channels], within)
    return _problem(binned.knots, binned.W, binned.Y, A, prob.n), proxy_stats


def _gains(prob: _Problem, cols: np.ndarray, rho: np.ndarray) -> _Gains:
    """Forward filter of the gain sets (weight column cols[g], rho[g])."""
    W = np.ascontiguousarray(prob.groups[:, cols])
    M, G = W.shape
    n = prob.n
    take = prob.arena.take
    P, X = take("P", (M, n, n, G)), take("X", (M, n, n, G))
    K, V, Finv = take("K", (M, n, G)), take("V", (M, n, G)), take("Finv", (M, G))
    rho = np.ascontiguousarray(rho, dtype=np.float64)
    S, kX = kalman.forward_gains(prob.Phi, prob.Q, W, rho, P, K, Finv, V, X)
    Sinv = np.linalg.inv(S.transpose(2, 0, 1)).transpose(1, 2, 0).copy()
    return _Gains(W=W, rho=rho, P=P, K=K, Finv=Finv, V=V, X=X, kX=int(kX), Sinv=Sinv)


def _smooth(
    prob: _Problem,
    gains: _Gains,
    channels: np.ndarray,
    g_of: np.ndarray,
    out: tuple[np.ndarray, np.ndarray] | None,
    dest: np.ndarray | None = None,
    at: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Data passes of columns (Cs,): channel channels[c] with gain set g_of[c] (a channel may
    come several times). Returns rss (Cs,). out: (states, costates) (M, n, *) to fill at
    columns dest (Cs,), or None for the residuals only. at: (index (M,), states (S, n, *)):
    the smoothed states of the knots with index >= 0 go to states[index] at columns dest.

    One filter pass from the reference state gives the generalised least-squares initial
    state; the smoother pass applies it (the passes are linear in the initial state).
    """
    M, C, n = prob.Y.shape[0], channels.shape[0], prob.n
    if out is None:
        # The predicted first states, at the output columns of `at` where given.
        where = np.arange(C) if at is None else dest
        width = C if at is None else at[1].shape[2]
        states, costates = prob.arena.take("A", (M, 1, width)), np.empty((0, n, C))
    else:
        where = dest
        states, costates = out
    index, chosen = (np.empty(0, np.int64), np.empty((0, n, C))) if at is None else at
    cols = np.ascontiguousarray(np.stack([channels, where, g_of]).astype(np.int64))
    ref = np.ascontiguousarray(prob.ref[:, :, channels])
    s = kalman.filter_data(
        prob.Phi, gains.K, gains.Finv, gains.V, gains.kX, prob.Y, cols, ref, states, index, chosen
    )
    beta = -np.einsum("ijc,jc->ic", gains.Sinv[:, :, g_of], s)
    packed = (gains.P, gains.K, gains.Finv, gains.V, gains.X, gains.kX)
    return kalman.smooth_data(
        prob.Phi, packed, gains.W, gains.rho, beta, prob.Y, cols, states, costates, index, chosen
    )


def _gcv_score(
    prob: _Problem,
    gains: _Gains,
    g: np.ndarray,
    rss: np.ndarray,
    channels: np.ndarray,
    stats: GcvStats,
    acc: np.ndarray,
) -> np.ndarray:
    """GCV `N RSS / (N - tr)^2` of channels (Cs,) with gain sets g (Cs,); acc (G,) from
    `kalman.leverages`: `N - tr = (N - observed knots) + acc` (docs/method.md §2.6, §2.9)."""
    n_raw = stats.n_raw[channels]
    observed = (gains.W > 0).sum(0)[g]
    resid_dof = n_raw - observed + acc[g]
    return n_raw * (rss + stats.rss_within[channels]) / np.maximum(resid_dof, 1e-12) ** 2


def _leverage(gains: _Gains, prob: _Problem) -> np.ndarray:
    """(G,) sum over observed knots of 1 - S_kk."""
    G = gains.W.shape[1]
    return kalman.leverages(
        prob.Phi,
        gains.K,
        gains.Finv,
        gains.V,
        gains.kX,
        gains.Sinv,
        gains.W,
        gains.rho,
        np.empty((0, G)),
        False,
    )


def _chunks(prob: _Problem, count: int) -> list[slice]:
    """Slices of at most `_GAIN_BYTES` of stored gains each, over `count` gain sets."""
    M, n = prob.Y.shape[0], prob.n
    per = max(1, _GAIN_BYTES // (8 * M * (2 * n * n + 2 * n + 1)))
    return [slice(i, min(i + per, count)) for i in range(0, count, per)]


def _solve_fixed(
    prob: _Problem, rho: np.ndarray, stats: GcvStats | None, channels: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Channels (default all) at their rho (Cs,): (states, costates (M, n, Cs), gcv (Cs,), NaN
    without stats). Channels with the same weight column and rho share one gain set."""
    chans_all = np.arange(prob.Y.shape[1]) if channels is None else channels
    M, C = prob.Y.shape[0], chans_all.shape[0]
    keys = np.stack([prob.group[chans_all].astype(np.float64), rho], axis=1)
    sets, first, g_of = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    # Number the gain sets in channel order: distinct rho per channel then runs 0, 1, 2, ...
    # along the channels, which the passes read without gathering.
    rank = np.empty(first.shape[0], dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.shape[0])
    sets, g_of = sets[np.argsort(rank)], rank[g_of.reshape(-1)]
    states, costates = np.empty((M, prob.n, C)), np.empty((M, prob.n, C))
    gcv = np.full(C, np.nan)
    for part in _chunks(prob, sets.shape[0]):
        gains = _gains(prob, sets[part, 0].astype(np.int64), sets[part, 1])
        mine = np.nonzero((g_of >= part.start) & (g_of < part.stop))[0]
        local = g_of[mine] - part.start
        rss = _smooth(prob, gains, chans_all[mine], local, (states, costates), mine)
        if stats is not None:
            acc = _leverage(gains, prob)
            gcv[mine] = _gcv_score(prob, gains, local, rss, chans_all[mine], stats, acc)
    return states, costates, gcv


def _scores(
    prob: _Problem,
    u: int,
    exps: np.ndarray,
    need: np.ndarray,
    channels: np.ndarray,
    stats: GcvStats,
) -> np.ndarray:
    """GCV of `channels` (Cs,) of weight group u at rho = 10**exps (P,), where need (P, Cs)
    says so (inf elsewhere): (P, Cs). Gain sets run in batches, then one data pass per rho
    over the channels that need it."""
    out = np.full(need.shape, np.inf)
    rows = np.nonzero(need.any(1))[0]
    for part in _chunks(prob, rows.shape[0]):
        chosen = rows[part]
        gains = _gains(prob, np.full(chosen.shape[0], u), 10.0 ** exps[chosen])
        acc = _leverage(gains, prob)
        # One data pass for every (rho, channel) pair of the batch: a pass per rho would walk
        # the M knots once for a handful of channels each (per-knot overhead dominating).
        p_of, c = np.nonzero(need[chosen])
        rss = _smooth(prob, gains, channels[c], p_of, None)
        out[chosen[p_of], c] = _gcv_score(prob, gains, p_of, rss, channels[c], stats, acc)
    return out


def _search(
    prob: _Problem,
    u: int,
    channels: np.ndarray,
    stats: GcvStats,
    bounds: tuple[float, float],
    proxy: tuple[_Problem, GcvStats] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """GCV minimum over log10 rho in bounds (lo, hi) for channels (Cs,) of weight group u.

    Two nested grids on one lattice: steps of about 2 and 2/5 decades, the second within one
    step of the first around every channel's best point (points are shared between channels,
    so one gain pass serves all that need it); then an exact descent on the finest lattice
    (2/25 decades: the best point and its two neighbours, moving until the point is the least
    of the three); then the vertex of the parabola through it and its neighbours. proxy:
    (problem, stats) of the same channels binned (weight group 0, channels 0..Cs-1), on which
    the two grids run; the descent and the choice are always exact.
    Returns (vertex exponent, best grid exponent, its score, at_edge), each (Cs,); at_edge
    where the coarse minimum is the first or last point of the range.
    """
    lo, hi = bounds
    coarse = max(1, math.ceil((hi - lo) / _GCV_COARSE_STEP))
    per = _GCV_REFINE[0] * _GCV_REFINE[1]
    lattice = np.linspace(lo, hi, coarse * per + 1)
    Cs = channels.shape[0]
    rough = (prob, u, channels, stats) if proxy is None else (proxy[0], 0, np.arange(Cs), proxy[1])
    score = np.full((lattice.shape[0], Cs), np.inf)
    index = np.arange(lattice.shape[0])[:, None]
    best = np.zeros(Cs, dtype=np.int64)
    for level, spacing in enumerate((per, _GCV_REFINE[1])):
        need = index % spacing == 0
        if level:
            need = need & (np.abs(index - best[None, :]) <= per)
        found = _scores(rough[0], rough[1], lattice, need & ~np.isfinite(score), rough[2], rough[3])
        score = np.where(np.isfinite(found), found, score)
        best = np.argmin(score, axis=0)
        if not level:
            at_edge = (best == 0) | (best == lattice.shape[0] - 1)
    exact = score if proxy is None else np.full(score.shape, np.inf)
    centre, top = best, lattice.shape[0] - 1
    for _ in range(_GCV_MOVES):
        # Exact descent on the finest lattice: the point and its two neighbours, moving one
        # step at a time until the point is the least of the three (3-4 exact passes per
        # channel where the coarser grids were close, instead of a whole window).
        need = (np.abs(index - centre[None, :]) <= 1) & ~np.isfinite(exact)
        if not need.any():
            break
        found = _scores(prob, u, lattice, need, channels, stats)
        exact = np.where(need, found, exact)
        window = np.where(np.abs(index - centre[None, :]) <= 1, exact, np.inf)
        best = np.argmin(window, axis=0)
        centre = np.where((best > 0) & (best < top), best, centre)
    return (*_vertex(lattice, exact, best), at_edge)


def _vertex(
    lattice: np.ndarray, score: np.ndarray, best: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertex of the parabola in log GCV through best and its neighbours, lattice[best], the
    best score), each (Cs,); the grid point where there is no parabola opening upwards."""
    cols = np.arange(score.shape[1])
    i0, i2 = np.clip(best - 1, 0, None), np.clip(best + 1, None, lattice.shape[0] - 1)
    with np.errstate(divide="ignore", invalid="ignore"):  # a perfect fit scores 0
        f0, f1, f2 = (np.log(score[i, cols]) for i in (i0, best, i2))
        curv = f0 - 2.0 * f1 + f2
        ok = (i0 < best) & (best < i2) & np.isfinite(f0 + f1 + f2) & (curv > 0)
        shift = np.where(ok, 0.5 * (f0 - f2) / np.where(ok, curv, 1.0), 0.0)
    step = lattice[1] - lattice[0] if lattice.shape[0] > 1 else 0.0
    vertex = lattice[best] + step * np.clip(shift, -1.0, 1.0)
    return vertex, lattice[best], score[best, cols]


def gcv_scale(A: torch.Tensor | None, n: int, s: torch.Tensor, W: torch.Tensor) -> torch.Tensor:
    """Scale of rho for the GCV search: `sum_k W_k K(s_k, s_k)` per weight column, (U,).

    An upper bound of the largest eigenvalue of the dense path's `S G S` (docs/method.md §2.6),
    so the search covers its range. s: (M,) knots from the first; W: (M, U).
    """
    if A is None:
        diag = s ** (2 * n - 1) / ((2 * n - 1) * math.factorial(n - 1) ** 2)
    else:
        diag = van_loan(A, s)[0][:, 0, 0]
    return (W * diag[:, None]).sum(0).clamp(min=1e-300)


def choose_rho(
    prob: _Problem, stats: GcvStats, scale: np.ndarray, floor: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """rho (C,) minimising GCV per channel, at_edge (C,) bool, and the fit at that rho
    (states, costates, gcv as `_solve_fixed`).

    The search covers `scale * 10^[-16, 1]` per weight group (from rho_floor up where that is
    higher); channels of one weight group and one floor share every gain pass. The choice is
    the better of the two `_RHO_STEP` lattice points around the parabola's vertex
    (`_on_lattice`).
    """
    C = prob.Y.shape[1]
    floor_c = np.zeros(C) if floor is None else floor
    keys = np.stack([prob.group.astype(np.float64), floor_c], axis=1)
    searches, which = np.unique(keys, axis=0, return_inverse=True)
    vertex = np.empty(C)
    bounds = np.empty((2, C))
    at_edge = np.zeros(C, dtype=bool)
    for j, (u, f) in enumerate(searches):
        chans = np.nonzero(which.reshape(-1) == j)[0]
        top = math.log10(float(scale[int(u)]))
        lo = top - _GCV_BELOW if f <= 0 else max(top - _GCV_BELOW, math.log10(f))
        hi = max(top + _GCV_ABOVE, lo)
        found = _search(prob, int(u), chans, stats, (lo, hi), _proxy(prob, int(u), chans, stats))
        vertex[chans], _, _, at_edge[chans] = found
        bounds[:, chans] = np.array([[lo], [hi]])
    rho = 10.0 ** _on_lattice(prob, stats, which, searches, vertex, bounds)
    return rho, at_edge, _solve_fixed(prob, rho, stats)


def _on_lattice(
    prob: _Problem,
    stats: GcvStats,
    which: np.ndarray,
    searches: np.ndarray,
    vertex: np.ndarray,
    bounds: np.ndarray,
) -> np.ndarray:
    """(C,) log10 rho: of the two `_RHO_STEP` lattice points around each channel's GCV vertex
    (C,), the one with the lower exact GCV (within bounds (2, C)); channels of one search
    (`searches` rows, `which` (C,)) share the passes of their candidates."""
    below = np.floor(vertex / _RHO_STEP) * _RHO_STEP
    cand = np.clip(np.stack([below, below + _RHO_STEP]), bounds[0], bounds[1])  # (2, C)
    chosen = cand[0].copy()
    for j, (u, _) in enumerate(searches):
        chans = np.nonzero(which.reshape(-1) == j)[0]
        exps, at = np.unique(cand[:, chans], return_inverse=True)
        at = at.reshape(2, -1)
        need = np.zeros((exps.shape[0], chans.shape[0]), dtype=bool)
        cols = np.arange(chans.shape[0])
        need[at[0], cols] = need[at[1], cols] = True
        score = _scores(prob, int(u), exps, need, chans, stats)
        upper = score[at[1], cols] < score[at[0], cols]
        chosen[chans] = np.where(upper, cand[1, chans], cand[0, chans])
    return chosen


def solve_statespace(
    knots: torch.Tensor,
    W: torch.Tensor,
    Y: torch.Tensor,
    rho: torch.Tensor | None,
    stats: GcvStats | None,
    n: int,
    A: torch.Tensor | None,
    rho_floor: torch.Tensor | None = None,
) -> StateSolution:
    """The exact spline on M knots for C channels by the Kalman filter and smoother (§2.9).

    knots: (M,) s, strictly increasing; W: (M, C) summed weights (0 = no sample); Y: (M, C)
    weighted means; rho: (C,) fixed, or None for GCV per channel (then stats is required);
    n: order; A: (n, n) companion matrix or None (integrators); rho_floor: None or (C,), the
    smallest rho GCV may choose. Every tensor is float64 on one device; the result comes back
    on it.
    """
    device = Y.device
    prob = _problem(knots, W, Y, A, n)
    np_stats = None
    if stats is not None:
        np_stats = GcvStats(
            stats.n_raw.cpu().numpy().astype(np.float64), stats.rss_within.cpu().numpy()
        )
    at_edge = np.zeros(Y.shape[1], dtype=bool)
    if rho is None:
        s = knots - knots[0]
        scale = gcv_scale(A, n, s, torch.as_tensor(prob.groups, device=knots.device))
        floor = None if rho_floor is None else rho_floor.cpu().numpy()
        rho_np, at_edge, fit = choose_rho(prob, np_stats, scale.cpu().numpy(), floor)
    else:
        rho_np = rho.cpu().numpy().astype(np.float64)
        fit = _solve_fixed(prob, rho_np, None)
    states, costates, gcv = fit

    def back(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, device=device)

    return StateSolution(
        states=back(states),
        costates=back(costates),
        rho=back(rho_np),
        gcv=back(gcv),
        at_edge=back(at_edge),
    )


def smoother_diagonal(
    knots: torch.Tensor, W: torch.Tensor, rho: float, n: int, A: torch.Tensor | None
) -> torch.Tensor:
    """Diagonal of the smoother ("hat") matrix on the knots, `S_kk = d yhat_k / d ybar_k`.

    O(M) from the backward pass of `kalman.leverages` (docs/method.md §2.9); its sum is the
    trace GCV uses. knots: (M,) s; W: (M,) summed weights; rho: the smoothing; n: order; A:
    companion matrix or None. Returns (M,), 0 where W is 0, on W's device.
    """
    prob = _problem(knots, W[:, None], torch.zeros_like(W)[:, None], A, n)
    gains = _gains(prob, np.zeros(1, dtype=np.int64), np.array([float(rho)]))
    diag = np.zeros((knots.shape[0], 1))
    kalman.leverages(
        prob.Phi, gains.K, gains.Finv, gains.V, gains.kX, gains.Sinv, gains.W, gains.rho, diag, True
    )
    return torch.as_tensor(diag[:, 0], device=W.device)


def gcv_at(
    knots: torch.Tensor,
    W: torch.Tensor,
    Y: torch.Tensor,
    rho: torch.Tensor,
    stats: GcvStats,
    n: int,
    A: torch.Tensor | None,
) -> torch.Tensor:
    """GCV score `N RSS / (N - tr S)^2` of each channel at the given rho (C,) -> (C,).

    The function `solve_statespace` minimises (docs/method.md §2.6, §2.9); arguments as there.
    """
    prob = _problem(knots, W, Y, A, n)
    np_stats = GcvStats(
        stats.n_raw.cpu().numpy().astype(np.float64), stats.rss_within.cpu().numpy()
    )
    _, _, gcv = _solve_fixed(prob, rho.cpu().numpy().astype(np.float64), np_stats)
    return torch.as_tensor(gcv, device=Y.device)


def states_at(
    knots: torch.Tensor,
    W: torch.Tensor,
    Y: torch.Tensor,
    rho: torch.Tensor,
    n: int,
    A: torch.Tensor | None,
    where: torch.Tensor,
    steps: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """The exact spline's states (value and first n-1 derivatives) at some of its knots only.

    Arguments as `solve_statespace` with a fixed rho (C,); where: (S,) long, indices of the
    knots wanted (zero-weight knots are fine: put the times you want among the knots). The
    same passes, but only S states are stored (no costates): for a curve read on a grid.
    steps: `transitions(A, n, diff(knots))` where the caller has them (several fits on the
    same knots). Returns (S, n, C) on Y's device.
    """
    prob = _problem(knots, W, Y, A, n, steps)
    rho_np = rho.cpu().numpy().astype(np.float64)
    C = prob.Y.shape[1]
    keys = np.stack([prob.group.astype(np.float64), rho_np], axis=1)
    sets, g_of = np.unique(keys, axis=0, return_inverse=True)
    g_of = g_of.reshape(-1)
    index = np.full(prob.Y.shape[0], -1, dtype=np.int64)
    index[where.cpu().numpy()] = np.arange(where.shape[0])
    out = np.zeros((where.shape[0], n, C))
    for part in _chunks(prob, sets.shape[0]):
        gains = _gains(prob, sets[part, 0].astype(np.int64), sets[part, 1])
        mine = np.nonzero((g_of >= part.start) & (g_of < part.stop))[0]
        _smooth(prob, gains, mine, g_of[mine] - part.start, None, mine, (index, out))
    return torch.as_tensor(out, device=Y.device)
