"""The engine-neutral scoring core: one batch of runs in the lake's layout -> scores.

`score_frame(detector, df)` is pure with respect to I/O: the local engine (`engines.local`) and
the Ray engine (`engines.ray`) call it on batches of runs and only differ in how they read and
write. Per sample (docs/method.md §5.5-5.7): register the run, project each group onto the model
curve, Mahalanobis distance of the residual to the local residual distribution (eq. 22),
threshold by the predictive quantile (eq. 23 corrected), label. Per run (docs/method.md §6): the
calibrated statistic, verdict, first alarm and the channels that contribute most.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import torch

from trajcheck.eval.detect.alignment import register_offset
from trajcheck.eval.detect.calibration import first_alarm, run_mean_statistic, run_statistic
from trajcheck.eval.detect.curve import GridCurve
from trajcheck.eval.detect.labels import LABELS, missing_channels, run_verdict, verdict_reason
from trajcheck.eval.detect.local_stats import LocalStats, calibrated_score, predictive_score
from trajcheck.eval.detect.projection import GroupedCurve, group_curve, project
from trajcheck.eval.errors import MissingChannelsError
from trajcheck.model.threads import compute_threads

if TYPE_CHECKING:
    from trajcheck.eval.detect.estimator import Detector

__all__ = [
    "LABELS",
    "RunScores",
    "ScoringModel",
    "score_frame",
    "score_run",
]


@dataclass(frozen=True)
class ScoringModel:
    """Everything scoring needs, as tensors on one device.

    curve: model curve, standardised, C channels. stats: local residual distribution.
    columns, mask: (G, d) channel index of each group member, True where real.
    c: (G,) projection time scale, standardised units per second. mean, scale: (C,)
    standardisation. register_columns: (C',) channels used for registration.
    quantile: (n_max + 1, d + 1) predictive quantile of D^2 by runs n and dimension d.
    support: (lo, hi) model time span of the training data, seconds.
    """

    curve: GridCurve
    stats: LocalStats | None
    columns: torch.Tensor
    mask: torch.Tensor
    c: torch.Tensor
    mean: torch.Tensor
    scale: torch.Tensor
    register_columns: torch.Tensor
    quantile: torch.Tensor
    support: tuple[float, float]
    window_s: float
    n_grid: int
    max_offset_s: float
    min_runs: int
    smooth_s: float
    cap: float
    beta: float
    grouped: GroupedCurve = field(init=False, repr=False)
    register_curve: GridCurve = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # Derived views, rebuilt on every device move (not saved).
        object.__setattr__(self, "grouped", group_curve(self.curve, self.columns, self.mask))
        rc = self.register_columns
        sub = GridCurve(
            self.curve.s0, self.curve.h, self.curve.value[:, rc], self.curve.slope[:, rc]
        )
        object.__setattr__(self, "register_curve", sub)

    def to(self, device: torch.device | str | None) -> ScoringModel:
        """The same model on `device`."""
        fields = {k: v for k, v in self.__dict__.items() if k not in ("grouped", "register_curve")}
        fields["curve"] = self.curve.to(device)
        if self.stats is not None:
            fields["stats"] = self.stats.to(device)
        for name in ("columns", "mask", "c", "mean", "scale", "register_columns", "quantile"):
            fields[name] = fields[name].to(device)
        return ScoringModel(**fields)


@dataclass(frozen=True)
class RunScores:
    """Scores of one run. Arrays are numpy, (N,) or (N, G) / (N, C) in the run's sample order.

    offset_s: registration offset (model time = t + offset). s_model: (N,) t + offset.
    group_score: (N, G) predictive score per group, log(p) / log(beta) (> 1 = beyond the
    sample threshold; NaN = unknown). score: (N,) max over groups. label: (N,) int codes into
    LABELS. channel_excess: (N, C) the same score of each channel alone (d = 1).
    statistic: the windowed run statistic; smoothed: (N,) windowed means (max over groups).
    statistic_run: the whole-run mean statistic, reached in group run_group.
    """

    offset_s: float
    s_model: np.ndarray
    group_score: np.ndarray
    score: np.ndarray
    label: np.ndarray
    group_label: np.ndarray
    channel_excess: np.ndarray
    statistic: float
    smoothed: np.ndarray
    statistic_run: float
    run_group: int


def score_run(model: ScoringModel, t: torch.Tensor, y: torch.Tensor) -> RunScores:
    """Score one run. t: (N,) seconds, sorted; y: (N, C) raw channel values, NaN = missing."""
    z = (y - model.mean) / model.scale
    offset, tm, s, e = _align_and_project(model, t, z)
    N, G, _ = e.shape
    st = model.stats
    node, inside = st.node(s)  # (N, G)
    g_idx = torch.arange(G, device=s.device)[None, :].expand(N, G)
    mean = st.mean[node, g_idx]  # (N, G, d)
    u = e - mean
    present = ~torch.isnan(u)
    n_present = present.sum(-1)
    d2 = _mahalanobis(st, node, g_idx, u, present, n_present)
    n_runs = st.n_runs[node, g_idx]
    known = _known(model, tm, inside, n_runs, n_present, g_idx)
    # The tail probabilities are computed on the CPU (scipy), the same on every device.
    known_np = known.cpu().numpy()
    dof_np = st.dof[node, g_idx].cpu().numpy()  # effective degrees of freedom (§5.5)
    ratio_np = predictive_score(
        np.where(known_np, d2.cpu().numpy(), np.nan), dof_np, n_present.cpu().numpy(), model.beta
    )
    ratio_np = calibrated_score(ratio_np, st.tail.cpu().numpy(), model.beta)  # §5.5 tail
    channel_excess = _channel_excess(model, node, g_idx, u, known_np)
    score, label, group_label = _labels(ratio_np)
    t_np = t.cpu().numpy()
    stat = run_statistic(t_np, ratio_np, window_s=model.smooth_s, cap=model.cap)
    stat_run, run_group = run_mean_statistic(ratio_np, cap=model.cap)
    return RunScores(
        offset_s=offset,
        s_model=tm.cpu().numpy(),
        group_score=ratio_np,
        score=score,
        label=label,
        group_label=group_label,
        channel_excess=channel_excess,
        statistic=stat.value,
        smoothed=stat.smoothed,
        statistic_run=stat_run,
        run_group=run_group,
    )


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


def _channel_excess(
    model: ScoringModel,
    node: torch.Tensor,
    g_idx: torch.Tensor,
    u: torch.Tensor,
    known_np: np.ndarray,
) -> np.ndarray:
    """(N, C) each channel's own predictive score (d = 1) where its group is known; NaN else."""
    st = model.stats
    sd = torch.diagonal(st.cov[node, g_idx], dim1=-2, dim2=-1).sqrt()
    zc = (u / sd).cpu().numpy()
    dof = st.dof_channel[node, g_idx].cpu().numpy()  # (N, G, d), docs/method.md §7
    excess = predictive_score(
        np.where(known_np[..., None], zc * zc, np.nan), dof, np.ones_like(dof), model.beta
    )
    C = model.mean.shape[0]
    channel_excess = np.full((u.shape[0], C), np.nan)
    mask_np = model.mask.cpu().numpy()
    channel_excess[:, model.columns.cpu().numpy()[mask_np]] = excess[:, mask_np]
    return channel_excess


def _labels(ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample score (N,) = max over known groups; label (N,) and group label (N, G) as int8
    codes into LABELS (docs/method.md §5.6). ratio: (N, G) group scores, NaN = unknown."""
    any_known = np.isfinite(ratio).any(axis=1)
    score = np.full(ratio.shape[0], np.nan)
    score[any_known] = np.nanmax(ratio[any_known], axis=1)
    group_label = np.where(np.isfinite(ratio), (ratio > 1.0).astype(np.int8), 2)
    label = np.where(any_known, (np.nan_to_num(score) > 1.0).astype(np.int8), 2)
    return score, label.astype(np.int8), group_label.astype(np.int8)


def _attribution(
    rs: RunScores, channels: list[str], anomalous: bool, top: int
) -> tuple[list[str], np.ndarray]:
    """Channels ranked by their excess score summed over anomalous samples.

    Only the part above the channel's own threshold counts (max(excess - 1, 0)), so channels
    that are merely noisy do not accumulate. Without anomalous samples every known sample counts.
    """
    ex = rs.channel_excess
    rows = rs.label == 1 if anomalous and (rs.label == 1).any() else np.isfinite(rs.score)
    if not rows.any():
        return [], np.zeros(len(channels))
    contrib = np.nansum(np.maximum(ex[rows] - 1.0, 0.0), axis=0)
    if not (contrib > 0).any():
        contrib = np.nansum(ex[rows], axis=0)
    order = np.argsort(-contrib, kind="stable")
    return [channels[i] for i in order[:top] if contrib[i] > 0], contrib


@compute_threads()
def score_frame(
    detector: Detector, df: pd.DataFrame, *, top: int = 3
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Score one or more runs given in the lake's layout.

    df: columns `run_id`, `t` (seconds since the run's first sample) and the model's channels
    (`<joint>.position|velocity|effort`, `com.*`); other columns are ignored; missing values NaN.
    Returns (samples, runs):
      samples: run_id, t, t_model, score, label, and `<group>.score`, `<group>.label` per joint
        group (score = log(p) / log(beta) with p the predictive tail probability of the
        sample's Mahalanobis distance, so > 1 is anomalous and 2 means p = beta^2; NaN and
        "unknown" where the model has too little support), in each run's time order.
      runs: one row per run: run_id, verdict, statistic (max of the two run statistics over
        their thresholds), threshold (1.0: the scale of `statistic`), first_anomaly_s (seconds
        on the run's t, NaN if none), top_channels (list of channel names), reason (why the
        verdict is what it is where there is something to say, e.g. the model channels null in
        most of the run's samples, which make a run without an alarm unknown; else None), offset_s,
        n_samples, known_fraction, statistic_window / threshold_window (short-window
        statistic), statistic_run / threshold_run (whole-run mean), model_hash.
    """
    det = detector.check_fitted()
    _check_columns(det, df)
    model = det.scoring_model_
    device = model.mean.device
    sample_parts: list[pd.DataFrame] = []
    run_rows: list[dict[str, object]] = []
    for run_id, part in df.groupby("run_id", sort=False, observed=True):
        part = part.sort_values("t", kind="stable")
        # Copies: torch wraps the arrays, and pandas may hand out read-only views.
        t_np = part["t"].to_numpy(dtype=np.float64, copy=True)
        y_np = part[det.channels_].to_numpy(dtype=np.float64, na_value=np.nan, copy=True)
        t = torch.as_tensor(t_np, device=device)
        y = torch.as_tensor(y_np, device=device)
        rs = score_run(model, t, y)
        sample_parts.append(_sample_rows(det, run_id, t_np, rs))
        run_rows.append(_run_row(det, run_id, t_np, rs, top, _null_fraction(det, y_np)))
    samples = pd.concat(sample_parts, ignore_index=True) if sample_parts else _empty_samples(det)
    runs = pd.DataFrame(run_rows, columns=list(_RUN_COLUMNS))
    return samples, runs


def _check_columns(det: Detector, df: pd.DataFrame) -> None:
    """MissingChannelsError unless df has run_id, t and every channel of the model."""
    missing = [c for c in det.channels_ if c not in df.columns]
    for col in ("run_id", "t"):
        if col not in df.columns:
            missing.insert(0, col)
    if missing:
        raise MissingChannelsError(
            f"runs to score lack {len(missing)} column(s) the model needs: "
            f"{', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}"
        )


def _null_fraction(det: Detector, y: np.ndarray) -> dict[str, float]:
    """Model channel -> share (0..1) of the run's samples where it is null. y: (N, C)."""
    nulls = np.isnan(y).mean(axis=0) if len(y) else np.ones(y.shape[1])
    return {c: float(f) for c, f in zip(det.channels_, nulls, strict=True)}


def _sample_rows(det: Detector, run_id: object, t: np.ndarray, rs: RunScores) -> pd.DataFrame:
    """One run's rows of `score_frame`'s samples. t: (N,) seconds, the run's time order."""
    label_type = pd.CategoricalDtype(list(LABELS))
    cols: dict[str, object] = {
        "run_id": np.full(len(t), run_id, dtype=object),
        "t": t,
        "t_model": rs.s_model,
        "score": rs.score,
        "label": pd.Categorical.from_codes(rs.label, dtype=label_type),
    }
    for g, name in enumerate(det.groups_):
        cols[f"{name}.score"] = rs.group_score[:, g]
        cols[f"{name}.label"] = pd.Categorical.from_codes(rs.group_label[:, g], dtype=label_type)
    return pd.DataFrame(cols)


def _run_row(
    det: Detector,
    run_id: object,
    t: np.ndarray,
    rs: RunScores,
    top: int,
    null_fraction: dict[str, float],
) -> dict[str, object]:
    """One run's row of `score_frame`'s runs: the verdict, why, and its evidence (docs/method.md
    §6.4, §7). t: (N,) seconds; null_fraction: model channel -> share of the run's samples in
    which it is null (0..1)."""
    thr_w, thr_r = (float(x) for x in det.thresholds_)
    combined = max(rs.statistic / thr_w, rs.statistic_run / thr_r)
    anomalous = combined > 1.0
    known_fraction = float(np.isfinite(rs.score).mean()) if len(t) else 0.0
    missing = missing_channels(null_fraction, det.min_known_fraction)
    verdict = run_verdict(anomalous, known_fraction, det.min_known_fraction, missing)
    top_channels, _ = _attribution(rs, det.channels_, anomalous, top)
    return {
        "run_id": run_id,
        "verdict": verdict,
        "statistic": combined,
        "threshold": 1.0,
        "first_anomaly_s": _first_anomaly(det, t, rs, thr_w, anomalous),
        "top_channels": top_channels,
        "reason": verdict_reason(verdict, known_fraction, det.min_known_fraction, missing),
        "offset_s": rs.offset_s,
        "n_samples": len(t),
        "known_fraction": known_fraction,
        "statistic_window": rs.statistic,
        "threshold_window": thr_w,
        "statistic_run": rs.statistic_run,
        "threshold_run": thr_r,
        "model_hash": det.hash_,
    }


def _first_anomaly(
    det: Detector, t: np.ndarray, rs: RunScores, thr_w: float, anomalous: bool
) -> float:
    """Seconds on the run's t of the first alarm; NaN where the run is not anomalous."""
    if rs.statistic > thr_w:
        return first_alarm(t, rs.score, rs.smoothed, thr_w, det.smooth_s)
    if not anomalous:
        return float("nan")
    # Only the whole-run mean is over: the first window over the sample threshold.
    first = first_alarm(t, rs.score, rs.smoothed, 1.0, det.smooth_s)
    if np.isnan(first) and (rs.label == 1).any():
        first = float(t[np.flatnonzero(rs.label == 1)[0]])
    return first


_RUN_COLUMNS = (
    "run_id",
    "verdict",
    "statistic",
    "threshold",
    "first_anomaly_s",
    "top_channels",
    "reason",
    "offset_s",
    "n_samples",
    "known_fraction",
    "statistic_window",
    "threshold_window",
    "statistic_run",
    "threshold_run",
    "model_hash",
)


def _empty_samples(det: Detector) -> pd.DataFrame:
    cols = ["run_id", "t", "t_model", "score", "label"]
    for name in det.groups_:
        cols += [f"{name}.score", f"{name}.label"]
    return pd.DataFrame(columns=cols)
