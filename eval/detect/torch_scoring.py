"""The torch scoring path: whole-run tensors, on any device (CUDA's path, and the tests' oracle).

`group_scores(model, t, z)` does docs/method.md §5.3-5.7 with whole-run torch tensors, as
trajcheck always has: register the run, project each group onto the model curve, squared
Mahalanobis distance of the residual to the local residual distribution (eq. 22), whether each
(sample, group) can be judged, the predictive tail probability and its leave-one-out map, and each
channel's own excess score. tails="scipy" reads the tail probabilities from scipy on the CPU (the
oracle the fused CPU kernel, `kernel.score_pairs`, is tested against); tails="table" from
`tails.neg_log_sf_torch` on the tensors' own device (the GPU path: nothing leaves the device
until the scores are done).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from trajcheck.eval.detect.alignment import register_offset
from trajcheck.eval.detect.local_stats import (
    TAIL_KNOTS,
    LocalStats,
    calibrated_score,
    predictive_score,
)
from trajcheck.eval.detect.projection import project
from trajcheck.eval.detect.tails import neg_log_sf_torch, tail_table

if TYPE_CHECKING:
    from trajcheck.eval.detect.scoring import ScoringModel

__all__ = ["GroupScores", "group_scores"]

#: (offset seconds, tm (N,) model time, group scores (N, G), channel excess (N, C)), numpy.
GroupScores = tuple[float, np.ndarray, np.ndarray, np.ndarray]


def group_scores(
    model: ScoringModel, t: torch.Tensor, z: torch.Tensor, *, tails: str = "scipy"
) -> GroupScores:
    """Score one run's samples on the model's device. t: (N,) seconds, sorted;
    z: (N, C) standardised values, NaN = missing. Returns `GroupScores` (NaN = unknown)."""
    offset, tm, s, e = _align_and_project(model, t, z)
    N, G, _ = e.shape
    st = model.stats
    node, inside = st.node(s)  # (N, G)
    g_idx = torch.arange(G, device=s.device)[None, :].expand(N, G)
    u = e - st.mean[node, g_idx]  # (N, G, d)
    present = ~torch.isnan(u)
    n_present = present.sum(-1)
    d2 = _mahalanobis(st, node, g_idx, u, present, n_present)
    n_runs = st.n_runs[node, g_idx]
    known = _known(model, tm, inside, n_runs, n_present, g_idx)
    dof = st.dof[node, g_idx]  # effective degrees of freedom (§5.5)
    sd = torch.diagonal(st.cov[node, g_idx], dim1=-2, dim2=-1).sqrt()
    zc = u / sd
    dof_c = st.dof_channel[node, g_idx]  # (N, G, d), docs/method.md §7
    if tails == "scipy":
        ratio = predictive_score(
            np.where(known.cpu().numpy(), d2.cpu().numpy(), np.nan),
            dof.cpu().numpy(),
            n_present.cpu().numpy(),
            model.beta,
        )
        ratio = calibrated_score(ratio, st.tail.cpu().numpy(), model.beta)  # §5.5 tail
        known_c = known.cpu().numpy()[..., None]
        excess = predictive_score(
            np.where(known_c, (zc * zc).cpu().numpy(), np.nan),
            dof_c.cpu().numpy(),
            np.ones(dof_c.shape),
            model.beta,
        )
    else:
        ratio = _table_score(d2, dof, n_present, known, model.beta)
        ratio = _calibrated_torch(ratio, st.tail, model.beta).cpu().numpy()
        ones = torch.ones_like(dof_c, dtype=torch.long)
        excess = _table_score(zc * zc, dof_c, ones, known[..., None].expand_as(dof_c), model.beta)
        excess = excess.cpu().numpy()
    C = model.mean.shape[0]
    channel_excess = np.full((N, C), np.nan)
    mask = model.mask.cpu().numpy()
    channel_excess[:, model.columns.cpu().numpy()[mask]] = excess[:, mask]
    return offset, tm.cpu().numpy(), ratio, channel_excess


def _table_score(
    d2: torch.Tensor, dof: torch.Tensor, k: torch.Tensor, known: torch.Tensor, beta: float
) -> torch.Tensor:
    """`local_stats.predictive_score` from the tail table, on the tensors' device."""
    kf = k.to(d2.dtype)
    ok = known & (dof > kf - 1) & (k > 0) & torch.isfinite(d2) & (d2 >= -1e-9)
    m = torch.where(ok, dof - kf + 1, torch.ones_like(dof))
    x = torch.where(ok, d2.clamp(min=0.0) * m / (dof * kf), torch.zeros_like(d2))
    table = tail_table()
    nlp = neg_log_sf_torch(k.clamp(1, 3), m, x, table.torch(d2.device), table.lam0)
    return torch.where(ok, nlp / -np.log(beta), torch.full_like(nlp, float("nan")))


