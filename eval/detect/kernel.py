"""The fused CPU scoring kernel: one pass over a run's samples, every group at a time.

Per (sample, group) it does what `torch_scoring.group_scores` does with whole-run torch tensors
(docs/method.md §5.3-5.7): the coarse search and the Newton polish of the normal projection
with the closed-form r', r'' (`projection.project`), the residual about the local mean at the
projected time's statistics node, its squared Mahalanobis distance over the present channels
(`torch_scoring._mahalanobis`), whether the pair can be judged (`torch_scoring._known`), the
predictive tail probability (`tails.neg_log_sf`, a table instead of scipy), the leave-one-out
tail map (`local_stats.calibrated_score`), and each channel's own excess score (d = 1), in
registers, with no (N, G, d, 4) temporaries. `score_pairs` reads a channel's excess off the
table only where its z^2 says it may exceed 1 (0.5 % of a normal walk's channel samples), the
rest on demand (`channel_excess`): the three channel tails per pair were most of the kernel's
time. Compiled with numba (`nogil`, so runs score in parallel threads); the torch path stays
for CUDA and as the oracle the tests hold this to (every score within 1e-6).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from trajcheck.eval.detect.tails import neg_log_sf, neg_log_sf_rows

__all__ = ["CRIT_MARGIN", "channel_excess", "project_samples", "score_pairs"]

#: A channel's excess is read off the table where it may exceed 1 - this (`score_pairs`): far
#: above the table's error (<= 1.2e-7 in score), so every excess > 1 is read.
CRIT_MARGIN = 1e-3

#: A distance below -this (rounding aside) is not a distance (`local_stats._NEGATIVE_D2`).
_NEGATIVE_D2 = 1e-9

#: Newton stops once a step moves s less than this (seconds). Newton converges quadratically
#: here, so the steps it skips would move s by ~1e-14 s: scores change by far less than 1e-9.
_NEWTON_TOL_S = 1e-7


@njit(cache=True, nogil=True)
def _rint(x: float) -> float:
    """Round half to even, as torch.round and numpy.round do."""
    f = math.floor(x)
    r = x - f
    if r > 0.5 or (r == 0.5 and f % 2.0 != 0.0):
        return f + 1.0
    return f


@njit(cache=True, nogil=True)
def _piece(s, s0, h, n_pieces):
    """(piece k, local coordinate u in [0, 1]) of model time s on the curve's nodes (the
    arithmetic of `curve.piece`, so that the iterates round as the torch path's do)."""
    x = min(max((s - s0) / h, 0.0), float(n_pieces))
    k = min(math.floor(x), n_pieces - 1)
    return int(k), x - k


@njit(cache=True, nogil=True)
def _value(coef, g, k, u, r):
    """r[g] of group g's cubic piece k at local coordinate u, into r (G, d)."""
    for a in range(r.shape[1]):
        a0, a1, a2, a3 = coef[k, g, a, 0], coef[k, g, a, 1], coef[k, g, a, 2], coef[k, g, a, 3]
        r[g, a] = ((a3 * u + a2) * u + a1) * u + a0


@njit(cache=True, nogil=True)
def _slopes(coef, g, k, u, h, dr, ddr):
    """r' and r'' (per second) of group g's cubic piece k at u, into dr[g], ddr[g] (the
    arithmetic of `curve.horner`)."""
    h2 = h * h
    for a in range(dr.shape[1]):
        a1, a2, a3 = coef[k, g, a, 1], coef[k, g, a, 2], coef[k, g, a, 3]
        dr[g, a] = (((3.0 * a3) * u + 2.0 * a2) * u + a1) / h
        ddr[g, a] = ((6.0 * a3) * u + 2.0 * a2) / h2


@njit(cache=True, nogil=True)
def _coarse(nodes, g, t, alpha, wf, c2, offsets, lo, hi, s0, h, K):
    """The coarse grid's best offset (`projection.project`: the first of the cheapest).

    Candidates are visited from the middle outwards on both sides; a candidate costs at least
    c2 offset^2, so once that exceeds the best cost so far no candidate further out on that side
    can win or tie, and the search stops with the full grid's argmin.
    """
    J = offsets.shape[0]
    d = alpha.shape[0]
    best_cost = math.inf
    best_j = 0
    up, down = J // 2, J // 2 - 1  # the two sides, walked away from the middle
    up_done, down_done = False, False
    while not (up_done and down_done):
        for side in range(2):
            if side == 0:
                if up_done or up >= J:
                    up_done = True
                    continue
                j = up
                up += 1
            else:
                if down_done or down < 0:
                    down_done = True
                    continue
                j = down
                down -= 1
            o = offsets[j]
            floor_cost = c2 * o * o
            if floor_cost > best_cost:  # |offset| only grows on this side from here
                if side == 0:
                    up_done = True
                else:
                    down_done = True
                continue
            cand = t + o
            if cand < lo or cand > hi:
                continue
            ic = int(min(max(_rint((cand - s0) / h), 0.0), K - 1.0))
            cost = 0.0
            for a in range(d):
                diff = nodes[ic, g, a] - alpha[a]
                cost += wf[a] * diff * diff
            cost += floor_cost
            if cost < best_cost or (cost == best_cost and j < best_j):
                best_cost = cost
                best_j = j
    return offsets[best_j]


