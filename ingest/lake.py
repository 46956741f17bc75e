"""Read access to a lake: the runs table and one run's samples at a time.

Every page read is checked against its checksum (`core.parquet`): a damaged lake file is a
`ParquetChecksumError` naming it.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from trajcheck.core import parquet
from trajcheck.ingest.errors import LakeError, RunNotFoundError
from trajcheck.ingest.labels import label_columns
from trajcheck.ingest.layout import (
    RUNS,
    RUNS_SCHEMA,
    SAMPLES,
    pending_dir,
    runs_file,
    samples_dir,
)


class Lake:
    """A trajcheck lake on disk (see `trajcheck.ingest.layout` and the README).

    lake = Lake("lake")            # created on first ingest; reading an empty lake is fine
    lake.runs()                    # one row per committed run
    lake.read_run(run_id)          # run_id, t_ns, t and channel columns, sorted by t
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise LakeError(f"{self.path}: a lake is a directory, this is a file")

    def __repr__(self) -> str:
        return f"Lake({str(self.path)!r})"

    def run_ids(self) -> list[str]:
        """Ids of the committed runs, sorted."""
        folder = self.path / RUNS
        if not folder.is_dir():
            return []
        return sorted(p.stem for p in folder.glob("*.parquet"))

    def runs(self, where: dict[str, str] | None = None) -> pd.DataFrame:
        """The runs table (one row per committed run, sorted by run_id).

        where: column -> value; keeps rows whose column equals the value (as strings).
        Label keys given at ingest (`--set`) other than the runs/ columns are columns too
        (null where a run lacks the key), so `where` selects on them.
        """
        ids = self.run_ids()
        if ids:
            tables = [parquet.read_table(runs_file(self.path, i), schema=RUNS_SCHEMA) for i in ids]
            df = pa.concat_tables(tables).to_pandas()
        else:
            df = RUNS_SCHEMA.empty_table().to_pandas()
        for key, values in label_columns(df["labels"].tolist()).items():
            df[key] = values
        for col, value in (where or {}).items():
            if col not in df.columns:
                raise LakeError(
                    f"{self.path}: runs table has no column {col!r}; columns: {list(df.columns)}"
                )
            df = df[df[col].astype(str) == str(value)]
        return df.reset_index(drop=True)

    def _check(self, run_id: str) -> None:
        if not runs_file(self.path, run_id).exists():
            raise RunNotFoundError(f"{self.path}: no run {run_id!r} in the lake")

    def channels(self, run_ids: Sequence[str] | None = None) -> list[str]:
        """Channel columns of the given runs (all runs by default), in lake order, no repeats."""
        ids = self.run_ids() if run_ids is None else list(run_ids)
        seen: dict[str, None] = {}
        for run_id in ids:
            self._check(run_id)
            row = parquet.read_table(runs_file(self.path, run_id), columns=["channels"])
            seen.update(dict.fromkeys(json.loads(row["channels"][0].as_py())))
        return list(seen)

    def read_run(self, run_id: str, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """One run's samples sorted by t: run_id (categorical), t_ns (int64 ns), t (s from
        first sample), channels; `Detector.score(lake.read_run(run_id))` scores it.

        columns: channel columns to read (run_id, t_ns and t always come); None = all.
        """
        df = self.read_run_table(run_id, columns).to_pandas()
        df.insert(0, "run_id", pd.Categorical.from_codes(np.zeros(len(df), np.int8), [run_id]))
        return df

    def read_run_table(self, run_id: str, columns: Sequence[str] | None = None) -> pa.Table:
        """`read_run` as an Arrow table without run_id (no pandas on the way: what the scoring
        engine reads): t_ns, t, channels, sorted by t (stable)."""
        self._check(run_id)
        cols = (
            None
            if columns is None
            else ["t_ns", "t", *(c for c in columns if c not in ("t_ns", "t", "run_id"))]
        )
        table = self._read_parts(run_id, cols)
        t = table.column("t").to_numpy()
        if len(t) > 1 and not (t[1:] >= t[:-1]).all():
            table = table.take(np.argsort(t, kind="stable"))
        return table

    def _read_parts(self, run_id: str, cols: list[str] | None) -> pa.Table:
        """A committed run's part files, from samples/ or, just after its commit (or after an
        ingest killed right then), from `_staging/run_id=<id>` (see `layout`)."""
        for _ in range(3):  # the last rename may move the folder while it is read
            folder = samples_dir(self.path, run_id)
            if not folder.is_dir():
                folder = pending_dir(self.path, run_id)
            parts = sorted(folder.glob("part-*.parquet"))
            if not parts:
                continue
            try:
                if cols is not None:
                    have = set(pq.read_schema(parts[0]).names)
                    missing = [c for c in cols if c not in have]
                    if missing:
                        raise LakeError(f"{self.path}: run {run_id!r} has no column {missing[0]!r}")
                return pa.concat_tables([parquet.read_table(p, columns=cols) for p in parts])
            except FileNotFoundError:
                continue
        raise LakeError(
            f"{samples_dir(self.path, run_id)}: run {run_id!r} is in runs/ but its samples are "
            f"missing (remove runs/{run_id}.parquet and ingest its source again)"
        )

    def iter_runs(
        self, run_ids: Sequence[str] | None = None, columns: Sequence[str] | None = None
    ) -> Iterator[tuple[str, pd.DataFrame]]:
        """(run_id, samples) one run at a time, so memory holds one run."""
        for run_id in self.run_ids() if run_ids is None else run_ids:
            yield run_id, self.read_run(run_id, columns)

    @property
    def samples_path(self) -> Path:
        """LAKE/samples, the Hive-partitioned dataset (read it with pandas, pyarrow, DuckDB)."""
        return self.path / SAMPLES