def _calibrated_torch(score: torch.Tensor, tail: torch.Tensor, beta: float) -> torch.Tensor:
    """`local_stats.calibrated_score` on tensors: (N, G) scores through each group's (G, J)
    table, linear in log p between the knots (TAIL_KNOTS are uniform in log p, so the piece
    is an index, not a search)."""
    lb = float(np.log(beta))
    lk = torch.as_tensor(np.log(TAIL_KNOTS), dtype=score.dtype, device=score.device)
    J = lk.shape[0]
    lp = score * lb
    pos = ((lk[0] - lp) / (lk[0] - lk[1])).nan_to_num(0.0).clamp(0, J - 1)
    j = pos.floor().long().clamp(max=J - 2)
    frac = pos - j
    G = score.shape[1]
    g = torch.arange(G, device=score.device)[None, :].expand_as(j)
    y = tail[g, j] + frac * (tail[g, j + 1] - tail[g, j])
    y = torch.where(lp < lk[-1], tail[:, -1][None, :] + (lp - lk[-1]), y)
    return torch.where(torch.isnan(score), score, y.clamp(max=0.0) / lb)


def _align_and_project(
    model: ScoringModel, t: torch.Tensor, z: torch.Tensor
) -> tuple[float, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Register the run, then project every group (docs/method.md §5.7, §5.3).

    z: (N, C) standardised values. Returns (offset seconds, tm (N,) model time = t + offset,
    s (N, G) projected model time, e (N, G, d) residual about the curve).
    """
    offset = register_offset(
        model.register_curve,
        t,
        z[:, model.register_columns],
        max_offset_s=model.max_offset_s,
        support=model.support,
    )
    tm = t + offset
    s, e = project(
        model.grouped,
        tm,
        z,
        columns=model.columns,
        c=model.c,
        window_s=model.window_s,
        support=model.support,
        n_grid=model.n_grid,
    )
    return offset, tm, s, e


def _mahalanobis(
    st: LocalStats,
    node: torch.Tensor,
    g_idx: torch.Tensor,
    u: torch.Tensor,
    present: torch.Tensor,
    n_present: torch.Tensor,
) -> torch.Tensor:
    """(N, G) squared Mahalanobis distance of the residual u (N, G, d) about the local mean at
    each sample's statistics node, over the present channels only (docs/method.md §5.5)."""
    d = u.shape[-1]
    u0 = torch.where(present, u, torch.zeros_like(u))
    full = n_present == d
    d2 = torch.einsum("ngi,ngij,ngj->ng", u0, st.precision[node, g_idx], u0)
    partial = (~full) & (n_present > 0)
    if partial.any():
        # Missing channels: decouple them (unit variance, no covariance) and zero their
        # residual, which is exactly the Mahalanobis distance of the present sub-vector.
        cov = st.cov[node[partial], g_idx[partial]]
        keep = present[partial]
        pair = keep[:, :, None] & keep[:, None, :]
        eye = torch.eye(d, dtype=cov.dtype, device=cov.device).expand_as(cov)
        cov = torch.where(pair, cov, eye)
        sol = torch.linalg.solve(cov, u0[partial][..., None])[..., 0]
        d2[partial] = (u0[partial] * sol).sum(-1)
    return d2


def _known(
    model: ScoringModel,
    tm: torch.Tensor,
    inside: torch.Tensor,
    n_runs: torch.Tensor,
    n_present: torch.Tensor,
    g_idx: torch.Tensor,
) -> torch.Tensor:
    """(N, G) True where a (sample, group) can be judged (docs/method.md §5.6): the projected
    and the registered time on the statistics grid, a channel present, enough runs at both."""
    N, G = n_runs.shape
    st = model.stats
    node_t, inside_t = st.node(tm[:, None].expand(N, G))
    n_runs_t = st.n_runs[node_t, g_idx]
    return (
        inside
        & inside_t
        & (n_present > 0)
        & (n_runs >= model.min_runs)
        & (n_runs_t >= model.min_runs)
        & (n_runs > n_present)
    )
