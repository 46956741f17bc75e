"""The engine-neutral scoring core: one batch of runs in the lake's layout -> scores.

`score_frame(detector, df)` is pure with respect to I/O: the local engine (`engines.local`) and
the Ray engine (`engines.ray`) call it on batches of runs and only differ in how they read and
write. Per sample (docs/method.md §5.5-5.7): register the run, project each group onto the model
curve, Mahalanobis distance of the residual to the local residual distribution (eq. 22),
threshold by the predictive quantile (eq. 23 corrected), label. Per run (docs/method.md §6): the
calibrated statistic, verdict, first alarm and the channels that contribute most.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import torch
from scipy import special

from trajcheck.eval.detect.alignment import (
    REGISTER_COARSE_S,
    REGISTER_FINE_S,
    REGISTER_SUBSAMPLE,
)
from trajcheck.eval.detect.attribution import alarm_rows, top_joints
from trajcheck.eval.detect.calibration import first_alarm, run_mean_statistic, run_statistic
from trajcheck.eval.detect.curve import GridCurve
from trajcheck.eval.detect.kernel import CRIT_MARGIN, channel_excess, register_cost, score_pairs
from trajcheck.eval.detect.labels import (
    LABELS,
    label_codes,
    missing_channels,
    run_verdict,
    verdict_reason,
)
from trajcheck.eval.detect.local_stats import TAIL_KNOTS, LocalStats
from trajcheck.eval.detect.projection import GroupedCurve, group_curve
from trajcheck.eval.detect.tails import node_rows, tail_table
from trajcheck.eval.detect.torch_scoring import GroupScores, group_scores
from trajcheck.eval.errors import MissingChannelsError
from trajcheck.model.threads import compute_threads

if TYPE_CHECKING:
    from trajcheck.eval.detect.estimator import Detector

__all__ = [
    "LABELS",
    "ChannelExcess",
    "RunScores",
    "ScoringModel",
    "kernel_scores",
    "score_frame",
    "score_run",
    "score_run_arrays",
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
        object.__setattr__(self, "_kernel", None)

    def kernel_arrays(self) -> dict[str, np.ndarray]:
        """The model as contiguous numpy arrays for `kernel.score_pairs` (CPU; built once)."""
        if self._kernel is None:
            object.__setattr__(self, "_kernel", _kernel_arrays(self))
        return self._kernel  # type: ignore[return-value]

    def to(self, device: torch.device | str | None) -> ScoringModel:
        """The same model on `device`."""
        derived = ("grouped", "register_curve", "_kernel")
        fields = {k: v for k, v in self.__dict__.items() if k not in derived}
        fields["curve"] = self.curve.to(device)
        if self.stats is not None:
            fields["stats"] = self.stats.to(device)
        for name in ("columns", "mask", "c", "mean", "scale", "register_columns", "quantile"):
            fields[name] = fields[name].to(device)
        return ScoringModel(**fields)


def _kernel_arrays(model: ScoringModel) -> dict[str, np.ndarray]:
    """ScoringModel -> `kernel.score_pairs`' arrays (float64 / int64 / bool, C order)."""
    st, gc = model.stats, model.grouped
    G, d = gc.shape
    K = gc.n_nodes

    def a(x: torch.Tensor, dtype: type = np.float64) -> np.ndarray:
        return np.ascontiguousarray(x.detach().cpu().numpy(), dtype=dtype)

    J = model.n_grid
    offsets = torch.linspace(-model.window_s, model.window_s, J, dtype=torch.float64)
    return {
        "columns": a(model.columns, np.int64),
        "real": a(model.mask, np.bool_),
        "c2": a((model.c**2).to(torch.float64)),
        "offsets": a(offsets),
        "nodes": a(gc.nodes).reshape(K, G, d),
        "coef": a(gc.coef).reshape(K - 1, G, d, 4),
        "mean": a(st.mean),
        "precision": a(st.precision),
        "cov": a(st.cov),
        "n_runs": a(st.n_runs, np.int64),
        "dof": a(st.dof),
        "dof_channel": a(st.dof_channel),
        "tail": a(st.tail),
        "neg_lk": np.ascontiguousarray(-np.log(TAIL_KNOTS)),
        "reg_value": a(model.register_curve.value),
        "reg_coef": a(model.register_curve.coefficients()),
        **_table_rows(a(st.dof), a(st.dof_channel), a(model.mask, np.bool_)),
    }


