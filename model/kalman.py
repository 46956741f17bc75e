"""Compiled inner loops of the state-space smoother (docs/method.md §2.9).

The model of one channel is the state space of §2.1 sampled on the knots s_0 < ... < s_{M-1}:

    x_{k+1} = Phi_k x_k + xi_k,  xi_k ~ N(0, Q_k);   ybar_k = x_k[0] + eps_k,  eps_k ~ N(0, rho/W_k)

with `Phi_k = e^{A h_k}`, `Q_k = W(h_k)` (the controllability Gramian of one step h_k) and x_0
free. The free x_0 is a regression coefficient (de Jong's augmented, "diffuse" Kalman filter):
the covariance filter runs with x_0 known (covariance 0), for the data and for each unit initial
state e_l (the n regressor columns, which need no data); the generalised least-squares estimate
of x_0 comes from the regressor innovations. That is exact: no large prior variance anywhere.

Every loop runs over knots with the channels (or gain sets) as the innermost, contiguous axis,
so that the compiler vectorises across channels. Arrays are numpy float64: Phi, Q (M-1, n, n);
W (M, G) summed weights of the G gain sets (0 = no sample at that knot); rho (G,). A gain set is
one weight column with one rho; its stored gains are P (M, n, n, G) the predicted covariance at
each knot, K (M, n, G) the filtering gain `P[:, 0] / F`, Finv (M, G) `1 / F` (0 where W = 0) and
V (M, n, G) the innovations of the n regressor columns. Data: Y (M, C) weighted-mean values,
g_of (C,) the gain set of each channel; states and costates (M, n, C).

Without numba the same functions run as plain Python: exact, but far slower.
"""

from __future__ import annotations

import numpy as np

try:  # numba is a dependency; without it the loops still run, as Python.
    from numba import njit
except ImportError:  # pragma: no cover - only where numba is missing

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        """Identity decorator standing in for numba.njit."""
        if args and callable(args[0]):
            return args[0]
        return lambda fn: fn


@njit(cache=True)
def _phi_x(Phi, k, X, out, transpose):  # pragma: no cover - compiled
    """out[i, j, :] = sum_m Phi_k[i, m] X[m, j, :] (Phi_k^T with transpose); X (n, m2, B)."""
    n, m2, B = X.shape
    for i in range(n):
        for j in range(m2):
            for b in range(B):
                out[i, j, b] = 0.0
            for m in range(n):
                p = Phi[k, m, i] if transpose else Phi[k, i, m]
                if p != 0.0:
                    for b in range(B):
                        out[i, j, b] += p * X[m, j, b]


@njit(cache=True)
def _sandwich(Phi, k, X, tmp, tmp2, transpose):  # pragma: no cover - compiled
    """X <- Phi_k X Phi_k^T (Phi_k^T X Phi_k with transpose) for symmetric X (n, n, B):
    with Z = Phi_k X, `Phi_k X Phi_k^T = Phi_k Z^T`."""
    n, _, B = X.shape
    _phi_x(Phi, k, X, tmp, transpose)
    for i in range(n):
        for j in range(n):
            for b in range(B):
                tmp2[i, j, b] = tmp[j, i, b]
    _phi_x(Phi, k, tmp2, X, transpose)


#: The regressor columns decay as the filter forgets the initial state (they start at 1): a
#: column whose entries are all below this is 0. That changes nothing above rounding, keeps
#: denormal numbers (~100x slower) out, and ends the stored columns early (kX).
_TINY = 1e-20


@njit(cache=True)
def _flush(X, out):  # pragma: no cover - compiled
    """out = X, with each column X[:, j, b] whose entries are all below _TINY in magnitude set
    to 0 (a whole column, so that its dynamics are not cut). Returns whether any is left."""
    n, m2, B = X.shape
    left = False
    for j in range(m2):
        for b in range(B):
            big = 0.0
            for i in range(n):
                big = max(big, abs(X[i, j, b]))
            keep = big > _TINY
            for i in range(n):
                out[i, j, b] = X[i, j, b] if keep else 0.0
            left = left or keep
    return left


