"""Tail probabilities of the sample score from a precomputed table, not scipy per sample.

The sample score is log(p) / log(beta) with p = P(F_{k, m} > x), the Hotelling tail of
docs/method.md §5.5 (k present channels, m = dof - k + 1 degrees of freedom, both real).
Scoring needs it for every (sample, group) and every (sample, channel): millions per run, so
it is read from a table built once per process from scipy's `fdtrc`:

    -log p = B(k, m, q) + R_k(log(1/m + 1e-5), sqrt(q)),   q = (m / 2) log(1 + k x / m),
    B(k, m, q) = q + (1 - k / 2) log(1 + q a / (a + q)),  a = m / 2,

where B holds the known shape of the law (for k = 2 it is exact: -log p = q, so k = 2 needs
no table; for m -> infinity, q -> k x / 2 and B -> the chi-square tail's leading terms) and R_k is
smooth and bounded, tabulated on a uniform grid in (log(1/m + 1e-5), sqrt(q)) (log-spaced in m
where the law's shape changes, linear in 1/m up to m = infinity) and read by tensor-product
cubic Lagrange interpolation. Measured error of the score (-log p / -log beta at beta = 0.01)
against scipy over m in [1, 1e15] and x in [6e-6, 3000]: at most 1e-7 (tested, <= 1e-6).
Scores saturate where scipy's do: p is floored at 1e-300, so -log p <= 690.78. m < 1 and
k > 3 (never in trajcheck's groups of <= 3 channels) take the exact continued fraction
(`_log_betainc`), slower.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import torch
from numba import njit
from scipy import special

__all__ = [
    "LOG_P_FLOOR",
    "TailTable",
    "neg_log_sf",
    "neg_log_sf_rows",
    "neg_log_sf_torch",
    "node_rows",
    "table_rows",
    "tail_table",
]

#: -log of the floor of p (1e-300), as `local_stats.predictive_score` floors it.
LOG_P_FLOOR = -math.log(1e-300)

# numba's cache (cache=True) keys a compiled function on its own file only: kernel.py's
# compiled score_pairs inlines these functions and constants, so after changing them here,
# touch kernel.py (or remove eval/detect/__pycache__/*.nb*) or it keeps the old ones.

#: Grid steps in mu = log(1/m + U0) and in sqrt(q); smallest m on the table (below: exact).
#: mu is uniform in log(1/m) where the law's shape changes (q ~ m / 2 for q up to 700) and
#: linear in 1/m near m = infinity (the first row), where the law is smooth in 1/m.
_H_MU, _H_SIG = 0.05, 0.025
_U0 = 1e-5
_M_MIN = 1.0
#: sqrt(q) past which -log p is beyond LOG_P_FLOOR for every k <= 3 and m >= 1 (tested).
_SIG_BIG = 27.0


class TailTable:
    """The tables R_1, R_3 of (mu, sqrt(q)) as numpy arrays and the grid they are on.

    lam0: first node of mu = log(1/m + 1e-5) (m = infinity); sig0 = 0.
    values: (2, n_mu, n_sig) for k = 1 and k = 3.
    """

    def __init__(self, lam0: float, values: np.ndarray) -> None:
        self.lam0 = lam0
        self.values = values

    def torch(self, device: torch.device | str) -> torch.Tensor:
        """The values as a float64 tensor on `device` (for `neg_log_sf_torch`)."""
        return torch.as_tensor(self.values, dtype=torch.float64, device=device)


def _base(k: np.ndarray | float, m: np.ndarray | float, q: np.ndarray | float) -> np.ndarray:
    a = 0.5 * np.asarray(m)
    return q + (1.0 - 0.5 * np.asarray(k)) * np.log1p(q * a / (a + q))


@lru_cache(maxsize=1)
def tail_table() -> TailTable:
    """The table (built once per process from scipy, ~0.5 s): R_k on the grid, k = 1 and 3."""
    mu0 = math.log(_U0)
    mu = mu0 + _H_MU * np.arange(round((math.log(1.0 / _M_MIN + _U0) - mu0) / _H_MU) + 3)
    sig = np.arange(0.0, _SIG_BIG + 3 * _H_SIG, _H_SIG)
    M, S = np.meshgrid(mu, sig, indexing="ij")
    u = np.maximum(np.exp(M) - _U0, 0.0)
    u[0] = 0.0  # the first row is m = infinity: the chi-square law
    q = S * S
    out = np.empty((2, *M.shape))
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        m = 1.0 / u
        for i, k in enumerate((1, 3)):
            x = m / k * np.expm1(2.0 * q * u)  # q -> x, inverse of q's definition
            p = np.where(u > 0, special.fdtrc(k, m, x), special.chdtrc(k, 2.0 * q))
            base = np.where(u > 0, _base(k, m, q), q + (1.0 - 0.5 * k) * np.log1p(q))
            # Past the floor the table is only the interpolation's margin: any finite
            # continuation will do (1e-323 is the smallest double).
            out[i] = -np.log(np.maximum(p, 1e-323)) - base
    return TailTable(mu0, out)


@njit(cache=True, nogil=True)
def _lagrange(t: float) -> tuple[float, float, float, float]:
    """Cubic Lagrange weights of nodes -1, 0, 1, 2 at t (0 <= t <= 1 inside)."""
    return (
        -t * (t - 1.0) * (t - 2.0) / 6.0,
        (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0,
        -(t + 1.0) * t * (t - 2.0) / 2.0,
        (t + 1.0) * t * (t - 1.0) / 6.0,
    )


@njit(cache=True, nogil=True)
def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta (modified Lentz), converged to 1e-15."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for it in range(1, 10000):
        m2 = 2.0 * it
        aa = it * (b - it) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + it) * (qab + it) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        de = d * c
        h *= de
        if abs(de - 1.0) < 1e-15:
            break
    return h


@njit(cache=True, nogil=True)
def _log_betainc(a: float, b: float, y: float, one_minus_y: float) -> float:
    """log I_y(a, b), the regularised incomplete beta, exactly (the slow path)."""
    if y <= 0.0:
        return -math.inf
    if one_minus_y <= 0.0:
        return 0.0
    front = (
        math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
        + a * math.log(y) + b * math.log(one_minus_y)
    )  # fmt: skip
    if y < (a + 1.0) / (a + b + 2.0):
        return front + math.log(_betacf(a, b, y) / a)
    rest = math.exp(front) * _betacf(b, a, one_minus_y) / b
    return math.log1p(-rest) if rest < 1.0 else -math.inf


@njit(cache=True, nogil=True)
def neg_log_sf(k: int, m: float, x: float, lam0: float, table: np.ndarray) -> float:
    """-log P(F_{k, m} > x), p floored at 1e-300 (<= LOG_P_FLOOR). k >= 1, m > 0, x >= 0.

    lam0, table: `tail_table()`'s lam0 and values.
    """
    if x <= 0.0:
        return 0.0
    if k == 2:
        v = 0.5 * m * math.log1p(2.0 * x / m)
        return v if v < LOG_P_FLOOR else LOG_P_FLOOR
    if k > 3 or m < _M_MIN:
        # Exact: P(F > x) = I_y(m / 2, k / 2), y = m / (m + k x).
        y = m / (m + k * x)
        v = -_log_betainc(0.5 * m, 0.5 * k, y, k * x / (m + k * x))
        return min(max(v, 0.0), LOG_P_FLOOR)
    il, w0, w1, w2, w3 = table_rows(m, lam0, table.shape[1])
    return neg_log_sf_rows(k, m, x, il, w0, w1, w2, w3, table)


@njit(cache=True, nogil=True)
def table_rows(m: float, lam0: float, n_mu: int) -> tuple[int, float, float, float, float]:
    """The table rows (first of 4) and their cubic weights for degrees of freedom m >= 1: what
    `neg_log_sf` computes per call, precomputed once per statistics node by the kernel."""
    fl = (math.log(1.0 / m + _U0) - lam0) / _H_MU
    il = min(max(math.floor(fl) - 1, 0), n_mu - 4)
    w0, w1, w2, w3 = _lagrange(fl - il - 1.0)
    return il, w0, w1, w2, w3


@njit(cache=True, nogil=True)
def neg_log_sf_rows(
    k: int, m: float, x: float, il: int, w0: float, w1: float, w2: float, w3: float,
    table: np.ndarray,
) -> float:  # fmt: skip
    """`neg_log_sf` for k in (1, 3), m >= 1, with m's rows and weights (`table_rows`)."""
    if x <= 0.0:
        return 0.0
    q = 0.5 * m * math.log1p(k * x / m)
    sig = math.sqrt(q)
    if sig >= _SIG_BIG:
        return LOG_P_FLOOR
    kk = 0 if k == 1 else 1
    n_sig = table.shape[2]
    fs = sig * (1.0 / _H_SIG)
    js = min(max(int(fs) - 1, 0), n_sig - 4)  # int() is floor here: fs >= 0
    s0, s1, s2, s3 = _lagrange(fs - js - 1.0)
    r = 0.0
    for a in range(4):
        wl = w0 if a == 0 else w1 if a == 1 else w2 if a == 2 else w3
        row = table[kk, il + a]
        r += wl * (s0 * row[js] + s1 * row[js + 1] + s2 * row[js + 2] + s3 * row[js + 3])
    half = 0.5 * m
    v = r + q + (1.0 - 0.5 * k) * math.log1p(q * half / (half + q))
    return min(max(v, 0.0), LOG_P_FLOOR)


