"""Figures of the flagged runs: which runs and channels to draw, and the detector that draws them.

`flagged_figures` picks the most anomalous runs and their top channels and asks a
`FigureSource` for the curves; `DetectorFigures` is the source a fitted detector and its lakes
give (training runs, the model curve and band, the scored run, all on the run's time axis).
`run_figure` builds one run's figure (its score over time, then its channels), for the report's
flagged runs and for `trajcheck plot` (any run).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd

from trajcheck.eval.detect.calibration import run_statistic
from trajcheck.eval.detect.labels import ANOMALOUS
from trajcheck.eval.report.figures import Panel, RunFigure, ScorePanel, render_run_figure
from trajcheck.eval.report.metrics import RunTruth
from trajcheck.eval.report.scores import Scores
from trajcheck.eval.report.summary import times_threshold

__all__ = [
    "FALL_CHANNELS",
    "DetectorFigures",
    "FigureSource",
    "figure_channels",
    "figure_name",
    "flagged_figures",
    "run_figure",
    "run_offsets",
    "score_panel",
]

#: Channels drawn for falls (the paper's Fig. 6-7: CoM height and vertical velocity).
FALL_CHANNELS = ("com.z", "com.vz")


class FigureSource(Protocol):
    """Supplies the curves of a run's figure (training runs, model band, run) per channel.

    A source may also have `smoothing`: (window_s, cap, window threshold) of the detector, so
    the score panel redraws the windowed run statistic (`score_panel`); without it, the panel
    shows the sample score alone.
    """

    def panels(
        self, run_id: str, channels: Sequence[str], flagged: pd.DataFrame
    ) -> list[Panel]:  # pragma: no cover - protocol
        """Panels for `channels` of run `run_id`; flagged: that run's scored samples."""
        ...


def figure_name(run_id: str) -> str:
    """The file name of run `run_id`'s figure (report folder's figures/, the HTML anchor)."""
    return f"{re.sub(r'[^A-Za-z0-9_.-]+', '_', run_id)[:80]}.png"


def figure_channels(
    row: Mapping[str, Any], samples: pd.DataFrame, tr: RunTruth | None, max_channels: int = 3
) -> list[str]:
    """The channels a run's figure draws: its top channels, the CoM height and vertical velocity
    for falls; for a run without top channels (a normal one), the positions of the joint whose
    test scored highest on average (`<joint>.score` columns of its SCORES samples)."""
    channels = list(dict.fromkeys(row.get("top_channels") or []))[:max_channels]
    if (tr is not None and tr.fall) or any(c in FALL_CHANNELS for c in channels):
        channels += [c for c in FALL_CHANNELS if c not in channels]
    if channels:
        return channels
    groups = {c[: -len(".score")]: c for c in samples.columns if c.endswith(".score")}
    means = {
        g: float(np.nanmean(v)) if np.isfinite(v := samples[c].to_numpy(float)).any() else -1.0
        for g, c in groups.items()
    }
    if not means:
        return []
    g = max(means, key=lambda k: means[k])
    return ["com.z", "com.vz"] if g == "com" else [f"{g}.position"]


def score_panel(samples: pd.DataFrame, smoothing: tuple[float, float, float] | None) -> ScorePanel:
    """The score panel of one run from its SCORES samples (run_id, t, score, label and the
    `<joint>.score` columns). smoothing: (window_s, cap, window threshold) of the detector that
    scored it, to redraw the windowed run statistic over its threshold (docs/method.md §6.1);
    None = the sample score only."""
    f = samples.sort_values("t", kind="stable")
    t = f["t"].to_numpy(np.float64)
    window = None
    group_cols = [c for c in f.columns if c.endswith(".score")]
    if smoothing is not None and group_cols:
        width, cap, threshold = smoothing
        scores = f[group_cols].to_numpy(np.float64, na_value=np.nan)
        stat = run_statistic(t, scores, window_s=width, cap=cap)
        window = stat.smoothed / threshold
    return ScorePanel(
        t=t,
        score=f["score"].to_numpy(np.float64, na_value=np.nan),
        flagged=(f["label"].astype(str) == ANOMALOUS).to_numpy(),
        window=window,
        window_s=None if smoothing is None else smoothing[0],
    )


