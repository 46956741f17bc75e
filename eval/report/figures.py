"""Figures like the paper's Fig. 2-7: training runs in blue, the model and its band, the run in
red, flagged samples marked. Pure drawing: arrays in, PNG bytes out (matplotlib, Agg backend).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass, field

import matplotlib

matplotlib.use("Agg")  # no display: reports are written on servers and in CI

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["Panel", "channel_unit", "render_panels"]

#: Units by channel suffix; CoM channels are `com.x|y|z` (m) and `com.vx|vy|vz` (m/s).
_UNITS = {"position": "rad", "velocity": "rad/s", "effort": "N m"}

Curve = tuple[np.ndarray, np.ndarray]


def channel_unit(channel: str) -> str:
    """The unit of a channel name: `l_leg_kny.effort` -> "N m", `com.vz` -> "m/s"."""
    head, _, tail = channel.rpartition(".")
    if head == "com":
        return "m/s" if tail.startswith("v") else "m"
    return _UNITS.get(tail, "")


@dataclass
class Panel:
    """One channel of one run, all on one time axis (seconds).

    train: training runs as (t (N_r,), y (N_r,)); model: (t (M,), mean, low, high) or None
    when no model curve is available; run: (t (N,), y (N,)); flagged: (N,) bool, the run's
    samples labelled anomalous.
    """

    channel: str
    run: Curve
    flagged: np.ndarray
    train: Sequence[Curve] = field(default_factory=list)
    model: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None


def render_panels(panels: Sequence[Panel], title: str, *, dpi: int = 90) -> bytes:
    """Stack panels vertically in one figure and return it as PNG bytes."""
    if not panels:
        raise ValueError("render_panels needs at least one panel")
    fig, axes = plt.subplots(
        len(panels), 1, figsize=(8.0, 2.4 * len(panels)), sharex=True, squeeze=False
    )
    try:
        for ax, panel in zip(axes[:, 0], panels, strict=True):
            _draw(ax, panel)
        axes[0, 0].set_title(title, fontsize=10)
        axes[-1, 0].set_xlabel("time (s)")
        axes[0, 0].legend(loc="best", fontsize=7, framealpha=0.8)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return buf.getvalue()


def _draw(ax: plt.Axes, panel: Panel) -> None:
    for k, (t, y) in enumerate(panel.train):
        ax.plot(
            t, y, color="tab:blue", lw=0.6, alpha=0.5, label="training runs" if k == 0 else None
        )
    if panel.model is not None:
        mt, mean, low, high = panel.model
        ax.fill_between(mt, low, high, color="0.6", alpha=0.35, lw=0, label="model band")
        ax.plot(mt, mean, color="black", lw=1.0, label="model")
    t, y = panel.run
    ax.plot(t, y, color="tab:red", lw=0.9, label="this run")
    flagged = np.asarray(panel.flagged, dtype=bool)
    if flagged.any():
        ax.scatter(
            np.asarray(t)[flagged],
            np.asarray(y)[flagged],
            s=6,
            color="darkred",
            marker="x",
            lw=0.6,
            zorder=3,
            label="flagged samples",
        )
    unit = channel_unit(panel.channel)
    ax.set_ylabel(f"{panel.channel}\n({unit})" if unit else panel.channel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