@njit(cache=True)
def node_rows(m: np.ndarray, k: int, lam0: float, n_mu: int) -> tuple[np.ndarray, np.ndarray]:
    """`table_rows` of every m (a flat array): (rows (n,) int64, -1 where the fast path does not
    apply (m < 1, k not 1 or 3); weights (n, 4))."""
    flat = m
    il = np.full(flat.size, -1, np.int64)
    w = np.zeros((flat.size, 4))
    if k == 1 or k == 3:
        for i in range(flat.size):
            if flat[i] >= _M_MIN and math.isfinite(flat[i]):
                row, w0, w1, w2, w3 = table_rows(flat[i], lam0, n_mu)
                il[i] = row
                w[i, 0], w[i, 1], w[i, 2], w[i, 3] = w0, w1, w2, w3
    return il, w


def neg_log_sf_torch(
    k: torch.Tensor, m: torch.Tensor, x: torch.Tensor, table: torch.Tensor, lam0: float
) -> torch.Tensor:
    """`neg_log_sf` on tensors of one shape, on their device (the GPU path: no scipy, no copy).

    k: present channels (1..3), m: degrees of freedom (>= 1 on the table; smaller m is read as
    1 here: an approximation the CPU kernel does not make), x >= 0. table: `tail_table()`
    values on the same device.
    """
    kf = k.to(x.dtype)
    mm = m.clamp(min=_M_MIN)
    q = 0.5 * mm * torch.log1p(kf * x.clamp(min=0.0) / mm)
    sig = q.sqrt()
    n_lam, n_sig = table.shape[1:]
    fl = (torch.log(1.0 / mm + _U0) - lam0) / _H_MU
    fs = sig / _H_SIG
    il = (fl.floor().long() - 1).clamp(0, n_lam - 4)
    js = (fs.floor().long() - 1).clamp(0, n_sig - 4)
    tl, ts = fl - il - 1.0, fs - js - 1.0
    wl = torch.stack([-tl * (tl - 1) * (tl - 2) / 6, (tl + 1) * (tl - 1) * (tl - 2) / 2,
                      -(tl + 1) * tl * (tl - 2) / 2, (tl + 1) * tl * (tl - 1) / 6])  # fmt: skip
    ws = torch.stack([-ts * (ts - 1) * (ts - 2) / 6, (ts + 1) * (ts - 1) * (ts - 2) / 2,
                      -(ts + 1) * ts * (ts - 2) / 2, (ts + 1) * ts * (ts - 1) / 6])  # fmt: skip
    which = (k == 3).long()
    flat = table.reshape(-1)
    r = torch.zeros_like(x)
    for a in range(4):
        for b in range(4):
            idx = (which * n_lam + il + a) * n_sig + js + b
            r = r + wl[a] * ws[b] * flat[idx.clamp(0, flat.numel() - 1)]
    half = 0.5 * mm
    v = r + q + (1.0 - 0.5 * kf) * torch.log1p(q * half / (half + q))
    v = torch.where(k == 2, q, v)
    v = torch.where(sig >= _SIG_BIG, torch.full_like(v, LOG_P_FLOOR), v)
    return torch.where(x > 0, v.clamp(0.0, LOG_P_FLOOR), torch.zeros_like(v))