def run_figure(
    row: Mapping[str, Any],
    samples: pd.DataFrame,
    source: FigureSource | None,
    channels: Sequence[str],
    offset_s: float | None = None,
) -> RunFigure:
    """One run's figure: its score over time against the threshold, then `channels` as the
    source draws them (none without a source). row: the run's summary row (`summarize`)."""
    name = row.get("name") or row["run_id"]
    verdict = row["verdict"]
    ratio = times_threshold(row.get("statistic"), row.get("threshold"))
    training = " (a training run)" if row.get("training") else ""
    scenario = row.get("scenario")
    where = f"{scenario} / " if scenario and scenario != "?" else ""
    title = f"{where}{name}{training}: {verdict}, run statistic {ratio} its threshold"
    smoothing = getattr(source, "smoothing", None)
    panels = source.panels(row["run_id"], list(channels), samples) if source and channels else []
    return RunFigure(
        title=title, panels=panels, score=score_panel(samples, smoothing), offset_s=offset_s
    )


def _caption(r: Mapping[str, Any]) -> str:
    name = r.get("name") or r["run_id"]
    label = name if name == r["run_id"] else f"{name} ({r['run_id']})"
    return (
        f"Run {label}, {r['scenario']}, statistic "
        f"{times_threshold(r['statistic'], r['threshold'])} its threshold. Top: the sample "
        "score and the windowed run statistic over its threshold (dashed line: 1). Below, the "
        "top channels: training runs in blue, the model in black with its band in grey, this "
        "run in red; shaded: the spans its samples were flagged."
    )


def flagged_figures(
    summary: Mapping[str, Any],
    scores: Scores,
    truth: Mapping[str, RunTruth],
    source: FigureSource,
    max_runs: int = 8,
    max_channels: int = 3,
) -> list[tuple[str, str, bytes]]:
    """(name, caption, png) for the flagged runs, most anomalous first (statistic / threshold);
    name is `figure_name(run_id)`."""
    flagged = [r for r in summary["runs"] if r["verdict"] == ANOMALOUS]

    def severity(r: Mapping[str, Any]) -> float:
        if r["statistic"] is None or not r["threshold"]:
            return 0.0
        return r["statistic"] / r["threshold"]

    flagged.sort(key=severity, reverse=True)
    offsets = run_offsets(scores.runs)
    out = []
    for r in flagged[:max_runs]:
        samples = scores.samples[scores.samples["run_id"] == r["run_id"]]
        channels = figure_channels(r, samples, truth.get(r["run_id"]), max_channels)
        # The evidence for the joint named first: its torque residual against its band (§7.2).
        joints = r.get("top_joints") or []
        if channels and joints and f"{joints[0][0]}.residual" not in channels:
            channels = [*channels, f"{joints[0][0]}.residual"]
        if not channels:
            continue
        figure = run_figure(r, samples, source, channels, offsets.get(r["run_id"]))
        if not figure.panels:
            continue
        out.append((figure_name(r["run_id"]), _caption(r), render_run_figure(figure)))
    return out


def run_offsets(runs: pd.DataFrame) -> dict[str, float]:
    """run_id -> registration offset (s) where SCORES/runs.parquet records one."""
    if "offset_s" not in runs:
        return {}
    return {
        str(k): float(v)
        for k, v in zip(runs["run_id"], runs["offset_s"], strict=True)
        if v is not None and np.isfinite(v)
    }


