"""Normal projection of samples onto the model curve (eq. 20-21, docs/method.md §5.3).

For a sample at model time t with standardised values alpha (one group of channels: the
position, velocity and effort of a joint, or the CoM), find the model time s that minimises

    f(s) = c^2 (s - t)^2 + ||r(s) - alpha||^2,     |s - t| <= Delta,

(time and value with an explicit scale c, in standardised units per second). At the minimum
`(r(s) - alpha, c (s - t))` is orthogonal to the curve's tangent `(r'(s), c)` in (time, value)
space, which is eq. 20-21 read at s. Departure from the paper: eq. 20 divides by ||r'||, which is
0 wherever the robot stands still; with the time term f'' >= 2 c^2 > 0 there, so Newton's step
is defined everywhere and simply returns s = t.

A coarse grid over the window picks the basin (a gait revisits the same values, so f has several
local minima), then Newton steps with the closed-form r', r'' polish it; a step is kept only if
it lowers f, so the result is never worse than the grid's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from trajcheck.eval.detect.curve import GridCurve, horner, piece
from trajcheck.eval.detect.kernel import project_samples

__all__ = ["GroupedCurve", "group_curve", "project", "project_cpu"]

#: Candidate evaluations (pairs x grid points) done at once in the coarse search.
_CHUNK_ELEMENTS = 1 << 20


@dataclass(frozen=True)
class GroupedCurve:
    """A GridCurve rearranged by channel group, for fast row gathers.

    s0, h: first node and spacing, seconds. nodes: (K * G, d) node values, row k * G + g.
    coef: ((K - 1) * G, d * 4) cubic coefficients of piece k, row k * G + g. mask: (G, d).
    """

    s0: float
    h: float
    n_nodes: int
    nodes: torch.Tensor
    coef: torch.Tensor
    mask: torch.Tensor

    @property
    def shape(self) -> tuple[int, int]:
        """(G, d)."""
        return self.mask.shape[0], self.mask.shape[1]

    def evaluate(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """r, r', r'' of every group at model times s: (n, G) seconds -> (n, G, d) each."""
        G, d = self.shape
        k, u = piece(s, self.s0, self.h, self.n_nodes - 1)
        rows = (k * G + torch.arange(G, device=s.device)[None, :]).reshape(-1)
        a = self.coef.index_select(0, rows).reshape(*s.shape, d, 4)
        return horner(a, u.unsqueeze(-1), self.h)


def group_curve(curve: GridCurve, columns: torch.Tensor, mask: torch.Tensor) -> GroupedCurve:
    """Rearrange `curve` (K, C) into groups: columns, mask (G, d) name each group's channels."""
    K = curve.value.shape[0]
    G, d = columns.shape
    m = mask.to(curve.value.device)
    nodes = curve.value[:, columns] * m  # (K, G, d); padding members are 0
    coef = curve.coefficients()[:, columns] * m[None, :, :, None]  # (K - 1, G, d, 4)
    return GroupedCurve(
        curve.s0,
        curve.h,
        K,
        nodes.reshape(K * G, d).contiguous(),
        coef.reshape((K - 1) * G, d * 4).contiguous(),
        mask,
    )


