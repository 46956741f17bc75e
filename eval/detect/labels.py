"""The verdict/label vocabulary: the words for a run's verdict and a sample's label.

One home for these words: the scorer writes them (eval/detect/scoring.py), the SCORES contract
checks them (eval/engines/scores.py), the report counts them (eval/report/). The order is the
order of the categorical dtype stored in SCORES (docs/method.md §5.6, §6.4), so it must not change.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping

import numpy as np

__all__ = [
    "ANOMALOUS",
    "LABELS",
    "NORMAL",
    "UNKNOWN",
    "VERDICTS",
    "label_codes",
    "missing_channels",
    "run_verdict",
    "verdict_reason",
]

NORMAL = "normal"
"""The run (sample) is explained by the model of normal behaviour."""

ANOMALOUS = "anomalous"
"""The run raised an alarm (the sample's score is over the threshold)."""

UNKNOWN = "unknown"
"""The model cannot tell (no alarm, and too few known samples or a channel missing)."""

LABELS: tuple[str, str, str] = (NORMAL, ANOMALOUS, UNKNOWN)
"""A sample's label, in the order of SCORES' categorical dtype."""

VERDICTS: tuple[str, str, str] = LABELS
"""A run's verdict: the same three words as a sample's label."""


def label_codes(scores: np.ndarray) -> np.ndarray:
    """A sample's (or a group's) label from its score (docs/method.md §5.6), as int8 codes into
    LABELS: over 1 anomalous, not finite (NaN: the model cannot tell) unknown, else normal.
    scores: any shape; the codes have the same shape."""
    scores = np.asarray(scores, dtype=np.float64)
    return np.where(np.isfinite(scores), (scores > 1.0).astype(np.int8), 2).astype(np.int8)


def run_verdict(
    anomalous: bool,
    known_fraction: float,
    min_known_fraction: float,
    missing: Collection[str] = (),
) -> str:
    """A run's verdict (docs/method.md §6.4): an alarm wins; without one, a run that lacks a
    channel the model needs in most of its samples (`missing`, see `missing_channels`), or that
    the model covers in fewer than `min_known_fraction` of its samples, is unknown, otherwise
    normal."""
    if anomalous:
        return ANOMALOUS
    if missing:
        return UNKNOWN
    return UNKNOWN if known_fraction < min_known_fraction else NORMAL


def missing_channels(
    null_fraction: Mapping[str, float], min_known_fraction: float
) -> dict[str, float]:
    """The channels null in more than 1 - `min_known_fraction` of a run's samples (docs/method.md
    §6.4): channel -> share of its samples that are null, 0..1, in the given order."""
    return {c: f for c, f in null_fraction.items() if 1.0 - f < min_known_fraction}


def verdict_reason(
    verdict: str,
    known_fraction: float,
    min_known_fraction: float,
    missing: Mapping[str, float],
    *,
    most: int = 6,
) -> str | None:
    """Why a run got its verdict, where there is something to say (SCORES' `reason` column):
    the channels missing in most samples (at most `most` named), and for an unknown run with
    too few known samples, how many; None otherwise. Shares are 0..1."""
    parts = []
    if missing:
        named = [f"{c} ({100 * f:.0f} % null)" for c, f in list(missing.items())[:most]]
        more = f" and {len(missing) - most} more" if len(missing) > most else ""
        parts.append(f"channels missing in most samples: {', '.join(named)}{more}")
    if verdict == UNKNOWN and known_fraction < min_known_fraction:
        parts.append(
            f"known in {100 * known_fraction:.0f} % of samples "
            f"(fewer than {100 * min_known_fraction:.0f} %)"
        )
    return "; ".join(parts) or None