def _table_rows(
    dof: np.ndarray, dof_channel: np.ndarray, real: np.ndarray
) -> dict[str, np.ndarray]:
    """Each statistics node's tail-table rows (`tails.node_rows`): of its group's law with every
    member present (m = dof - d_g + 1) and of each channel's own (m = dof_channel)."""
    table = tail_table()
    n_mu = table.values.shape[1]
    Ks, G, d = dof_channel.shape
    rows_g = np.empty((Ks, G), np.int64)
    w_g = np.empty((Ks, G, 4))
    for g in range(G):
        k = int(real[g].sum())
        rows_g[:, g], w_g[:, g] = node_rows(
            np.ascontiguousarray(dof[:, g] - k + 1), k, table.lam0, n_mu
        )
    rows_c, w_c = node_rows(dof_channel.ravel(), 1, table.lam0, n_mu)
    return {"rows_g": rows_g, "w_g": w_g, "rows_c": rows_c.reshape(Ks, G, d),
            "w_c": w_c.reshape(Ks, G, d, 4)}  # fmt: skip


class ChannelExcess:
    """Each channel's own excess score of one run (the score of the channel alone, d = 1, no
    tail map; docs/method.md §7), as attribution reads it and in full.

    above: (N, C) the excess wherever it exceeds 1 (there the same values as `full`), 0 where
    known and at most 1, NaN where unknown: max(excess - 1, 0), what attribution sums, is the
    same on both. full: (N, C) every value, NaN where unknown, computed on first use (the
    kernel reads the tail table only where the excess may exceed 1: in full it would be most
    of the kernel's time). compute: None, or a function returning `full`.
    """

    def __init__(self, above: np.ndarray, compute: Callable[[], np.ndarray] | None = None) -> None:
        self.above = above
        self._compute = compute
        self._full: np.ndarray | None = None if compute is not None else above

    @property
    def full(self) -> np.ndarray:
        """(N, C) every channel's excess score, NaN where unknown."""
        if self._full is None:
            self._full = self._compute()  # type: ignore[misc]
        return self._full


@dataclass(frozen=True)
class RunScores:
    """Scores of one run. Arrays are numpy, (N,) or (N, G) / (N, C) in the run's sample order.

    offset_s: registration offset (model time = t + offset). s_model: (N,) t + offset.
    group_score: (N, G) predictive score per group, log(p) / log(beta) (> 1 = beyond the
    sample threshold; NaN = unknown). score: (N,) max over groups. label: (N,) int codes into
    LABELS. excess: each channel's own score (`ChannelExcess`); channel_excess: (N, C) all of
    it. statistic: the windowed run statistic; smoothed: (N,) windowed means (max over groups).
    statistic_run: the whole-run mean statistic, reached in group run_group.
    """

    offset_s: float
    s_model: np.ndarray
    group_score: np.ndarray
    score: np.ndarray
    label: np.ndarray
    group_label: np.ndarray
    excess: ChannelExcess
    statistic: float
    smoothed: np.ndarray
    statistic_run: float
    run_group: int

    @property
    def channel_excess(self) -> np.ndarray:
        """(N, C) the score of each channel alone (d = 1), NaN where unknown."""
        return self.excess.full


def score_run(
    model: ScoringModel, t: torch.Tensor, y: torch.Tensor, *, path: str = "auto"
) -> RunScores:
    """Score one run. t: (N,) seconds, sorted; y: (N, C) raw channel values, NaN = missing.

    path: "kernel" (the fused CPU kernel, `kernel.score_pairs`), "torch" (whole-run tensors
    with the tail table, on the model's device: CUDA's path), "reference" (the torch path with
    scipy's tail probabilities: the oracle the others are tested against), or "auto" (the
    kernel on CPU, torch elsewhere).
    """
    if path == "auto":
        path = "kernel" if model.mean.device.type == "cpu" else "torch"
    z = (y - model.mean) / model.scale
    if path == "kernel":
        offset, tm, ratio_np, excess = kernel_pieces(model, t, z)
    else:
        tails = "scipy" if path == "reference" else "table"
        offset, tm, ratio_np, full = group_scores(model, t, z, tails=tails)
        excess = ChannelExcess(full)
    score, label, group_label = _labels(ratio_np)
    t_np = t.cpu().numpy()
    stat = run_statistic(t_np, ratio_np, window_s=model.smooth_s, cap=model.cap)
    stat_run, run_group = run_mean_statistic(ratio_np, cap=model.cap)
    return RunScores(
        offset_s=offset,
        s_model=tm,
        group_score=ratio_np,
        score=score,
        label=label,
        group_label=group_label,
        excess=excess,
        statistic=stat.value,
        smoothed=stat.smoothed,
        statistic_run=stat_run,
        run_group=run_group,
    )