@njit(cache=True)
def forward_gains(Phi, Q, W, rho, P_out, K_out, Finv_out, V_out, X_out):  # pragma: no cover
    """Covariance filter from a known x_0, with the n regressor columns carried along.

    Fills P_out, K_out, Finv_out and, for the first kX knots, V_out and X_out (M, n, n, G),
    the predicted states of the regressor columns (module docstring). The columns are the
    filter's memory of the initial state: they start at 1 and decay; below _TINY they are 0,
    and from knot kX on all of them are (V and X are not written there). Returns (S (n, n, G),
    the information `sum_k V_k V_k^T / F_k` about the free initial state, kX).
    """
    M, G = W.shape
    n = Phi.shape[1]
    P = np.zeros((n, n, G))
    aX = np.zeros((n, n, G))
    for i in range(n):
        aX[i, i, :] = 1.0
    tmp, tmp2 = np.empty((n, n, G)), np.empty((n, n, G))
    S = np.zeros((n, n, G))
    kX = M
    for k in range(M):
        for g in range(G):
            w = W[k, g]
            Finv_out[k, g] = 1.0 / (P[0, 0, g] + rho[g] / w) if w > 0.0 else 0.0
        P_out[k] = P
        for i in range(n):
            for g in range(G):
                K_out[k, i, g] = P[i, 0, g] * Finv_out[k, g]
        live = k < kX
        if live:
            X_out[k] = aX
            for i in range(n):
                for g in range(G):
                    V_out[k, i, g] = -aX[0, i, g]
            for i in range(n):
                for j in range(n):
                    for g in range(G):
                        S[i, j, g] += V_out[k, i, g] * V_out[k, j, g] * Finv_out[k, g]
                        aX[i, j, g] += K_out[k, i, g] * V_out[k, j, g]
        for i in range(n):
            for j in range(n):
                for g in range(G):
                    # P - P e_0 e_0^T P / F, from the stored (predicted) copy
                    P[i, j, g] -= K_out[k, i, g] * P_out[k, 0, j, g]
        if k < M - 1:
            _sandwich(Phi, k, P, tmp, tmp2, False)
            for i in range(n):
                for j in range(n):
                    q = Q[k, i, j]
                    for g in range(G):
                        P[i, j, g] += q
            if live:
                _phi_x(Phi, k, aX, tmp, False)
                if not _flush(tmp, aX):
                    kX = k + 1
    return S, kX


@njit(cache=True)
def leverages(Phi, K, Finv, V, kX, Sinv, W, rho, diag_out, store):  # pragma: no cover
    """Backward pass for the smoother matrix: returns (G,) `sum_k (1 - S_kk)` over observed knots.

    With the free x_0, `1 - S_kk = (rho / W_k) (D_k - e_k^T Sinv e_k)` where `D_k = (V^-1)_kk`
    (the variance of the smoothing error, recursion N) and e_k the smoothing errors of the
    regressor columns (recursion rX, 0 from knot kX on, where V is). Sinv (n, n, G): inverse
    of `forward_gains`' S. With store, diag_out (M, G) receives S_kk (0 where W = 0).
    """
    M, G = W.shape
    n = Phi.shape[1]
    N = np.zeros((n, n, G))
    rX = np.zeros((n, n, G))
    tmp, tmp2 = np.empty((n, n, G)), np.empty((n, n, G))
    u = np.empty((n, G))
    e = np.empty((n, G))
    out = np.zeros(G)
    for k in range(M - 1, -1, -1):
        live = k < kX
        if k < M - 1:  # N <- Phi^T N Phi, rX <- Phi^T rX (at k = M-1 both are 0)
            _sandwich(Phi, k, N, tmp, tmp2, True)
            if live:
                _phi_x(Phi, k, rX, tmp, True)
                _flush(tmp, rX)
        for i in range(n):
            for g in range(G):
                u[i, g] = 0.0
                e[i, g] = V[k, i, g] * Finv[k, g] if live else 0.0
            for j in range(n):
                for g in range(G):
                    u[i, g] += N[i, j, g] * K[k, j, g]
                    if live:
                        e[i, g] -= K[k, j, g] * rX[j, i, g]
        for g in range(G):
            ku = 0.0
            for i in range(n):
                ku += K[k, i, g] * u[i, g]
            q = 0.0
            for i in range(n):
                for j in range(n):
                    q += e[i, g] * Sinv[i, j, g] * e[j, g]
            if W[k, g] > 0.0:
                one_minus = rho[g] / W[k, g] * (Finv[k, g] + ku - q)
                out[g] += one_minus
                if store:
                    diag_out[k, g] = 1.0 - one_minus
            for i in range(n):
                N[0, i, g] -= u[i, g]
                N[i, 0, g] -= u[i, g]
                rX[0, i, g] += e[i, g]
            N[0, 0, g] += ku + Finv[k, g]
    return out


