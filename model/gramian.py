"""Kernel, Gramian (eq. 19) and null-space basis of the state-space smoothing spline.

The model is `x' = A x + B u`, `r = C x` with A in the companion form of eq. 8 (last row
`a_1..a_n`, so `a = 0` is a chain of n integrators), `B = e_n`, `C = e_1`. Times passed here are
already shifted so that the integration of eq. 11 starts at 0 (the earliest knot); the fit is
invariant to that shift because the initial state is free (docs/method.md §2.4).

All functions are pure and work on float64 tensors on whatever device their inputs are on.
"""

from __future__ import annotations

import math

import torch

#: Pairwise matrix exponentials are built in chunks of this many pairs (bounds memory).
_PAIR_CHUNK = 1 << 18


def companion(a: torch.Tensor) -> torch.Tensor:
    """Companion matrix of eq. 8: ones on the superdiagonal, last row `a_1..a_n`.

    a: (n,) companion coefficients -> (n, n).
    """
    n = a.shape[0]
    A = torch.zeros((n, n), dtype=a.dtype, device=a.device)
    if n > 1:
        A[:-1, 1:] = torch.eye(n - 1, dtype=a.dtype, device=a.device)
    A[-1, :] = a
    return A


def integrator_gramian(ti: torch.Tensor, tj: torch.Tensor, n: int) -> torch.Tensor:
    """Closed-form kernel `K(t_i, t_j)` of eq. 19 for a chain of n integrators.

    With `m = min(t_i, t_j)` (clamped at 0: no control acts before the origin) and
    `d = |t_i - t_j|`: `K = 1/((n-1)!)^2 * sum_k binom(n-1, k) d^(n-1-k) m^(n+k) / (n+k)`.
    ti: (P,) s, tj: (M,) s, both relative to the origin -> (P, M).
    """
    m = torch.clamp(torch.minimum(ti[:, None], tj[None, :]), min=0.0)
    d = (ti[:, None] - tj[None, :]).abs()
    if n == 2:
        # a^2 (3b - a) / 6 = a^2 (3 d + 2 a) / 6, written without b for accuracy.
        return m * m * (3.0 * d + 2.0 * m) / 6.0
    out = torch.zeros_like(m)
    for k in range(n):
        out += math.comb(n - 1, k) * d ** (n - 1 - k) * m ** (n + k) / (n + k)
    return out / math.factorial(n - 1) ** 2


def van_loan(A: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Controllability Gramian and transition matrix by Van Loan's block exponential.

    `expm([[-A, B B^T], [0, A^T]] h) = [[F11, F12], [0, F22]]`, `W(h) = F22^T F12
    = integral_0^h e^{A s} B B^T e^{A^T s} ds` and `e^{A h} = F22^T`.
    A: (n, n); h: (P,) s, h >= 0 -> (W (P, n, n), E (P, n, n)).
    """
    n = A.shape[0]
    block = torch.zeros((2 * n, 2 * n), dtype=A.dtype, device=A.device)
    block[:n, :n] = -A
    block[n - 1, 2 * n - 1] = 1.0  # B B^T = e_n e_n^T
    block[n:, n:] = A.T
    F = torch.linalg.matrix_exp(block[None] * h[:, None, None])
    F12 = F[:, :n, n:]
    F22 = F[:, n:, n:]
    return F22.transpose(1, 2) @ F12, F22.transpose(1, 2)


def _expm_rows(A: torch.Tensor, d: torch.Tensor, k: int) -> torch.Tensor:
    """First row of `A^k e^{A d}` for every entry of d: d (P, M) -> (P, M, n)."""
    n = A.shape[0]
    Ak = torch.linalg.matrix_power(A, k)
    flat = d.reshape(-1)
    rows = torch.empty((flat.shape[0], n), dtype=A.dtype, device=A.device)
    for start in range(0, flat.shape[0], _PAIR_CHUNK):
        part = flat[start : start + _PAIR_CHUNK]
        E = torch.linalg.matrix_exp(A[None] * part[:, None, None])
        rows[start : start + part.shape[0]] = (Ak[0:1] @ E)[:, 0, :]
    return rows.reshape(*d.shape, n)


def general_kernel(
    A: torch.Tensor, t: torch.Tensor, knots: torch.Tensor, derivative: int = 0
) -> torch.Tensor:
    """Kernel `d^k/dt^k K(t, s_j)` of eq. 19 for a general companion A (Van Loan).

    For `t >= s_j`: `C A^k e^{A (t - s_j)} W(s_j) C^T`; for `t < s_j`:
    `C A^k W(t) e^{A^T (s_j - t)} C^T` (valid for k < n, where `C A^(k-1) B = 0`, eq. 9).
    Costs one small matrix exponential per (t, s_j) pair: exact, but O(P M).
    t: (P,) s, knots: (M,) s, relative to the origin -> (P, M).
    """
    k = derivative
    Ak = torch.linalg.matrix_power(A, k)
    W_t, _ = van_loan(A, torch.clamp(t, min=0.0))
    W_s, _ = van_loan(A, torch.clamp(knots, min=0.0))
    W_t = torch.where((t < 0)[:, None, None], torch.zeros_like(W_t), W_t)
    d = (t[:, None] - knots[None, :]).abs()
    after = t[:, None] >= knots[None, :]
    # t >= s_j: row 0 of A^k e^{A d}, times column 0 of W(s_j).
    rows_after = _expm_rows(A, d, k)
    k_after = (rows_after * W_s[None, :, :, 0]).sum(-1)
    # t < s_j: row 0 of A^k W(t), times row 0 of e^{A d} (= column 0 of e^{A^T d}).
    rows_before = _expm_rows(A, d, 0)
    k_before = (rows_before * (Ak[0:1] @ W_t)[:, 0, None, :]).sum(-1)
    return torch.where(after, k_after, k_before)


def general_gramian(A: torch.Tensor, knots: torch.Tensor) -> torch.Tensor:
    """Gramian of eq. 19 for a general companion A: knots (M,) s -> (M, M), symmetric."""
    G = general_kernel(A, knots, knots)
    return 0.5 * (G + G.T)


def null_basis(
    A: torch.Tensor | None, t: torch.Tensor, n: int, derivative: int = 0
) -> torch.Tensor:
    """Free-initial-state basis `d^k/dt^k C e^{A t} e_l`, l = 0..n-1 (docs/method.md §2.4).

    For integrators (A None) this is the monomials `t^l / l!`. t: (P,) s -> (P, n).
    """
    k = derivative
    if A is None:
        cols = []
        for power in range(n):
            if power < k:
                cols.append(torch.zeros_like(t))
            else:
                cols.append(t ** (power - k) / math.factorial(power - k))
        return torch.stack(cols, dim=1)
    Ak = torch.linalg.matrix_power(A, k)
    E = torch.linalg.matrix_exp(A[None] * t[:, None, None])
    return (Ak[0:1] @ E)[:, 0, :]


def kernel(
    A: torch.Tensor | None, t: torch.Tensor, knots: torch.Tensor, n: int, derivative: int = 0
) -> torch.Tensor:
    """`d^k/dt^k K(t, s_j)`: closed form for integrators (k = 0), Van Loan otherwise."""
    if A is None and derivative == 0:
        return integrator_gramian(t, knots, n)
    if A is None:
        A = companion(torch.zeros(n, dtype=t.dtype, device=t.device))
    return general_kernel(A, t, knots, derivative)