def kernel_scores(model: ScoringModel, t: torch.Tensor, z: torch.Tensor) -> GroupScores:
    """`torch_scoring.group_scores` by the fused CPU kernel (`kernel_pieces` with the channel
    excess in full). t: (N,) seconds; z: (N, C) standardised values on the CPU."""
    offset, tm, ratio, excess = kernel_pieces(model, t, z)
    return offset, tm, ratio, excess.full


def kernel_pieces(
    model: ScoringModel, t: torch.Tensor, z: torch.Tensor
) -> tuple[float, np.ndarray, np.ndarray, ChannelExcess]:
    """Registration (on a subsample), then one `kernel.score_pairs` pass. t: (N,) seconds;
    z: (N, C) standardised values on the CPU. Returns (offset seconds, tm (N,) model time,
    group scores (N, G), `ChannelExcess`, its full values computed on first use)."""
    k = model.kernel_arrays()
    offset = _register(model, k, t, z)
    tm = (t + offset).numpy()
    N, C = z.shape
    G = k["columns"].shape[0]
    ratio = np.empty((N, G))
    above = np.empty((N, C))
    zz = np.empty((N, C))
    node_of = np.empty((N, G), np.int32)
    table = tail_table()
    lb = float(np.log(model.beta))
    zc = np.ascontiguousarray(z.numpy())  # a sample's channels side by side: one cache line
    score_pairs(
        tm, zc, k["columns"], k["real"], k["c2"], k["offsets"], model.window_s,
        model.support[0], model.support[1], model.curve.s0, model.curve.h, k["nodes"],
        k["coef"], model.stats.s0, model.stats.h, k["mean"], k["precision"], k["cov"],
        k["n_runs"], k["dof"], k["dof_channel"], int(model.min_runs), k["tail"], k["neg_lk"],
        lb, _NEWTON_STEPS, table.lam0, table.values, k["rows_g"], k["w_g"], k["rows_c"],
        k["w_c"], _channel_crit(model.beta), ratio, above, zz, node_of,
    )  # fmt: skip

    def full() -> np.ndarray:
        out = np.empty((N, C))
        channel_excess(zz, node_of, k["columns"], k["dof_channel"], k["rows_c"], k["w_c"],
                       table.lam0, table.values, lb, out)  # fmt: skip
        return out

    return offset, tm, ratio, ChannelExcess(above, full)


def _register(
    model: ScoringModel, k: dict[str, np.ndarray], t: torch.Tensor, z: torch.Tensor
) -> float:
    """`alignment.register_offset` with the cost loops of `kernel.register_cost` (the same
    subsample, candidates and rule: offset seconds, model time = t + offset)."""
    N = t.shape[0]
    if N == 0:
        return 0.0
    pick = torch.linspace(0, N - 1, min(N, REGISTER_SUBSAMPLE)).round().long()
    ts = np.ascontiguousarray(t[pick].numpy())
    zs = np.ascontiguousarray(z[pick][:, model.register_columns].numpy())
    lo, hi = model.support
    rc = model.register_curve
    coarse_s, fine_s, max_s = REGISTER_COARSE_S, REGISTER_FINE_S, model.max_offset_s
    n_coarse = round(2 * max_s / coarse_s) + 1
    coarse = torch.linspace(-max_s, max_s, n_coarse, dtype=torch.float64).numpy()
    cost = np.empty(n_coarse)
    register_cost(ts, zs, coarse, k["reg_value"], k["reg_coef"], rc.s0, rc.h, lo, hi, True, cost)
    if not np.isfinite(cost).any():
        return 0.0
    best = float(coarse[int(np.argmin(cost))])
    n_fine = round(2 * coarse_s / fine_s) + 1
    fine = best + torch.linspace(-coarse_s, coarse_s, n_fine, dtype=torch.float64)
    fine = fine.clamp(-max_s, max_s).numpy()
    cost = np.empty(n_fine)
    register_cost(ts, zs, fine, k["reg_value"], k["reg_coef"], rc.s0, rc.h, lo, hi, False, cost)
    return float(fine[int(np.argmin(cost))])