@njit(cache=True)
def _switches(cols):  # pragma: no cover - compiled
    """How each row of cols (3, C) runs: (base (3,), kind (3,)) with kind 1 for the constant
    base (one gain set for every column), 2 for base + c (consecutive), 0 for neither. The
    kinds are loop-invariant, so the loops get plain, vectorised versions for the usual cases."""
    C = cols.shape[1]
    base = np.empty(3, dtype=np.int64)
    kind = np.empty(3, dtype=np.int64)
    for row in range(3):
        b = cols[row, 0]
        const, consec = True, True
        for c in range(C):
            const = const and cols[row, c] == b
            consec = consec and cols[row, c] == b + c
        base[row] = b
        kind[row] = 1 if const else (2 if consec else 0)
    return base, kind


@njit(inline="always")
def _at(cols, row, c, base, kind):  # pragma: no cover - compiled
    """cols[row, c], from its run (`_switches`) where it has one."""
    if kind[row] == 1:
        return base[row]
    if kind[row] == 2:
        return base[row] + c
    return cols[row, c]


@njit(cache=True)
def filter_data(Phi, K, Finv, V, kX, Y, cols, x0, A_out, at, A_at):  # pragma: no cover
    """Forward pass of the data from the reference initial states x0 (n, 1, C).

    cols (3, C): column c is channel cols[0, c] of Y, column cols[1, c] of the outputs and
    uses gain set cols[2, c] (a channel may come in several columns, with other gain sets).
    kX: the knot from which V is 0 (`forward_gains`).
    Fills A_out (M, m, *) with the first m components of the predicted states a_k (m = n to
    keep the smoothed states, 1 when only the residuals are wanted) and, where at (M,) is
    >= 0 (at may be empty), A_at[at[k]] (S, n, *) with the whole a_k; returns s (n, C) =
    `sum_k V_k v_k / F_k`, which gives the initial state `x0 + beta`, `beta = -Sinv s`. From
    that initial state the innovations are `v_k + V_k^T beta` and the predictions
    `a_k + X_k beta`: the passes are linear in the initial state, so this one pass serves both.
    """
    M, C = Y.shape[0], cols.shape[1]
    n = Phi.shape[1]
    m = A_out.shape[1]
    a = x0.copy()
    tmp = np.empty((n, 1, C))
    s = np.zeros((n, C))
    v = np.empty(C)
    fv = np.empty(C)
    base, kind = _switches(cols)
    some = at.shape[0] > 0
    for k in range(M):
        for i in range(m):
            for c in range(C):
                A_out[k, i, _at(cols, 1, c, base, kind)] = a[i, 0, c]
        if some and at[k] >= 0:
            for i in range(n):
                for c in range(C):
                    A_at[at[k], i, _at(cols, 1, c, base, kind)] = a[i, 0, c]
        for c in range(C):
            v[c] = Y[k, _at(cols, 0, c, base, kind)] - a[0, 0, c]
            fv[c] = v[c] * Finv[k, _at(cols, 2, c, base, kind)]
        for i in range(n):
            if k < kX:  # V is 0 from kX on
                for c in range(C):
                    s[i, c] += V[k, i, _at(cols, 2, c, base, kind)] * fv[c]
            for c in range(C):
                a[i, 0, c] += K[k, i, _at(cols, 2, c, base, kind)] * v[c]
        if k < M - 1:
            _phi_x(Phi, k, a, tmp, False)
            a, tmp = tmp, a
    return s


