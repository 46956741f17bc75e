"""Figures like the paper's Fig. 2-7: the run's score over time against its threshold, then its
channels: training runs in blue, the model and its band, the run in red, the flagged spans
shaded. Pure drawing: arrays in, PNG bytes out (matplotlib, Agg backend).

Every curve is drawn on the run's own time axis (seconds from its first sample, as its log and
SCORES have it); the model and the training runs are shifted onto it by the registration offset,
which the axis label states.
"""

from __future__ import annotations

import io
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass, field

import matplotlib

matplotlib.use("Agg")  # no display: reports are written on servers and in CI

import matplotlib.pyplot as plt
import numpy as np

__all__ = [
    "Panel",
    "RunFigure",
    "ScorePanel",
    "channel_unit",
    "flagged_spans",
    "render_panels",
    "render_run_figure",
]

#: Units by channel suffix; CoM channels are `com.x|y|z` (m) and `com.vx|vy|vz` (m/s).
_UNITS = {"position": "rad", "velocity": "rad/s", "effort": "N m", "residual": "N m"}

#: Shading of flagged spans: light enough that the curves stay visible through it.
_SPAN = {"color": "tab:red", "alpha": 0.13, "lw": 0}

Curve = tuple[np.ndarray, np.ndarray]


def channel_unit(channel: str) -> str:
    """The unit of a channel name: `l_leg_kny.effort` -> "N m", `com.vz` -> "m/s"."""
    head, _, tail = channel.rpartition(".")
    if head == "com":
        return "m/s" if tail.startswith("v") else "m"
    return _UNITS.get(tail, "")


@dataclass
class Panel:
    """One channel of one run, all on the run's time axis (seconds).

    train: training runs as (t (N_r,), y (N_r,)); model: (t (M,), mean, low, high) or None
    when no model curve is available; run: (t (N,), y (N,)); flagged: (N,) bool, the run's
    samples labelled anomalous (by the channel's joint test); band_label: what the band is, for
    the legend (its quantile).
    """

    channel: str
    run: Curve
    flagged: np.ndarray
    train: Sequence[Curve] = field(default_factory=list)
    model: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    band_label: str = "model band"


@dataclass
class ScorePanel:
    """The run's score over time, in multiples of its threshold (1 = the threshold).

    t: (N,) seconds, the run's time; score: (N,) the sample score (max over joint tests; 1 =
    the sample threshold; NaN = unknown); window: (N,) the windowed run statistic over the
    run's window threshold, or None where it cannot be recomputed; flagged: (N,) bool, the
    samples labelled anomalous; window_s: the window's width (for the legend).
    """

    t: np.ndarray
    score: np.ndarray
    flagged: np.ndarray
    window: np.ndarray | None = None
    window_s: float | None = None


@dataclass
class RunFigure:
    """What one run's figure shows: a title, the score panel, the channel panels, and the
    registration offset (model time = run time + offset_s; None = unknown)."""

    title: str
    panels: Sequence[Panel]
    score: ScorePanel | None = None
    offset_s: float | None = None