def _channel_crit(beta: float) -> float:
    """The z^2 below which no channel's excess score reaches 1 - CRIT_MARGIN, whatever its
    degrees of freedom v: the chi-square(1) law's at p = beta^(1 - CRIT_MARGIN). A channel's
    law is F(1, v) = Student's t_v squared, whose upper quantiles lie above the normal's for
    every v > 0, so below this z^2 its excess is under 1 by far more than the tail table's
    error (docs/method.md §7)."""
    return float(special.chdtri(1.0, beta ** (1.0 - CRIT_MARGIN)))


#: Newton steps of the projection (`projection.project`'s default).
_NEWTON_STEPS = 3


def _labels(ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample score (N,) = max over known groups; label (N,) and group label (N, G) as int8
    codes into LABELS (docs/method.md §5.6). ratio: (N, G) group scores, NaN = unknown."""
    any_known = np.isfinite(ratio).any(axis=1)
    score = np.full(ratio.shape[0], np.nan)
    score[any_known] = np.nanmax(ratio[any_known], axis=1)
    # score is NaN exactly where no group is known, so one rule labels both.
    return score, label_codes(score), label_codes(ratio)


def _attribution(
    rs: RunScores, channels: list[str], anomalous: bool, top: int
) -> tuple[list[str], np.ndarray]:
    """Channels ranked by their excess score summed over anomalous samples.

    Only the part above the channel's own threshold counts (max(excess - 1, 0)), so channels
    that are merely noisy do not accumulate. Without anomalous samples every known sample counts.
    """
    rows = rs.label == 1 if anomalous and (rs.label == 1).any() else np.isfinite(rs.score)
    if not rows.any():
        return [], np.zeros(len(channels))
    contrib = np.nansum(np.maximum(rs.excess.above[rows] - 1.0, 0.0), axis=0)
    if not (contrib > 0).any():
        contrib = np.nansum(rs.channel_excess[rows], axis=0)
    order = np.argsort(-contrib, kind="stable")
    return [channels[i] for i in order[:top] if contrib[i] > 0], contrib


def score_frame(
    detector: Detector, df: pd.DataFrame, *, top: int = 3
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Score one or more runs given in the lake's layout.

    df: columns `run_id`, `t` (seconds since the run's first sample) and the model's channels
    (`<joint>.position|velocity|effort`, `com.*`); other columns are ignored; missing values NaN.
    Returns (samples, runs):
      samples: run_id, t_ns (where df has it: the lake's int64 sample key), t, t_model, score,
        label, and `<group>.score`, `<group>.label` per joint
        group (score = log(p) / log(beta) with p the predictive tail probability of the
        sample's Mahalanobis distance, so > 1 is anomalous and 2 means p = beta^2; NaN and
        "unknown" where the model has too little support), in each run's time order.
      runs: one row per run: run_id, verdict, statistic (max of the two run statistics over
        their thresholds), threshold (1.0: the scale of `statistic`), first_anomaly_s (seconds
        on the run's t, NaN if none), top_channels (list of channel names), top_joints
        (joint names, most likely cause first; docs/method.md §7) and top_joint_scores (the
        score of each), reason (why the
        verdict is what it is where there is something to say, e.g. the model channels null in
        most of the run's samples, which make a run without an alarm unknown; else None), offset_s,
        n_samples, known_fraction, statistic_window / threshold_window (short-window
        statistic), statistic_run / threshold_run (whole-run mean), model_hash.
    """
    det = detector.check_fitted()
    _check_columns(det, df)
    sample_parts: list[pd.DataFrame] = []
    run_rows: list[dict[str, object]] = []
    for run_id, part in df.groupby("run_id", sort=False, observed=True):
        part = part.sort_values("t", kind="stable")
        t_np = part["t"].to_numpy(dtype=np.float64, copy=True)
        y_np = part[det.channels_].to_numpy(dtype=np.float64, na_value=np.nan)
        rs, row = score_run_arrays(det, run_id, t_np, y_np, top=top)
        t_ns = part["t_ns"].to_numpy(np.int64) if "t_ns" in part else None
        sample_parts.append(_sample_rows(det, run_id, t_np, rs, t_ns))
        run_rows.append(row)
    samples = pd.concat(sample_parts, ignore_index=True) if sample_parts else _empty_samples(det)
    runs = pd.DataFrame(run_rows, columns=list(_RUN_COLUMNS))
    return samples, runs


def score_run_arrays(
    detector: Detector, run_id: object, t: np.ndarray, y: np.ndarray, *, top: int = 3
) -> tuple[RunScores, dict[str, object]]:
    """Score one run given as arrays: its `RunScores` and its row of `score_frame`'s runs.

    t: (N,) seconds since the run's first sample, sorted; y: (N, C) float64 values of the
    model's channels (`channels_` order), NaN = missing. What the engines call per run.
    """
    det = detector.check_fitted()
    model = det.scoring_model_
    device = model.mean.device
    y = np.ascontiguousarray(y, dtype=np.float64)
    with compute_threads():
        # Copies: torch wraps the arrays, and callers may hand out read-only views.
        rs = score_run(model, torch.tensor(t, device=device), torch.tensor(y, device=device))
    return rs, _run_row(det, run_id, t, rs, top, _null_fraction(det, y), y)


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


def _sample_rows(
    det: Detector, run_id: object, t: np.ndarray, rs: RunScores, t_ns: np.ndarray | None
) -> pd.DataFrame:
    """One run's rows of `score_frame`'s samples. t: (N,) seconds, the run's time order;
    t_ns: (N,) the input's int64 sample times (ns), or None where it had none."""
    label_type = pd.CategoricalDtype(list(LABELS))
    cols: dict[str, object] = {"run_id": np.full(len(t), run_id, dtype=object)}
    if t_ns is not None:
        cols["t_ns"] = t_ns
    cols |= {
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
    y: np.ndarray | None = None,
) -> dict[str, object]:
    """One run's row of `score_frame`'s runs: the verdict, why, and its evidence (docs/method.md
    §6.4, §7). t: (N,) seconds; null_fraction: model channel -> share of the run's samples in
    which it is null (0..1); y: (N, C) the run's values (the fault hypotheses read them)."""
    thr_w, thr_r = (float(x) for x in det.thresholds_)
    combined = max(rs.statistic / thr_w, rs.statistic_run / thr_r)
    anomalous = combined > 1.0
    known_fraction = float(np.isfinite(rs.score).mean()) if len(t) else 0.0
    missing = missing_channels(null_fraction, det.min_known_fraction)
    verdict = run_verdict(anomalous, known_fraction, det.min_known_fraction, missing)
    top_channels, _ = _attribution(rs, det.channels_, anomalous, top)
    rows = alarm_rows(rs.label, rs.score, anomalous)
    # top_joints reads max(excess - 1, 0) and which values are known only: the same on
    # excess.above as in full (§7).
    joints, joint_scores = top_joints(
        rs.excess.above, det.channels_, rows, t, top,
        model=det.scoring_model_, y=y, offset_s=rs.offset_s,
    )  # fmt: skip
    return {
        "run_id": run_id,
        "verdict": verdict,
        "statistic": combined,
        "threshold": 1.0,
        "first_anomaly_s": _first_anomaly(det, t, rs, thr_w, anomalous),
        "top_channels": top_channels,
        "top_joints": joints,
        "top_joint_scores": joint_scores,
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
        return first_alarm(
            t, rs.score, rs.smoothed, thr_w, det.smooth_s, group_score=rs.group_score, cap=det.cap
        )
    if not anomalous:
        return float("nan")
    # Only the whole-run mean is over: the first window over the sample threshold.
    first = first_alarm(
        t, rs.score, rs.smoothed, 1.0, det.smooth_s, group_score=rs.group_score, cap=det.cap
    )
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
    "top_joints",
    "top_joint_scores",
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
