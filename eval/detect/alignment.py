"""Time offset of a new run against the stored model curve.

The model was fitted with its training runs registered (`trajcheck.model.fit_runs`); a run to
score is registered the same way against the stored curve: find the offset o that minimises the
robust mean squared standardised error `mean_i min(mean_c (z_ic - r_c(t_i + o))^2, 1)` over the
samples that fall inside the model's support. A coarse scan over [-max_offset, max_offset] picks
the basin, a fine scan around it refines it. Clipping each sample's error at 1 (one standard
deviation of the channel's spread) keeps a fall or a fault from dragging the offset: registration
should align the normal part of the run.
"""

from __future__ import annotations

import torch

from trajcheck.eval.detect.curve import GridCurve

__all__ = ["REGISTER_COARSE_S", "REGISTER_FINE_S", "REGISTER_SUBSAMPLE", "register_offset"]

#: Samples used for registration (spread evenly over the run); enough to pin the offset.
REGISTER_SUBSAMPLE = 400
#: Steps of the coarse and the fine scan of offsets, seconds.
REGISTER_COARSE_S, REGISTER_FINE_S = 0.01, 0.0005


def _cost(
    curve: GridCurve,
    t: torch.Tensor,
    z: torch.Tensor,
    offsets: torch.Tensor,
    support: tuple[float, float],
    *,
    nearest: bool,
) -> torch.Tensor:
    """Robust mean squared error per candidate offset. t: (n,), z: (n, C), offsets: (J,).

    nearest: read the curve at the nearest node (the coarse scan) instead of the cubic.
    """
    s = t[None, :] + offsets[:, None]  # (J, n)
    if nearest:
        K = curve.value.shape[0]
        idx = ((s - curve.s0) / curve.h).round().clamp(0, K - 1).long()
        r = curve.value.index_select(0, idx.reshape(-1)).reshape(*s.shape, -1)
    else:
        r, _, _ = curve.evaluate(s)  # (J, n, C)
    diff = r - z[None]
    present = ~torch.isnan(diff)
    sq = torch.where(present, diff * diff, torch.zeros_like(diff)).sum(-1)
    cnt = present.sum(-1)
    per = (sq / cnt.clamp(min=1)).clamp(max=1.0)
    inside = (s >= support[0]) & (s <= support[1]) & (cnt > 0)
    n_in = inside.sum(-1)
    cost = torch.where(inside, per, torch.zeros_like(per)).sum(-1) / n_in.clamp(min=1)
    # Candidates that leave much less of the run on the model than the best overlap are not
    # alignments (pushing the run off the model would otherwise "explain" its misfit).
    ok = (n_in * 2 >= n_in.max()) & (n_in > 0)
    return torch.where(ok, cost, torch.full_like(cost, float("inf")))


def register_offset(
    curve: GridCurve,
    t: torch.Tensor,
    z: torch.Tensor,
    *,
    max_offset_s: float,
    support: tuple[float, float],
    coarse_s: float = REGISTER_COARSE_S,
    fine_s: float = REGISTER_FINE_S,
) -> float:
    """Offset o (seconds) such that model time = t + o.

    curve: model in standardised units, C channels. t: (N,) seconds, sorted. z: (N, C)
    standardised values of the curve's channels (NaN = missing).
    Returns 0.0 when no candidate puts any of the run inside the model's support.
    """
    N = t.shape[0]
    if N == 0:
        return 0.0
    pick = torch.linspace(0, N - 1, min(N, REGISTER_SUBSAMPLE), device=t.device).round().long()
    ts, zs = t[pick], z[pick]
    n_coarse = round(2 * max_offset_s / coarse_s) + 1
    coarse = torch.linspace(-max_offset_s, max_offset_s, n_coarse, dtype=torch.float64).to(t)
    cost = _cost(curve, ts, zs, coarse, support, nearest=True)
    if not torch.isfinite(cost).any():
        return 0.0
    best = float(coarse[cost.argmin()])
    n_fine = round(2 * coarse_s / fine_s) + 1
    fine = best + torch.linspace(-coarse_s, coarse_s, n_fine, dtype=torch.float64).to(t)
    fine = fine.clamp(-max_offset_s, max_offset_s)
    cost = _cost(curve, ts, zs, fine, support, nearest=False)
    return float(fine[cost.argmin()])
