"""The local engine: fit a detector from a lake, score a lake into SCORES.

Scoring streams the lake one run at a time through the engine-neutral core
(`scoring.score_frame`), so memory holds one run whatever the lake's size, and writes the
SCORES folder of `engines.scores` (the layout, the skip rule, the atomic writes): a rerun with
the same model skips runs already scored. Everything is validated before anything is written.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.detect.groups import is_channel
from trajcheck.eval.detect.scoring import score_frame
from trajcheck.eval.engines.scores import (
    RUNS_FILE,
    RUNS_SCHEMA,
    SAMPLES_DIR,
    ScoreReport,
    as_lake,
    commit_runs,
    plan_scoring,
    prepare_scoring,
    read_runs,
    select_runs,
    write_atomic,
    write_samples,
)
from trajcheck.eval.errors import TrainingDataError
from trajcheck.ingest import LAKE_SCHEMA_VERSION, Lake

__all__ = [
    "RUNS_FILE",
    "RUNS_SCHEMA",
    "SAMPLES_DIR",
    "ScoreReport",
    "commit_runs",
    "fit_lake",
    "plan_scoring",
    "read_scores",
    "score_lake",
    "write_atomic",
]

read_scores = read_runs
"""SCORES/runs.parquet as a DataFrame (`engines.scores.read_runs`; the name users import)."""


def _one(runs: pd.DataFrame, column: str, lake: Lake) -> str | None:
    values = sorted({str(v) for v in runs[column].dropna()}) if column in runs else []
    if len(values) > 1:
        raise TrainingDataError(
            f"{lake.path}: the selected runs mix {column}s {values}; select one with --where"
        )
    return values[0] if values else None


def fit_lake(
    lake: Lake | str | Path,
    *,
    where: Mapping[str, str] | None = None,
    out: str | Path | None = None,
    **params: Any,
) -> Detector:
    """Fit a Detector on the lake's runs matching `where` (e.g. {"scenario": "normal"}).

    params: Detector parameters (e.g. false_alarm_rate=0.05, device="cuda"). out: where to
    save the model file (written only after a successful fit).
    """
    lake = as_lake(lake)
    runs = select_runs(lake, where)
    robot, behavior = _one(runs, "robot", lake), _one(runs, "behavior", lake)
    ids = list(runs["run_id"])
    channels = [c for c in lake.channels(ids) if is_channel(c)]
    frames = list(lake.iter_runs(ids, columns=channels))
    det = Detector(**params).fit(
        frames,
        robot=robot,
        behavior=behavior,
        lake_schema_version=LAKE_SCHEMA_VERSION,
        source=str(lake.path),
    )
    det.fitted_on_["where"] = dict(where or {})
    det.rebuild()  # the hash covers the recorded selection
    if out is not None:
        det.save(out)
    return det


def score_lake(
    detector: Detector,
    lake: Lake | str | Path,
    out: str | Path,
    *,
    where: Mapping[str, str] | None = None,
    force: bool = False,
    batch_runs: int = 8,
    progress: Callable[[str, int, int], None] | None = None,
) -> ScoreReport:
    """Score the lake's runs matching `where` into the SCORES folder `out`.

    Runs whose row in SCORES/runs.parquet has this model's hash and the same source hash are
    skipped unless `force`. runs.parquet is rewritten (atomically) after every `batch_runs`
    runs. progress: called as progress(run_id, done, total).
    """
    plan = prepare_scoring(detector, lake, out, where, force)
    det, out, report = plan.detector, plan.out, plan.report
    table = plan.existing
    pending: list[pd.DataFrame] = []
    for i, (rid, df) in enumerate(plan.lake.iter_runs(plan.todo, columns=det.channels_)):
        samples, run_rows = score_frame(det, df.assign(run_id=rid))
        write_samples(out, rid, samples)
        pending.append(run_rows.assign(source_sha256=plan.sha.get(rid)))
        report.scored.append(rid)
        if progress is not None:
            progress(rid, i + 1, len(plan.todo))
        if len(pending) >= batch_runs:
            table = commit_runs(out, table, pending)
            pending = []
    report.runs = commit_runs(out, table, pending)
    return report
