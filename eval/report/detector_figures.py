"""Figures of the flagged runs: which runs and channels to draw, and the detector that draws them.

`flagged_figures` picks the most anomalous runs and their top channels and asks a
`FigureSource` for the curves; `DetectorFigures` is the source a fitted detector and its lakes
give (training runs, the model curve and band, the scored run, all on the model's time axis).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd

from trajcheck.eval.detect.labels import ANOMALOUS
from trajcheck.eval.report.figures import Panel, render_panels
from trajcheck.eval.report.metrics import RunTruth
from trajcheck.eval.report.scores import Scores
from trajcheck.eval.report.summary import times_threshold

__all__ = ["FALL_CHANNELS", "DetectorFigures", "FigureSource", "flagged_figures"]

#: Channels drawn for falls (the paper's Fig. 6-7: CoM height and vertical velocity).
FALL_CHANNELS = ("com.z", "com.vz")


class FigureSource(Protocol):
    """Supplies the curves of a run's figure (training runs, model band, run) per channel."""

    def panels(
        self, run_id: str, channels: Sequence[str], flagged: pd.DataFrame
    ) -> list[Panel]:  # pragma: no cover - protocol
        """Panels for `channels` of run `run_id`; flagged: that run's scored samples."""
        ...


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)[:80]


def flagged_figures(
    summary: Mapping[str, Any],
    scores: Scores,
    truth: Mapping[str, RunTruth],
    source: FigureSource,
    max_runs: int = 8,
    max_channels: int = 3,
) -> list[tuple[str, str, bytes]]:
    """(name, caption, png) for the flagged runs, most anomalous first (statistic / threshold)."""
    flagged = [r for r in summary["runs"] if r["verdict"] == ANOMALOUS]

    def severity(r: Mapping[str, Any]) -> float:
        if r["statistic"] is None or not r["threshold"]:
            return 0.0
        return r["statistic"] / r["threshold"]

    flagged.sort(key=severity, reverse=True)
    out = []
    for r in flagged[:max_runs]:
        channels = list(dict.fromkeys(r["top_channels"]))[:max_channels]
        tr = truth.get(r["run_id"])
        if (tr is not None and tr.fall) or any(c in FALL_CHANNELS for c in channels):
            channels += [c for c in FALL_CHANNELS if c not in channels]
        if not channels:
            continue
        samples = scores.samples[scores.samples["run_id"] == r["run_id"]]
        panels = source.panels(r["run_id"], channels, samples)
        if not panels:
            continue
        name = r.get("name") or r["run_id"]
        title = f"{r['scenario']} / {name}: flagged; top channels"
        png = render_panels(panels, title)
        label = name if name == r["run_id"] else f"{name} ({r['run_id']})"
        caption = (
            f"Run {label}, {r['scenario']}, statistic "
            f"{times_threshold(r['statistic'], r['threshold'])} its threshold: training runs in "
            "blue, model and band in black/grey, this run in red, samples flagged by the "
            "joint's test marked x."
        )
        out.append((f"{_slug(r['run_id'])}.png", caption, png))
    return out


class DetectorFigures:
    """A FigureSource from a fitted `Detector`, the lake of the scored runs and the lake of its
    training runs (default: the lake the detector records it was fitted on, else the same).

    Everything is drawn on the model's time axis: training run r at scales_[r] * t +
    offsets_[r], the scored run at its registered t_model, the model curve from the detector's
    grid curve, and the band as the curve plus the local residual mean +- the square root of the
    per-channel predictive quantile times the local residual sd (the 1-D version of the
    sample threshold; the real test is joint over a joint's channels, eq. 23).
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
        t_run = run["t"].to_numpy() + offset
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
            train.append((rid, det.scales_[r] * df["t"].to_numpy() + det.offsets_[r], df))
        out = []
        for c, (ci, g, i) in members.items():
            out.append(
                Panel(
                    channel=c,
                    run=(t_run, run[c].to_numpy(dtype=np.float64, na_value=np.nan)),
                    flagged=flags(g),
                    train=[
                        (tm, df[c].to_numpy(dtype=np.float64, na_value=np.nan))
                        for _, tm, df in train
                    ],
                    model=self._model(ci, g, i),
                )
            )
        return out