@njit(cache=True, nogil=True)
def _interp_uniform(x, xp, fp):
    """numpy.interp for one x, xp increasing in (nearly) equal steps: the piece by an index
    (TAIL_KNOTS are uniform in log p), checked against xp's neighbours, not a search."""
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    lo = int(min(max((x - xp[0]) / (xp[1] - xp[0]), 0.0), n - 2.0))
    while lo > 0 and xp[lo] > x:
        lo -= 1
    while lo < n - 2 and xp[lo + 1] <= x:
        lo += 1
    slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo])
    return slope * (x - xp[lo]) + fp[lo]


@njit(cache=True, nogil=True)
def _solve_d2(cov, node, g, u0, present, d):
    """u' S^-1 u over the present channels only (S the present block of cov[node, g]):
    Gaussian elimination with partial pivoting on the <= d x d block."""
    idx = np.empty(d, np.int64)
    k = 0
    for a in range(d):
        if present[a]:
            idx[k] = a
            k += 1
    A = np.empty((k, k + 1))
    for a in range(k):
        for b in range(k):
            A[a, b] = cov[node, g, idx[a], idx[b]]
        A[a, k] = u0[idx[a]]
    for col in range(k):
        piv = col
        for row in range(col + 1, k):
            if abs(A[row, col]) > abs(A[piv, col]):
                piv = row
        if piv != col:
            for c in range(k + 1):
                A[col, c], A[piv, c] = A[piv, c], A[col, c]
        for row in range(col + 1, k):
            f = A[row, col] / A[col, col]
            for c in range(col, k + 1):
                A[row, c] -= f * A[col, c]
    sol = np.empty(k)
    for row in range(k - 1, -1, -1):
        acc = A[row, k]
        for c in range(row + 1, k):
            acc -= A[row, c] * sol[c]
        sol[row] = acc / A[row, row]
    d2 = 0.0
    for a in range(k):
        d2 += u0[idx[a]] * sol[a]
    return d2


@njit(cache=True, nogil=True)
def _calibrated(nlp, tail, g, neg_lk, lk_last, lb):
    """`local_stats.calibrated_score` of one tail probability (-log p = nlp) in group g."""
    lp = -nlp
    if lp < lk_last:
        y = tail[g, tail.shape[1] - 1] + (lp - lk_last)
    else:
        y = _interp_uniform(-lp, neg_lk, tail[g])
    return min(y, 0.0) / lb


@njit(cache=True, nogil=True)
def _objective(c2g, s, t, r, alpha, wf, g):
    """Group g's projection objective f(s) = c^2 (s - t)^2 + ||(r(s) - alpha) w||^2 (§5.3);
    r, alpha, wf: (G, d). Summed as `projection.project` sums it (the members first)."""
    acc = 0.0
    for a in range(r.shape[1]):
        res = (r[g, a] - alpha[g, a]) * wf[g, a]
        acc += res * res
    return c2g * (s - t) ** 2 + acc


