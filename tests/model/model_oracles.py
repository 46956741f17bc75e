"""Independent oracles for the exact spline: a 40-digit Reinsch solve and dense numpy solves."""

from __future__ import annotations

import mpmath as mp
import numpy as np


def _reinsch_system(t: list, w: list, lam: mp.mpf) -> tuple[list, list]:
    """Band (m, 3) of `R + lam Q^T W^-1 Q` and the columns of Q (Green & Silverman 1994, §2.3)."""
    h = [t[i + 1] - t[i] for i in range(len(t) - 1)]
    m = len(t) - 2
    cols = [{j: 1 / h[j], j + 1: -1 / h[j] - 1 / h[j + 1], j + 2: 1 / h[j + 1]} for j in range(m)]
    band = [[mp.mpf(0)] * 3 for _ in range(m)]
    for i in range(m):
        band[i][0] += (h[i] + h[i + 1]) / 3
        if i + 1 < m:
            band[i][1] += h[i + 1] / 6
        for d in range(3):
            if i + d < m:
                band[i][d] += lam * sum(
                    v * cols[i + d][r] / w[r] for r, v in cols[i].items() if r in cols[i + d]
                )
    return band, cols


def _banded_solve(band: list, b: list) -> list:
    """Solve the symmetric pentadiagonal system (LDL^T, bandwidth 2) in mp arithmetic."""
    m = len(b)
    L = [[mp.mpf(0)] * 3 for _ in range(m)]
    D = [mp.mpf(0)] * m
    for i in range(m):
        for d in (2, 1):
            j = i - d
            if j < 0:
                continue
            s = band[j][d]
            for dd in (1, 2):
                k = j - dd
                if k >= 0 and i - k <= 2:
                    s -= L[i][i - k] * L[j][dd] * D[k]
            L[i][d] = s / D[j]
        D[i] = band[i][0] - sum(L[i][d] ** 2 * D[i - d] for d in (1, 2) if i - d >= 0)
    z = []
    for i in range(m):
        z.append(b[i] - sum(L[i][d] * z[i - d] for d in (1, 2) if i - d >= 0))
    g = [z[i] / D[i] for i in range(m)]
    for i in range(m - 1, -1, -1):
        g[i] -= sum(L[i + d][d] * g[i + d] for d in (1, 2) if i + d < m)
    return g


def reinsch_values(
    t: np.ndarray, y: np.ndarray, w: np.ndarray, lam: float, dps: int = 40
) -> np.ndarray:
    """Natural cubic smoothing spline at its (sorted, distinct) knots, computed with `dps` digits.

    Minimises `sum w (y - f)^2 + lam int f''^2` (scipy's and trajcheck's convention): with the
    second derivatives g at the interior knots, `(R + lam Q^T W^-1 Q) g = Q^T y` and
    `f = y - lam W^-1 Q g`. Returns (N,) float64.
    """
    with mp.workdps(dps):
        tm = [mp.mpf(float(x)) for x in t]
        ym = [mp.mpf(float(x)) for x in y]
        wm = [mp.mpf(float(x)) for x in w]
        lm = mp.mpf(float(lam))
        band, cols = _reinsch_system(tm, wm, lm)
        g = _banded_solve(band, [sum(v * ym[r] for r, v in c.items()) for c in cols])
        f = list(ym)
        for j, c in enumerate(cols):
            for r, v in c.items():
                f[r] -= lm * v * g[j] / wm[r]
        return np.array([float(x) for x in f])


def dense_hat_matrix(t: np.ndarray, w: np.ndarray, rho: float) -> np.ndarray:
    """Smoother matrix of the order-2 spline on distinct sorted t by the dense bordered system
    (docs/method.md §2.4), column by column: (N, N)."""
    s = t - t[0]
    lo, hi = np.minimum.outer(s, s), np.maximum.outer(s, s)
    G = lo**2 * (3 * hi - lo) / 6
    T = np.stack([np.ones_like(s), s], axis=1)
    N = len(t)
    system = np.block([[G + rho * np.diag(1 / w), T], [T.T, np.zeros((2, 2))]])
    sol = np.linalg.solve(system, np.vstack([np.eye(N), np.zeros((2, N))]))
    return G @ sol[:N] + T @ sol[N:]