@njit(cache=True)
def smooth_data(Phi, gains, W, rho, beta, Y, cols, A, costates, at, A_at):  # pragma: no cover
    """Backward pass of the data: returns rss (C,), the weighted residual sum of squares.

    gains: (P, K, Finv, V, X, kX) of `forward_gains`; beta (n, C), cols, A, at and A_at as
    for `filter_data`; A_at[at[k]] becomes the smoothed state at knot k (the states at a few
    knots, e.g. a grid, without storing every knot's).
    `r_{k-1} = C^T u_k + Phi_k^T r_k` with the smoothing error
    `u_k = v_k / F_k - K_k^T Phi_k^T r_k`; the residual at knot k is
    `ybar_k - yhat_k = (rho / W_k) u_k`. Unless costates is empty, A (M, n, C) becomes the
    smoothed states `a_k + X_k beta + P_k r_{k-1}` and costates (M, n, C) receives r_k, the
    costate of the interval [s_k, s_{k+1}] (0 at the last knot): there the spline's control is
    `u(t) = B^T e^{A^T (s_{k+1} - t)} r_k`.
    """
    P, K, Finv, V, X, kX = gains
    M, C = Y.shape[0], cols.shape[1]
    n = Phi.shape[1]
    r = np.zeros((n, 1, C))
    tmp = np.zeros((n, 1, C))
    rss = np.zeros(C)
    u = np.empty(C)
    fi = np.empty(C)
    G = W.shape[1]
    scale = np.empty(G)
    store = costates.shape[0] > 0
    some = at.shape[0] > 0
    base, kind = _switches(cols)
    for k in range(M - 1, -1, -1):
        if store:
            for i in range(n):
                for c in range(C):
                    costates[k, i, _at(cols, 1, c, base, kind)] = r[i, 0, c]
        if k < M - 1:
            _phi_x(Phi, k, r, tmp, True)
            r, tmp = tmp, r
        for c in range(C):
            g = _at(cols, 2, c, base, kind)
            fi[c] = Finv[k, g]
            d = _at(cols, 1, c, base, kind)
            u[c] = (Y[k, _at(cols, 0, c, base, kind)] - A[k, 0, d]) * fi[c]
        live = k < kX  # V and X are 0 from kX on
        for i in range(n):
            for c in range(C):
                g = _at(cols, 2, c, base, kind)
                u[c] -= K[k, i, g] * r[i, 0, c]
                if live:
                    u[c] += V[k, i, g] * fi[c] * beta[i, c]
        for g in range(G):  # (rho / W)^2 W, 0 where no sample
            w = W[k, g]
            scale[g] = rho[g] * rho[g] / w if w > 0.0 else 0.0
        for c in range(C):
            r[0, 0, c] += u[c]
            rss[c] += scale[_at(cols, 2, c, base, kind)] * u[c] * u[c]
        if store:
            _smoothed(A[k], k, P, X, r, beta, live, cols, base, kind)
        if some and at[k] >= 0:
            _smoothed(A_at[at[k]], k, P, X, r, beta, live, cols, base, kind)
    return rss


@njit(inline="always")
def _smoothed(out, k, P, X, r, beta, live, cols, base, kind):  # pragma: no cover - compiled
    """out (n, *) holding the predicted state of knot k becomes the smoothed one:
    `+= P_k r_{k-1} + X_k beta` (X only while `live`), at the output columns of cols."""
    n, C = r.shape[0], r.shape[2]
    for i in range(n):
        for j in range(n):
            for c in range(C):
                g = _at(cols, 2, c, base, kind)
                d = _at(cols, 1, c, base, kind)
                out[i, d] += P[k, i, j, g] * r[j, 0, c]
                if live:
                    out[i, d] += X[k, i, j, g] * beta[j, c]
