"""A SCORES folder read for a report: the per-sample and per-run tables and the writer's record.

The layout (SCORES/samples/, SCORES/runs.parquet, SCORES/meta.json), its checks and its reader
are the engines' contract (`trajcheck.eval.engines.scores`); the report reads through it, so
what the engines write and what the report reads cannot drift apart.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from trajcheck.eval.detect.labels import VERDICTS
from trajcheck.eval.engines.scores import (
    RUN_COLUMNS,
    SAMPLE_COLUMNS,
    Scores,
    read_scores_folder,
)

__all__ = ["RUN_COLUMNS", "SAMPLE_COLUMNS", "VERDICTS", "Scores", "read_scores"]


def read_scores(path: str | Path, *, columns: Sequence[str] | None = None) -> Scores:
    """Read SCORES/samples/ and SCORES/runs.parquet, checking the fixed layout.

    columns: sample columns to read besides run_id, t, score, label (None = all). Raises
    ReportError naming what is wrong when `path` is not a readable SCORES folder.
    """
    return read_scores_folder(path, columns=columns)
