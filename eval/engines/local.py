"""The local engine: fit a detector from a lake, score a lake into SCORES.

Scoring streams the lake a few runs at a time (one per thread, `jobs`) through the
engine-neutral core (`scoring.score_run_arrays`, what `scoring.score_frame` calls per run), so
memory holds a few runs whatever the lake's size, and writes the
SCORES folder of `engines.scores` (the layout, the skip rule, the atomic writes): a rerun with
the same model skips runs already scored. Everything is validated before anything is written.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.detect.groups import is_channel
from trajcheck.eval.detect.scoring import score_run_arrays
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
    samples_table,
    select_runs,
    write_atomic,
    write_samples_table,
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
    "score_one",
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
    jobs: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> ScoreReport:
    """Score the lake's runs matching `where` into the SCORES folder `out`.

    Runs whose row in SCORES/runs.parquet has this model's hash and the same source hash are
    skipped unless `force`. runs.parquet is rewritten (atomically) after every `batch_runs`
    runs. jobs: runs scored at once in threads (the read, the kernel and the write release
    the GIL); None = the CPUs this process may use (on CPU; 1 on a GPU). Each run's file and
    row depend only on the run, so the output is the same bytes whatever `jobs`. At most
    2 x jobs runs are in memory at once. progress: called as progress(run_id, done, total).
    """
    plan = prepare_scoring(detector, lake, out, where, force)
    det, out, report = plan.detector, plan.out, plan.report
    if jobs is None:
        on_cpu = det.scoring_model_.mean.device.type == "cpu"
        jobs = len(os.sched_getaffinity(0)) if on_cpu else 1
    table = plan.existing
    pending: list[pd.DataFrame] = []
    rows = _score_runs(det, plan.lake, out, plan.todo, max(1, jobs))
    for i, (rid, row) in enumerate(rows):
        pending.append(
            pd.DataFrame([row], columns=list(row)).assign(source_sha256=plan.sha.get(rid))
        )
        report.scored.append(rid)
        if progress is not None:
            progress(rid, i + 1, len(plan.todo))
        if len(pending) >= batch_runs:
            table = commit_runs(out, table, pending)
            pending = []
    report.runs = commit_runs(out, table, pending)
    return report


def _score_runs(
    det: Detector, lake: Lake, out: Path, run_ids: list[str], jobs: int
) -> Iterator[tuple[str, dict[str, object]]]:
    """(run_id, runs row) of each run in `run_ids`' order, each scored and its samples file
    written by one of `jobs` threads, at most 2 x jobs runs in flight."""
    if jobs == 1:
        for rid in run_ids:
            yield rid, score_one(det, lake, out, rid)
        return
    with ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="trajcheck-score") as pool:
        queue: deque[tuple[str, Future[dict[str, object]]]] = deque()
        for rid in run_ids:
            queue.append((rid, pool.submit(score_one, det, lake, out, rid)))
            if len(queue) >= 2 * jobs:
                done_id, fut = queue.popleft()
                yield done_id, fut.result()
        while queue:
            done_id, fut = queue.popleft()
            yield done_id, fut.result()


def score_one(det: Detector, lake: Lake, out: Path, run_id: str) -> dict[str, object]:
    """Read run `run_id` from `lake`, score it, write SCORES/samples/<run_id>.parquet into
    `out`; returns the run's row of runs.parquet (without source_sha256)."""
    table = lake.read_run_table(run_id, det.channels_)
    n = table.num_rows
    t = table.column("t").to_numpy()
    y = np.empty((n, len(det.channels_)))
    for j, c in enumerate(det.channels_):
        y[:, j] = table.column(c).to_numpy()
    rs, row = score_run_arrays(det, run_id, t, y)
    groups = {f"{name}.score": rs.group_score[:, g] for g, name in enumerate(det.groups_)}
    t_ns = table.column("t_ns").to_numpy()
    write_samples_table(
        out, run_id, samples_table(run_id, t_ns, t, rs.s_model, rs.score, rs.label, groups)
    )
    return row
