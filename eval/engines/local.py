"""The local engine: fit a detector from a lake, score a lake into SCORES.

Scoring streams the lake one run at a time through the engine-neutral core
(`scoring.score_frame`), so memory holds one run whatever the lake's size, and writes

    SCORES/samples/<run_id>.parquet   run_id, t, t_model, score, label, <group>.score|label
    SCORES/runs.parquet               one row per run (see `scoring.score_frame`) + source_sha256

each file written to a temporary name and renamed into place (a crash leaves the old files).
Every run row records the model's hash and the run's source hash: a rerun with the same model
skips runs already scored, so a nightly job over a growing lake does only the new work.
Everything is validated before anything is written.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.detect.groups import is_channel
from trajcheck.eval.detect.scoring import score_frame
from trajcheck.eval.errors import (
    EmptySelectionError,
    IncompatibleModelError,
    MissingChannelsError,
    TrainingDataError,
)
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

SAMPLES_DIR = "samples"
RUNS_FILE = "runs.parquet"

#: Schema of SCORES/runs.parquet (fixed, so appends concatenate).
RUNS_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("verdict", pa.string()),
        ("statistic", pa.float64()),
        ("threshold", pa.float64()),
        ("first_anomaly_s", pa.float64()),
        ("top_channels", pa.list_(pa.string())),
        ("offset_s", pa.float64()),
        ("n_samples", pa.int64()),
        ("known_fraction", pa.float64()),
        ("statistic_window", pa.float64()),
        ("threshold_window", pa.float64()),
        ("statistic_run", pa.float64()),
        ("threshold_run", pa.float64()),
        ("model_hash", pa.string()),
        ("source_sha256", pa.string()),
    ]
)


@dataclass
class ScoreReport:
    """What `score_lake` did: runs scored and skipped, and the whole runs table after it."""

    out: Path
    scored: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    runs: pd.DataFrame = field(default_factory=pd.DataFrame)


def _as_lake(lake: Lake | str | Path) -> Lake:
    return lake if isinstance(lake, Lake) else Lake(lake)


def _select(lake: Lake, where: Mapping[str, str] | None) -> pd.DataFrame:
    if not lake.path.is_dir():
        raise EmptySelectionError(f"{lake.path}: no such lake (run `trajcheck ingest` first)")
    runs = lake.runs(dict(where or {}))
    if runs.empty:
        sel = " ".join(f"{k}={v}" for k, v in (where or {}).items()) or "(all runs)"
        raise EmptySelectionError(f"{lake.path}: no runs match {sel}")
    return runs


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
    lake = _as_lake(lake)
    runs = _select(lake, where)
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
    det._finish()  # the hash covers the recorded selection
    if out is not None:
        det.save(out)
    return det


def _check_compatible(det: Detector, lake: Lake, runs: pd.DataFrame) -> None:
    if det.lake_schema_version_ is not None and det.lake_schema_version_ != LAKE_SCHEMA_VERSION:
        raise IncompatibleModelError(
            f"the model was fitted on lake schema version {det.lake_schema_version_}, this "
            f"trajcheck reads version {LAKE_SCHEMA_VERSION}; refit it with `trajcheck fit`"
        )
    if "schema_version" in runs:
        bad = sorted({int(v) for v in runs["schema_version"].dropna()} - {LAKE_SCHEMA_VERSION})
        if bad:
            raise IncompatibleModelError(
                f"{lake.path}: runs of lake schema version {bad}, expected {LAKE_SCHEMA_VERSION}"
            )
    if det.robot_ is not None and "robot" in runs:
        other = sorted({str(r) for r in runs["robot"].dropna()} - {det.robot_})
        if other:
            raise IncompatibleModelError(
                f"the model was fitted for robot {det.robot_!r} but the selected runs in "
                f"{lake.path} are of robot(s) {other}"
            )
    for rid in runs["run_id"]:
        have = set(lake.channels([rid]))
        lacking = [c for c in det.channels_ if c not in have]
        if lacking:
            raise MissingChannelsError(
                f"{lake.path}: run {rid!r} lacks {len(lacking)} channel(s) the model was "
                f"fitted on: {', '.join(lacking[:6])}{' ...' if len(lacking) > 6 else ''}"
            )


def write_atomic(table: pa.Table, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_scores(out: str | Path) -> pd.DataFrame:
    """SCORES/runs.parquet as a DataFrame (empty with the schema's columns if absent)."""
    path = Path(out) / RUNS_FILE
    if not path.exists():
        return RUNS_SCHEMA.empty_table().to_pandas()
    return pq.read_table(path, schema=RUNS_SCHEMA).to_pandas()


def plan_scoring(
    det: Detector, lake: Lake, out: Path, where: Mapping[str, str] | None, force: bool
) -> tuple[ScoreReport, list[str], dict[str, Any], pd.DataFrame]:
    """What a scoring engine must do: (report with the skipped runs, run ids to score,
    run_id -> source sha256, the existing SCORES/runs table).

    Selection, compatibility checks and the skip rule shared by every engine: a run is skipped
    when SCORES already has a row for it with this model's hash and the same source hash,
    unless `force`. Raises before anything is written.
    """
    runs = _select(lake, where)
    _check_compatible(det, lake, runs)
    existing = read_scores(out)
    sha = dict(zip(runs["run_id"], runs.get("source_sha256", pd.Series(dtype=str)), strict=False))
    done: set[tuple[str, str, str]] = set()
    if not force and not existing.empty:
        done = {
            (r, h, s or "")
            for r, h, s in zip(
                existing["run_id"], existing["model_hash"], existing["source_sha256"], strict=True
            )
        }
    report = ScoreReport(out=out)
    todo: list[str] = []
    for rid in runs["run_id"]:
        if (rid, det.hash_, sha.get(rid) or "") in done:
            report.skipped.append(rid)
        else:
            todo.append(rid)
    return report, todo, sha, existing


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
    lake = _as_lake(lake)
    det = detector._check_fitted()
    out = Path(out)
    report, todo, sha, existing = plan_scoring(det, lake, out, where, force)
    (out / SAMPLES_DIR).mkdir(parents=True, exist_ok=True)
    table = existing
    pending: list[pd.DataFrame] = []
    for i, (rid, df) in enumerate(lake.iter_runs(todo, columns=det.channels_)):
        df = df.assign(run_id=rid)
        samples, run_rows = score_frame(det, df)
        write_atomic(
            pa.Table.from_pandas(samples, preserve_index=False),
            out / SAMPLES_DIR / f"{rid}.parquet",
        )
        pending.append(run_rows.assign(source_sha256=sha.get(rid)))
        report.scored.append(rid)
        if progress is not None:
            progress(rid, i + 1, len(todo))
        if len(pending) >= batch_runs:
            table = commit_runs(out, table, pending)
            pending = []
    table = commit_runs(out, table, pending)
    report.runs = table
    return report


def commit_runs(out: Path, table: pd.DataFrame, pending: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """Merge new run rows (replacing older rows of the same run) and rewrite runs.parquet."""
    if pending:
        new = pd.concat(list(pending), ignore_index=True)
        keep = table[~table["run_id"].isin(new["run_id"])] if not table.empty else table
        table = pd.concat([keep, new], ignore_index=True) if not keep.empty else new
    elif (out / RUNS_FILE).exists():
        return table
    table = table.sort_values("run_id", kind="stable", ignore_index=True)
    cols = {name: table.get(name) for name in RUNS_SCHEMA.names}
    arrow = pa.Table.from_pydict(
        {k: (list(v) if v is not None else [None] * len(table)) for k, v in cols.items()},
        schema=RUNS_SCHEMA,
    )
    write_atomic(arrow, out / RUNS_FILE)
    return table