def project(
    curve: GroupedCurve,
    t: torch.Tensor,
    z: torch.Tensor,
    *,
    columns: torch.Tensor,
    c: torch.Tensor,
    window_s: float,
    support: tuple[float, float],
    n_grid: int = 21,
    newton_steps: int = 3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Project samples onto the curve, group by group.

    curve: the model in standardised units, by group. t: (N,) model time of each sample,
    seconds. z: (N, C) standardised values, NaN = missing. columns: (G, d) channel index of each
    group member (the mask is the curve's). c: (G,) time scale per group, standardised units
    per second. window_s: Delta, seconds. support: (lo, hi) model-time span s may take.
    Returns s: (N, G) projected model time, seconds; e: (N, G, d) residual alpha - r(s)
    (NaN where the channel is missing or not a real member).

    The coarse grid has spacing delta = 2 Delta / (n_grid - 1) and contains offset 0. A grid
    point at offset o costs at least c^2 o^2, so where the cost at offset 0 is below c^2 delta^2
    no other grid point can win: those (sample, group) pairs skip the grid with the same
    result. On normal data that is almost all of them.
    """
    device = z.device
    N = z.shape[0]
    G, d = curve.shape
    J = n_grid
    offsets = torch.linspace(-window_s, window_s, J, dtype=torch.float64, device=device)
    delta = 2.0 * window_s / max(J - 1, 1)
    c2 = (c.to(device) ** 2).to(torch.float64)
    real = curve.mask.to(device)
    lo, hi = support
    garange = torch.arange(G, device=device)
    alpha = z[:, columns.to(device)]  # (N, G, d)
    w = (~torch.isnan(alpha)) & real[None]
    alpha0 = torch.where(w, alpha, torch.zeros_like(alpha))
    wf = w.to(torch.float64)

    # Coarse search where it can matter.
    idx0 = ((t - curve.s0) / curve.h).round().clamp(0, curve.n_nodes - 1).long()
    v0 = curve.nodes.index_select(0, (idx0[:, None] * G + garange).reshape(-1)).reshape(N, G, d)
    f0 = (wf * (v0 - alpha0) ** 2).sum(-1)
    off_t = ((t < lo) | (t > hi))[:, None]
    need = (f0 >= c2[None, :] * delta * delta) | off_t
    best = torch.zeros(N, G, dtype=torch.float64, device=device)
    ip, gp = need.nonzero(as_tuple=True)
    chunk = max(1, _CHUNK_ELEMENTS // J)
    for a in range(0, ip.shape[0], chunk):
        i, g = ip[a : a + chunk], gp[a : a + chunk]
        cand = t[i, None] + offsets[None, :]  # (P, J)
        idx = ((cand - curve.s0) / curve.h).round().clamp(0, curve.n_nodes - 1).long()
        vals = curve.nodes.index_select(0, (idx * G + g[:, None]).reshape(-1)).reshape(-1, J, d)
        diff = vals - alpha0[i, g][:, None, :]
        cost = (wf[i, g][:, None, :] * diff * diff).sum(-1) + c2[g][:, None] * offsets**2
        cost = cost.masked_fill((cand < lo) | (cand > hi), float("inf"))
        best[i, g] = offsets[cost.argmin(dim=1)]

    # Newton polish; a step is kept only where it lowers f.
    tg = t[:, None]
    s_lo = torch.clamp(tg - window_s, min=lo)
    s_hi = torch.clamp(tg + window_s, max=hi)
    s = torch.minimum(torch.maximum(tg + best, s_lo), s_hi)
    r, dr, ddr = curve.evaluate(s)
    res = (r - alpha0) * wf
    f = c2 * (s - tg) ** 2 + (res * res).sum(-1)
    for _ in range(newton_steps):
        g1 = 2.0 * c2 * (s - tg) + 2.0 * (res * dr).sum(-1)
        g2 = 2.0 * c2 + 2.0 * (wf * dr * dr + res * ddr).sum(-1)
        step = torch.where(g2 > 0, -g1 / g2, -g1 / (2.0 * c2)).clamp(-delta, delta)
        s_new = torch.minimum(torch.maximum(s + step, s_lo), s_hi)
        r_n, dr_n, ddr_n = curve.evaluate(s_new)
        res_n = (r_n - alpha0) * wf
        f_new = c2 * (s_new - tg) ** 2 + (res_n * res_n).sum(-1)
        better = f_new < f
        b3 = better[..., None]
        s, f = torch.where(better, s_new, s), torch.where(better, f_new, f)
        r, dr, ddr = torch.where(b3, r_n, r), torch.where(b3, dr_n, dr), torch.where(b3, ddr_n, ddr)
        res = torch.where(b3, res_n, res)
    e = torch.where(w, alpha - r, torch.full_like(r, float("nan")))
    return s, e


def project_cpu(
    curve: GroupedCurve,
    t: torch.Tensor,
    z: torch.Tensor,
    *,
    columns: torch.Tensor,
    c: torch.Tensor,
    window_s: float,
    support: tuple[float, float],
    n_grid: int = 21,
    newton_steps: int = 3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """`project` by the compiled loops of `kernel.project_samples` on the CPU: the same
    arguments and results (s (N, G) seconds, e (N, G, d)) by the same steps, one pass over the
    samples instead of whole-run tensors. Where a step changes f by rounding alone one path may
    keep it and the other not: s then differs by ~1e-9 s at the same f (to 1e-12, tested)."""
    G, d = curve.shape
    K = curve.n_nodes

    def a(x: torch.Tensor, dtype: type = np.float64) -> np.ndarray:
        return np.ascontiguousarray(x.detach().cpu().numpy(), dtype=dtype)

    N = t.shape[0]
    s = np.empty((N, G))
    e = np.empty((N, G, d))
    offsets = torch.linspace(-window_s, window_s, n_grid, dtype=torch.float64)
    project_samples(
        a(t), a(z), a(columns, np.int64), a(curve.mask, np.bool_), a(c.to(torch.float64) ** 2),
        a(offsets), float(window_s), float(support[0]), float(support[1]), curve.s0, curve.h,
        a(curve.nodes).reshape(K, G, d), a(curve.coef).reshape(K - 1, G, d, 4),
        int(newton_steps), s, e,
    )  # fmt: skip
    return torch.from_numpy(s), torch.from_numpy(e)