@njit(cache=True, nogil=True)
def _project_sample(
    t, zi, columns, real, c2, offsets, delta, window_s, lo, hi, c_s0, c_h, nodes, coef,
    newton_steps, tol_s, work, alpha, wf, r, sg,
):  # fmt: skip
    """`projection.project` of one sample (model time t, standardised values zi (C,)) onto
    every group: the coarse grid where it can matter, then Newton, a step kept only where it
    lowers f, stopping once a step moves s less than tol_s (0: every one of newton_steps).
    Writes alpha, wf (G, d) the sample's values and weights, sg (G,) the projected times and
    r (G, d) the curve there; work: (3, G, d) scratch. Group by group in phases (each a loop
    over the groups), so the groups' independent Newton steps overlap in the CPU."""
    G, d = columns.shape
    Kc = nodes.shape[0]
    n_pieces = Kc - 1
    dr, ddr, rn = work[0], work[1], work[2]
    off_t = t < lo or t > hi
    idx0 = int(min(max(_rint((t - c_s0) / c_h), 0.0), Kc - 1.0))
    s_lo = max(t - window_s, lo)
    s_hi = min(t + window_s, hi)
    fg = np.empty(G)
    active = np.empty(G, np.bool_)
    for g in range(G):
        f0 = 0.0
        for a in range(d):
            v = zi[columns[g, a]]
            ok = real[g, a] and not math.isnan(v)
            wf[g, a] = 1.0 if ok else 0.0
            alpha[g, a] = v if ok else 0.0
            diff = nodes[idx0, g, a] - alpha[g, a]
            f0 += wf[g, a] * diff * diff
        best = 0.0
        if f0 >= c2[g] * delta * delta or off_t:
            best = _coarse(nodes, g, t, alpha[g], wf[g], c2[g], offsets, lo, hi, c_s0, c_h, Kc)
        s = min(max(t + best, s_lo), s_hi)
        kp, u = _piece(s, c_s0, c_h, n_pieces)
        _value(coef, g, kp, u, r)
        _slopes(coef, g, kp, u, c_h, dr, ddr)
        sg[g] = s
        fg[g] = _objective(c2[g], s, t, r, alpha, wf, g)
        active[g] = newton_steps > 0
    for step_i in range(newton_steps):
        for g in range(G):
            if not active[g]:
                continue
            s = sg[g]
            # Summed as projection.project sums them (the members first), so that the
            # iterates round alike: where Newton is ill-conditioned (far from the curve)
            # rounding differences grow to 1e-6 in score.
            s1 = 0.0
            s2 = 0.0
            for a in range(d):
                res = (r[g, a] - alpha[g, a]) * wf[g, a]
                s1 += res * dr[g, a]
                s2 += wf[g, a] * dr[g, a] * dr[g, a] + res * ddr[g, a]
            g1 = 2.0 * c2[g] * (s - t) + 2.0 * s1
            g2 = 2.0 * c2[g] + 2.0 * s2
            step = -g1 / g2 if g2 > 0 else -g1 / (2.0 * c2[g])
            step = min(max(step, -delta), delta)
            s_new = min(max(s + step, s_lo), s_hi)
            kp, u = _piece(s_new, c_s0, c_h, n_pieces)
            _value(coef, g, kp, u, rn)
            f_new = _objective(c2[g], s_new, t, rn, alpha, wf, g)
            if not f_new < fg[g]:
                active[g] = False  # nothing changed: every further step would be this one
                continue
            moved = abs(s_new - s)
            sg[g], fg[g] = s_new, f_new
            for a in range(d):
                r[g, a] = rn[g, a]
            if moved < tol_s or step_i == newton_steps - 1:
                active[g] = False  # converged: a further step moves s by ~ moved^2 / delta
                continue
            _slopes(coef, g, kp, u, c_h, dr, ddr)  # only for a step that follows


