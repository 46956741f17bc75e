"""The detector: fit a behaviour's model from normal runs, score runs against it.

The method is docs/method.md §5-7.
"""

from __future__ import annotations

from trajcheck.eval.detect.alignment import register_offset
from trajcheck.eval.detect.calibration import (
    RunStatistic,
    first_alarm,
    run_mean_statistic,
    run_statistic,
    threshold_from_loo,
)
from trajcheck.eval.detect.curve import GridCurve, horner, piece, sample_curve
from trajcheck.eval.detect.estimator import MIN_TRAINING_RUNS, Detector, RunsLike
from trajcheck.eval.detect.groups import COM_GROUP, COM_VELOCITY_GROUP, channel_groups, is_channel
from trajcheck.eval.detect.labels import ANOMALOUS, LABELS, NORMAL, UNKNOWN, VERDICTS, run_verdict
from trajcheck.eval.detect.local_stats import (
    CellSums,
    LocalStats,
    cell_sums,
    hotelling_quantile,
    local_stats,
    predictive_score,
)
from trajcheck.eval.detect.model_file import FORMAT, FORMAT_VERSION, load, save, to_bytes
from trajcheck.eval.detect.projection import GroupedCurve, group_curve, project
from trajcheck.eval.detect.scoring import RunScores, ScoringModel, score_frame, score_run

__all__ = [
    "ANOMALOUS",
    "COM_GROUP",
    "COM_VELOCITY_GROUP",
    "FORMAT",
    "FORMAT_VERSION",
    "LABELS",
    "MIN_TRAINING_RUNS",
    "NORMAL",
    "UNKNOWN",
    "VERDICTS",
    "CellSums",
    "Detector",
    "GridCurve",
    "GroupedCurve",
    "LocalStats",
    "RunScores",
    "RunStatistic",
    "RunsLike",
    "ScoringModel",
    "cell_sums",
    "channel_groups",
    "first_alarm",
    "group_curve",
    "horner",
    "hotelling_quantile",
    "is_channel",
    "load",
    "local_stats",
    "piece",
    "predictive_score",
    "project",
    "register_offset",
    "run_mean_statistic",
    "run_statistic",
    "run_verdict",
    "sample_curve",
    "save",
    "score_frame",
    "score_run",
    "threshold_from_loo",
    "to_bytes",
]