def flagged_spans(t: np.ndarray, flagged: np.ndarray) -> list[tuple[float, float]]:
    """Maximal spans [t_first, t_last] of consecutive flagged samples, in time order.

    t: (N,) seconds, sorted; flagged: (N,) bool. A lone flagged sample is widened to half the
    gaps to its neighbours on each side, so that it stays visible as a span.
    """
    t = np.asarray(t, dtype=np.float64)
    f = np.asarray(flagged, dtype=bool)
    if t.size == 0 or not f.any():
        return []
    edges = np.diff(np.r_[0, f.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    dt = np.diff(t)
    half = float(np.median(dt)) / 2 if dt.size else 0.0
    return [(float(t[a]) - half, float(t[b]) + half) for a, b in zip(starts, ends, strict=True)]


def render_panels(panels: Sequence[Panel], title: str, *, dpi: int = 90) -> bytes:
    """Stack channel panels vertically in one figure and return it as PNG bytes."""
    return render_run_figure(RunFigure(title=title, panels=panels), dpi=dpi)


def render_run_figure(figure: RunFigure, *, dpi: int = 90) -> bytes:
    """The score panel (if any) above the channel panels, one shared time axis; PNG bytes.

    Legends sit to the right of the panels, outside them, so that no curve is hidden: one for
    the score panel, one for the channel panels (the first one's)."""
    n = len(figure.panels) + (figure.score is not None)
    if n == 0:
        raise ValueError("a run figure needs at least one panel")
    fig, axes = plt.subplots(n, 1, figsize=(11.0, 2.3 * n + 0.6), sharex=True, squeeze=False)
    try:
        column = list(axes[:, 0])
        if figure.score is not None:
            _draw_score(column.pop(0), figure.score)
        for k, (ax, panel) in enumerate(zip(column, figure.panels, strict=True)):
            _draw(ax, panel, legend=k == 0)
        fig.suptitle(textwrap.fill(figure.title, 110), fontsize=10)
        shifted = any(p.model is not None or p.train for p in figure.panels)
        axes[-1, 0].set_xlabel(_time_label(figure.offset_s, shifted), fontsize=8)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return buf.getvalue()


def _time_label(offset_s: float | None, shifted: bool) -> str:
    """The x label: the run's time, and its registration offset (what the model and training
    runs were shifted by, where the figure draws them)."""
    base = "time in the run (s from its first sample)"
    if offset_s is None or not np.isfinite(offset_s):
        return base
    what = "; model and training runs shifted by the" if shifted else "; its"
    return f"{base}{what} registration offset: model time = run time {offset_s:+.3f} s"


def _shade(ax: plt.Axes, t: np.ndarray, flagged: np.ndarray, label: str | None) -> None:
    for k, (a, b) in enumerate(flagged_spans(t, flagged)):
        ax.axvspan(a, b, **_SPAN, label=label if k == 0 else None)


#: Lowest score the log-scaled score panel shows (a sample score can be 0: p = 1).
_SCORE_FLOOR = 0.01


def _legend(ax: plt.Axes) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)


def _draw_score(ax: plt.Axes, p: ScorePanel) -> None:
    """Log-scaled, so that the threshold (1) stays in view beside scores of 100."""
    _shade(ax, p.t, p.flagged, "flagged samples")
    ax.plot(
        p.t,
        np.maximum(p.score, _SCORE_FLOOR),
        color="0.5",
        lw=0.5,
        label="sample score\n(1 = sample threshold)",
    )
    if p.window is not None:
        width = f" ({p.window_s:g} s window)" if p.window_s else ""
        ax.plot(
            p.t,
            np.maximum(p.window, _SCORE_FLOOR),
            color="tab:red",
            lw=1.3,
            label=f"run statistic{width}\nover its threshold",
        )
    ax.axhline(1.0, color="black", lw=1.0, ls="--", label="threshold (1)")
    ax.set_yscale("log")
    values = [p.score, p.window] if p.window is not None else [p.score]
    finite = np.concatenate([v[np.isfinite(v)] for v in values])
    top = max(3.0, float(finite.max()) * 1.5) if finite.size else 3.0
    ax.set_ylim(_SCORE_FLOOR, top)
    ax.set_ylabel("score\n(x threshold)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    _legend(ax)


def _draw(ax: plt.Axes, panel: Panel, *, legend: bool = True) -> None:
    t, y = panel.run
    _shade(ax, t, panel.flagged, "flagged by this\njoint's test")
    for k, (tt, yy) in enumerate(panel.train):
        ax.plot(
            tt, yy, color="tab:blue", lw=0.6, alpha=0.45, label="training runs" if k == 0 else None
        )
    if panel.model is not None:
        mt, mean, low, high = panel.model
        label = textwrap.fill(panel.band_label, 28)
        ax.fill_between(mt, low, high, color="0.55", alpha=0.35, lw=0, label=label)
        ax.plot(mt, mean, color="black", lw=1.0, label="model")
    ax.plot(t, y, color="tab:red", lw=0.8, label="this run")
    unit = channel_unit(panel.channel)
    ax.set_ylabel(f"{panel.channel}\n({unit})" if unit else panel.channel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    if legend:  # the channel panels share one legend, the first one's
        _legend(ax)