@njit(cache=True, nogil=True)
def score_pairs(
    tm, z, columns, real, c2, offsets, window_s, lo, hi,
    c_s0, c_h, nodes, coef,
    s_s0, s_h, mean, precision, cov, n_runs, dof, dof_channel, min_runs,
    tail, neg_lk, lb, newton_steps, lam0, table, rows_g, w_g, rows_c, w_c, crit,
    group_score, excess_above, zz, node_of,
):  # fmt: skip
    """Score one run's samples, reading a channel's excess off the table only where it can
    be > 1.

    tm: (N,) model time (t + registration offset), seconds. z: (N, C) standardised values,
    NaN = missing. columns, real: (G, d) member channel indices and whether real. c2: (G,)
    squared projection scale. offsets: (J,) coarse grid offsets, seconds. window_s, lo, hi:
    the projection window and the model's support, seconds. c_s0, c_h, nodes (K, G, d), coef
    (K - 1, G, d, 4): the grouped curve. s_s0, s_h, mean (Ks, G, d), precision and cov
    (Ks, G, d, d), n_runs (Ks, G), dof (Ks, G), dof_channel (Ks, G, d): the local statistics.
    tail: (G, J') log calibrated tail at the knots, neg_lk: (J',) -log knots (increasing),
    lb: log beta. lam0, table: `tails.tail_table()`. rows_g, w_g: (Ks, G), (Ks, G, 4) the
    table rows of each node's group law with all members present (`tails.node_rows`; -1: none);
    rows_c, w_c: (Ks, G, d), (Ks, G, d, 4) those of each channel's own law. crit: a z^2 below
    which no channel's excess reaches 1 - CRIT_MARGIN (`scoring._channel_crit`; negative:
    always read the table). Outputs NaN where unknown. Writes group_score (N, G);
    excess_above (N, C): each channel's excess where z^2 > crit (so
    wherever it exceeds 1), 0 where known and below (there max(excess - 1, 0) = 0 too), NaN
    where unknown; zz (N, C): z^2 where the excess is known, NaN elsewhere; node_of (N, G):
    the statistics node of each known pair, -1 where unknown. `channel_excess` turns zz and
    node_of into every channel's excess.
    """
    N = tm.shape[0]
    G, d = columns.shape
    J = offsets.shape[0]
    Ks = mean.shape[0]
    delta = 2.0 * window_s / max(J - 1, 1)
    lk_last = -neg_lk[neg_lk.shape[0] - 1]
    alpha = np.empty((G, d))
    wf = np.empty((G, d))
    r = np.empty((G, d))
    work = np.empty((3, G, d))
    sg = np.empty(G)
    u0 = np.empty(d)
    present = np.empty(d, np.bool_)
    n_real = np.zeros(G, np.int64)
    for g in range(G):
        for a in range(d):
            n_real[g] += real[g, a]
    group_score[:] = np.nan
    excess_above[:] = np.nan
    zz[:] = np.nan
    node_of[:] = -1
    for i in range(N):
        t = tm[i]
        xt = _rint((t - s_s0) / s_h)
        inside_t = xt >= 0 and xt <= Ks - 1
        node_t = int(min(max(xt, 0.0), Ks - 1.0))
        _project_sample(
            t, z[i], columns, real, c2, offsets, delta, window_s, lo, hi, c_s0, c_h, nodes,
            coef, newton_steps, _NEWTON_TOL_S, work, alpha, wf, r, sg,
        )  # fmt: skip
        for g in range(G):
            s = sg[g]
            # The residual about the local mean at the projected time's node (§5.5).
            xs = _rint((s - s_s0) / s_h)
            inside = xs >= 0 and xs <= Ks - 1
            node = int(min(max(xs, 0.0), Ks - 1.0))
            k = 0
            for a in range(d):
                present[a] = wf[g, a] > 0.0
                u0[a] = alpha[g, a] - r[g, a] - mean[node, g, a] if present[a] else 0.0
                k += present[a]
            nr = n_runs[node, g]
            known = (
                inside and inside_t and k > 0 and nr >= min_runs
                and n_runs[node_t, g] >= min_runs and nr > k
            )  # fmt: skip
            if not known:
                continue
            node_of[i, g] = node
            if k == d:
                d2 = 0.0
                for a in range(d):
                    for b in range(d):
                        d2 += u0[a] * precision[node, g, a, b] * u0[b]
            else:
                d2 = _solve_d2(cov, node, g, u0, present, d)
            v = dof[node, g]
            if v > k - 1 and math.isfinite(d2) and d2 >= -_NEGATIVE_D2:
                m = v - k + 1
                x = max(d2, 0.0) * m / (v * k)
                il = rows_g[node, g]
                if il >= 0 and k == n_real[g]:
                    wg = w_g[node, g]
                    nlp = neg_log_sf_rows(k, m, x, il, wg[0], wg[1], wg[2], wg[3], table)
                else:
                    nlp = neg_log_sf(k, m, x, lam0, table)
                group_score[i, g] = _calibrated(nlp, tail, g, neg_lk, lk_last, lb)
            # Each channel's own score (d = 1, no tail map), docs/method.md §7.
            for a in range(d):
                if not present[a]:
                    continue
                vc = dof_channel[node, g, a]
                zc = u0[a] / math.sqrt(cov[node, g, a, a])
                zza = zc * zc
                if vc > 0 and math.isfinite(zza):
                    col = columns[g, a]
                    zz[i, col] = zza
                    if zza > crit:
                        excess_above[i, col] = _channel_excess(
                            zza, vc, rows_c[node, g, a], w_c[node, g, a], lam0, table, lb
                        )
                    else:
                        excess_above[i, col] = 0.0


@njit(cache=True, nogil=True)
def _channel_excess(zz, vc, il, wc, lam0, table, lb):
    """One channel's excess score: -log P(F_{1, vc} > z^2) / -log beta (docs/method.md §7)."""
    if il >= 0:
        nlp = neg_log_sf_rows(1, vc, zz, il, wc[0], wc[1], wc[2], wc[3], table)
    else:
        nlp = neg_log_sf(1, vc, zz, lam0, table)
    return nlp / -lb