class DetectorFigures:
    """A FigureSource from a fitted `Detector`, the lake of the scored runs and the lake of its
    training runs (default: the lake the detector records it was fitted on, else the same).

    Everything is drawn on the scored run's own time axis t (seconds from its first sample):
    the model curve (model time s) at s - offset, training run r at scales_[r] * t + offsets_[r]
    - offset, with offset the run's registration offset (model time = t + offset, SCORES'
    t_model - t). The band is the curve plus the local residual mean +- the square root of the
    per-channel predictive (1 - sample_alpha) quantile times the local residual sd: the 1-D
    version of the sample threshold (the real test is joint over a joint's channels, eq. 23).
    """

    def __init__(self, detector: Any, lake: Any, *, train_lake: Any = None) -> None:
        from trajcheck.ingest import Lake

        self.detector = detector
        self.lake = lake if isinstance(lake, Lake) else Lake(lake)
        if train_lake is None:
            # The detector records the lake it was fitted on; fall back to the scored lake.
            source = (getattr(detector, "fitted_on_", None) or {}).get("source")
            train_lake = source if source and Path(source).is_dir() else self.lake
        self.train_lake = train_lake if isinstance(train_lake, Lake) else Lake(train_lake)

    @property
    def smoothing(self) -> tuple[float, float, float]:
        """(window_s, cap, window threshold) of the run statistic (`score_panel`)."""
        det = self.detector
        return float(det.smooth_s), float(det.cap), float(det.thresholds_[0])

    @property
    def band_label(self) -> str:
        """The legend's name of the band, with its quantile."""
        level = 100 * (1 - float(self.detector.sample_alpha))
        return f"model band: {level:g} % predictive interval (this channel alone)"

    @property
    def channels(self) -> list[str]:
        """The channels the detector models (the ones a figure can draw)."""
        return list(self.detector.channels_)

    def _member(self, channel: str) -> tuple[int, int, int] | None:
        """(channel index, group g, slot i in the group) of a modelled channel, else None."""
        det = self.detector
        if channel not in det.channels_:
            return None
        ci = det.channels_.index(channel)
        cols = det.columns_.cpu().numpy()
        mask = det.mask_.cpu().numpy()
        hits = np.argwhere((cols == ci) & mask)
        if hits.size == 0:
            return None
        return ci, int(hits[0, 0]), int(hits[0, 1])

    def _model(self, ci: int, g: int, i: int) -> tuple[np.ndarray, ...]:
        """(s, curve, band low, band high), each (K,) on the grid, in the channel's units."""
        det = self.detector
        curve = det.curve_
        K = curve.value.shape[0]
        s = curve.s0 + curve.h * np.arange(K)
        mean = float(det.mean_[ci])
        scale = float(det.scale_[ci])
        value = curve.value[:, ci].cpu().numpy()
        stats = det.stats_
        node = np.clip(
            np.round((s - stats.s0) / stats.h).astype(np.int64), 0, stats.mean.shape[0] - 1
        )
        resid = stats.mean[:, g, i].cpu().numpy()[node]
        sd = np.sqrt(stats.cov[:, g, i, i].cpu().numpy()[node])
        n = stats.n_runs[:, g].cpu().numpy()[node]
        q = det.quantile_.cpu().numpy()
        half = np.sqrt(q[np.clip(n, 0, q.shape[0] - 1), 1]) * sd
        half = np.where(np.isfinite(half) & (n >= det.min_runs_), half, np.nan)
        centre = value + resid
        return (
            s,
            mean + scale * value,
            mean + scale * (centre - half),
            mean + scale * (centre + half),
        )

    def panels(self, run_id: str, channels: Sequence[str], flagged: pd.DataFrame) -> list[Panel]:
        """Panels of the channels the detector models; others are skipped."""
        from trajcheck.ingest import IngestError

        det = self.detector
        members = {c: m for c in channels if (m := self._member(c)) is not None}
        if not members:
            return []
        cols = list(members)
        run = self.lake.read_run(run_id, columns=cols)
        f = flagged.sort_values("t", kind="stable")
        offset = float(np.nanmedian(f["t_model"] - f["t"])) if "t_model" in f else 0.0
        t_run = run["t"].to_numpy()
        t_scored = f["t"].to_numpy()

        def flags(g: int) -> np.ndarray:
            # The channel's own joint test where SCORES has it, else the sample's label.
            col = f"{det.groups_[g]}.label"
            lab = f[col if col in f else "label"].astype(str).to_numpy()
            return np.interp(run["t"].to_numpy(), t_scored, (lab == ANOMALOUS) * 1.0) > 0.5

        train = []
        for r, rid in enumerate(det.run_ids_):
            try:
                df = self.train_lake.read_run(rid, columns=cols)
            except IngestError:  # a training run gone from the lake: draw the others
                continue
            t_model = det.scales_[r] * df["t"].to_numpy() + det.offsets_[r]
            train.append((rid, t_model - offset, df))
        out = []
        for c, (ci, g, i) in members.items():
            s, mean, low, high = self._model(ci, g, i)
            out.append(
                Panel(
                    channel=c,
                    run=(t_run, run[c].to_numpy(dtype=np.float64, na_value=np.nan)),
                    flagged=flags(g),
                    train=[
                        (tm, df[c].to_numpy(dtype=np.float64, na_value=np.nan))
                        for _, tm, df in train
                    ],
                    model=(s - offset, mean, low, high),
                    band_label=self.band_label,
                )
            )
        return out
