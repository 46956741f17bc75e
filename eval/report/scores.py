"""A SCORES folder read for a report: the per-sample and per-run tables and the detector's record.

The layout (SCORES/samples/, SCORES/runs.parquet) is the engines' contract; this module checks
that a folder holds it and reads it into a `Scores`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from trajcheck.eval.detect.labels import VERDICTS
from trajcheck.eval.errors import ReportError

__all__ = ["RUN_COLUMNS", "SAMPLE_COLUMNS", "VERDICTS", "Scores", "read_scores"]

#: Sample columns every report reads (per-joint `<group>.score` / `<group>.label` are optional).
SAMPLE_COLUMNS = ("run_id", "t", "score", "label")
#: Run columns every report reads.
RUN_COLUMNS = ("run_id", "verdict", "statistic", "threshold", "first_anomaly_s", "top_channels")


@dataclass
class Scores:
    """A SCORES folder read into memory: samples (run_id, t, score, label, per-joint columns),
    runs (one row per run) and whatever the detector recorded about itself in `meta`."""

    path: Path
    samples: pd.DataFrame
    runs: pd.DataFrame
    meta: dict[str, Any] = field(default_factory=dict)


def read_scores(path: str | Path, *, columns: Sequence[str] | None = None) -> Scores:
    """Read SCORES/samples/ and SCORES/runs.parquet, checking the fixed layout.

    columns: sample columns to read besides run_id, t, score, label (None = all).
    """
    path = Path(path)
    runs_file, samples_dir = path / "runs.parquet", path / "samples"
    if not path.is_dir():
        raise ReportError(f"{path}: no such SCORES folder (write one with `trajcheck score`)")
    if not runs_file.is_file():
        raise ReportError(f"{path}: runs.parquet is missing; is this a SCORES folder?")
    if not samples_dir.exists():
        raise ReportError(f"{path}: samples/ is missing; is this a SCORES folder?")
    try:
        runs = pd.read_parquet(runs_file)
        cols = None if columns is None else list(dict.fromkeys([*SAMPLE_COLUMNS, *columns]))
        samples = pd.read_parquet(samples_dir, columns=cols)
    except (OSError, ValueError) as err:  # pyarrow's errors derive from these
        raise ReportError(f"{path}: cannot read the SCORES Parquet files: {err}") from err
    _check_tables(path, runs, samples)
    samples["run_id"] = samples["run_id"].astype(str)
    runs["run_id"] = runs["run_id"].astype(str)
    return Scores(path=path, samples=samples, runs=runs, meta=_read_meta(path, runs_file))


def _check_tables(path: Path, runs: pd.DataFrame, samples: pd.DataFrame) -> None:
    """The columns a report needs are there and every verdict is a known word."""
    for name, frame, need in (
        ("runs.parquet", runs, RUN_COLUMNS),
        ("samples/", samples, SAMPLE_COLUMNS),
    ):
        missing = [c for c in need if c not in frame.columns]
        if missing:
            raise ReportError(f"{path / name}: missing column(s) {', '.join(missing)}")
    bad = sorted(set(runs["verdict"].astype(str)) - set(VERDICTS))
    if bad:
        raise ReportError(
            f"{path / 'runs.parquet'}: verdict must be one of {', '.join(VERDICTS)}; "
            f"found {', '.join(bad)}"
        )


def _read_meta(path: Path, runs_file: Path) -> dict[str, Any]:
    """The detector's own record (lake, model, nominal rates), wherever it left one."""
    meta: dict[str, Any] = {}
    for name in ("meta.json", "scores.json"):
        if (path / name).is_file():
            try:
                meta.update(json.loads((path / name).read_text()))
            except json.JSONDecodeError as err:
                raise ReportError(f"{path / name}: not valid JSON: {err}") from err
    import pyarrow.parquet as pq

    kv = pq.read_schema(runs_file).metadata or {}
    for key, value in kv.items():
        k = key.decode(errors="replace")
        if k.startswith("trajcheck"):
            try:
                parsed = json.loads(value)
            except json.JSONDecodeError:
                parsed = value.decode(errors="replace")
            if isinstance(parsed, dict):
                meta.update(parsed)
            else:
                meta[k] = parsed
    return meta