@njit(cache=True, nogil=True)
def channel_excess(zz, node_of, columns, dof_channel, rows_c, w_c, lam0, table, lb, out):
    """Every channel's excess score (N, C) into out from `score_pairs`' zz and node_of (the
    values a full read of the table would give; NaN where unknown)."""
    N = zz.shape[0]
    G, d = columns.shape
    out[:] = np.nan
    for i in range(N):
        for g in range(G):
            node = node_of[i, g]
            if node < 0:
                continue
            for a in range(d):
                col = columns[g, a]
                zza = zz[i, col]
                if not math.isnan(zza):
                    vc = dof_channel[node, g, a]
                    out[i, col] = _channel_excess(
                        zza, vc, rows_c[node, g, a], w_c[node, g, a], lam0, table, lb
                    )


@njit(cache=True, nogil=True)
def register_cost(ts, zs, offsets, value, coef, s0, h, lo, hi, nearest, cost):  # fmt: skip
    """`alignment._cost` by loops: the robust mean squared error of each candidate offset.

    ts: (n,) subsampled times, seconds; zs: (n, C') their standardised registration channels.
    offsets: (J,) seconds. value: (K, C') curve nodes; coef: (K - 1, C', 4) its cubic pieces.
    nearest: read the nearest node (coarse scan) instead of the cubic. Writes cost (J,).
    """
    J, n, C = offsets.shape[0], ts.shape[0], zs.shape[1]
    K = value.shape[0]
    n_pieces = K - 1
    n_in = np.zeros(J, np.int64)
    for j in range(J):
        total = 0.0
        for i in range(n):
            s = ts[i] + offsets[j]
            if nearest:
                ki = int(min(max(_rint((s - s0) / h), 0.0), K - 1.0))
            else:
                x = min(max((s - s0) / h, 0.0), float(n_pieces))
                k = min(math.floor(x), n_pieces - 1)
                u = x - k
                ki = int(k)
            sq = 0.0
            cnt = 0
            for c in range(C):
                if nearest:
                    r = value[ki, c]
                else:
                    r = ((coef[ki, c, 3] * u + coef[ki, c, 2]) * u + coef[ki, c, 1]) * u
                    r += coef[ki, c, 0]
                diff = r - zs[i, c]
                if not math.isnan(diff):
                    sq += diff * diff
                    cnt += 1
            if s >= lo and s <= hi and cnt > 0:
                total += min(sq / cnt, 1.0)
                n_in[j] += 1
        cost[j] = total / max(n_in[j], 1)
    most = 0
    for j in range(J):
        most = max(most, n_in[j])
    # Candidates that leave much less of the run on the model than the best overlap are not
    # alignments (alignment._cost).
    for j in range(J):
        if not (n_in[j] * 2 >= most and n_in[j] > 0):
            cost[j] = math.inf


@njit(cache=True, nogil=True)
def project_samples(
    tm, z, columns, real, c2, offsets, window_s, lo, hi, c_s0, c_h, nodes, coef, newton_steps,
    s_out, e_out,
):  # fmt: skip
    """`projection.project` by loops: the normal projection of every (sample, group) pair,
    writing s_out (N, G) projected model time (seconds) and e_out (N, G, d) the residual
    alpha - r(s) (NaN where the channel is missing or not a real member).

    Arguments as `score_pairs` (tm (N,) model time, z (N, C) standardised values, the
    grouped curve nodes (K, G, d) and coef (K - 1, G, d, 4)); the same coarse search and
    Newton polish (every one of the newton_steps, as `projection.project`: no early stop), so
    the training samples of a fit (`Detector` fit step 3) are projected as scoring projects a
    run, with no (N, G, d, J) temporaries.
    """
    N = tm.shape[0]
    G, d = columns.shape
    J = offsets.shape[0]
    delta = 2.0 * window_s / max(J - 1, 1)
    alpha = np.empty((G, d))
    wf = np.empty((G, d))
    r = np.empty((G, d))
    work = np.empty((3, G, d))
    sg = np.empty(G)
    for i in range(N):
        _project_sample(
            tm[i], z[i], columns, real, c2, offsets, delta, window_s, lo, hi, c_s0, c_h, nodes,
            coef, newton_steps, 0.0, work, alpha, wf, r, sg,
        )  # fmt: skip
        for g in range(G):
            s_out[i, g] = sg[g]
            for a in range(d):
                e_out[i, g, a] = alpha[g, a] - r[g, a] if wf[g, a] > 0.0 else math.nan
