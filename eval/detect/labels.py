"""The verdict/label vocabulary: the words for a run's verdict and a sample's label.

One home for these words: the scorer writes them (eval/detect/scoring.py), the SCORES contract
checks them (eval/engines/scores.py), the report counts them (eval/report/). The order is the
order of the categorical dtype stored in SCORES (docs/method.md §5.6, §6.4), so it must not change.
"""

from __future__ import annotations

__all__ = ["ANOMALOUS", "LABELS", "NORMAL", "UNKNOWN", "VERDICTS", "run_verdict"]

NORMAL = "normal"
"""The run (sample) is explained by the model of normal behaviour."""

ANOMALOUS = "anomalous"
"""The run raised an alarm (the sample's score is over the threshold)."""

UNKNOWN = "unknown"
"""The model has too little support to tell (no alarm and too few known samples)."""

LABELS: tuple[str, str, str] = (NORMAL, ANOMALOUS, UNKNOWN)
"""A sample's label, in the order of SCORES' categorical dtype."""

VERDICTS: tuple[str, str, str] = LABELS
"""A run's verdict: the same three words as a sample's label."""


def run_verdict(anomalous: bool, known_fraction: float, min_known_fraction: float) -> str:
    """A run's verdict (docs/method.md §6.4): an alarm wins; without one, a run the model
    covers in fewer than `min_known_fraction` of its samples is unknown, otherwise normal."""
    if anomalous:
        return ANOMALOUS
    return UNKNOWN if known_fraction < min_known_fraction else NORMAL
