"""Write one run into a lake atomically: stage pieces, resolve their overlaps, commit.

Pieces (sorted, cleaned stretches of a run) are written one at a time to a staging folder
inside the lake, so memory stays bounded by one piece. At commit, pieces whose time ranges
overlap (stamps out of order across a piece boundary) are merged and re-sorted, the `t`
column is made relative to the run's first sample, the samples folder is renamed to
`_staging/run_id=<id>`, the runs/ row is renamed into `runs/` (the commit marker), and the
samples folder is renamed into `samples/` last, so Hive readers of `samples/` only ever see
committed runs (see `trajcheck.ingest.layout`). A per-run `flock` makes concurrent ingests of
the same source safe; different runs never contend.
Every Parquet file is written with page checksums and read back verified (`core.parquet`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import uuid
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from trajcheck.core import parquet
from trajcheck.ingest.layout import (
    LOCKS,
    PARTITION,
    RUNS_SCHEMA,
    SAMPLES,
    STAGING,
    pending_dir,
    runs_file,
    samples_dir,
    samples_schema,
)

#: Called with a stage name at each commit step; tests use it to kill an ingest mid-way.
CommitHook = Callable[[str], None]


def no_hook(stage: str) -> None:
    """The default `CommitHook`: does nothing."""
    return


@dataclass
class _PieceFile:
    path: Path
    t_min: int
    t_max: int
    rows: int


@dataclass
class RunWriter:
    """Stage one run's samples in `lake`; `commit` publishes them, `abort` discards them.

    channels: channel columns in lake order; every piece has exactly these columns.
    """

    lake: Path
    run_id: str
    channels: list[str]
    hook: CommitHook = no_hook
    counts: Counter[str] = field(default_factory=Counter)
    _pieces: list[_PieceFile] = field(default_factory=list)
    _t0: int | None = None

    def __post_init__(self) -> None:
        self.schema = samples_schema(self.channels)
        root = self.lake / STAGING
        root.mkdir(parents=True, exist_ok=True)
        self.stage = root / f"{self.run_id}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        (self.stage / "samples").mkdir(parents=True)

    @property
    def n_rows(self) -> int:
        """Rows staged so far."""
        return sum(p.rows for p in self._pieces)

    def write_piece(self, t_ns: np.ndarray, values: np.ndarray) -> None:
        """Stage a sorted piece: t_ns (K,) int64 ns, values (K, C) float64, NaN = null."""
        if t_ns.size == 0:
            return
        if self._t0 is None:
            self._t0 = int(t_ns[0])
        path = self.stage / "samples" / f"piece-{len(self._pieces):05d}.parquet"
        parquet.write_table(self._table(t_ns, values, self._t0), path, use_dictionary=False)
        self._pieces.append(_PieceFile(path, int(t_ns[0]), int(t_ns[-1]), int(t_ns.size)))

    def _table(self, t_ns: np.ndarray, values: np.ndarray, t0: int) -> pa.Table:
        t = (t_ns - t0).astype(np.float64) * 1e-9
        arrays = [pa.array(t_ns, pa.int64()), pa.array(t, pa.float64())]
        nulls = np.isnan(values)
        arrays += [
            pa.array(values[:, i], pa.float64(), mask=nulls[:, i] if nulls[:, i].any() else None)
            for i in range(values.shape[1])
        ]
        return pa.Table.from_arrays(arrays, schema=self.schema)

    def finish(
        self, merge: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    ) -> tuple[np.ndarray, int, int]:
        """Resolve overlapping pieces and rebase `t`; returns (intervals, t_start, t_end).

        merge: (t_ns, values) of several overlapping pieces -> sorted, de-duplicated ones.
        intervals: (n-1,) int64 ns between consecutive samples of the whole run (for rates).
        """
        self._merge_overlaps(merge)
        t_start = min(p.t_min for p in self._pieces)
        t_end = max(p.t_max for p in self._pieces)
        if t_start != self._t0:  # an earlier sample turned up after the first piece
            for p in self._pieces:
                tbl = parquet.read_table(p.path)
                vals = (
                    np.column_stack([tbl[c].to_numpy(zero_copy_only=False) for c in self.channels])
                    if self.channels
                    else np.empty((tbl.num_rows, 0))
                )
                parquet.write_table(
                    self._table(tbl["t_ns"].to_numpy(), vals, t_start), p.path, use_dictionary=False
                )
            self._t0 = t_start
        self._pieces.sort(key=lambda p: p.t_min)
        final = self.stage / "samples"
        intervals = []
        last: int | None = None
        for i, p in enumerate(self._pieces):
            t = parquet.read_table(p.path, columns=["t_ns"])["t_ns"].to_numpy()
            if last is not None:
                intervals.append(np.array([t[0] - last]))
            intervals.append(np.diff(t))
            last = int(t[-1])
            dest = final / f"part-{i:05d}.parquet"
            os.rename(p.path, dest)
            p.path = dest
        return np.concatenate(intervals) if intervals else np.empty(0, np.int64), t_start, t_end

    def _merge_overlaps(
        self, merge: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    ) -> None:
        pieces = sorted(self._pieces, key=lambda p: p.t_min)
        clusters: list[list[_PieceFile]] = []
        for p in pieces:
            # Touching ranges count as overlapping: equal stamps may be duplicates.
            if clusters and p.t_min <= max(q.t_max for q in clusters[-1]):
                clusters[-1].append(p)
            else:
                clusters.append([p])
        out: list[_PieceFile] = []
        for group in clusters:
            if len(group) == 1:
                out.append(group[0])
                continue
            tbl = pa.concat_tables([parquet.read_table(p.path) for p in group])
            t_ns = tbl["t_ns"].to_numpy()
            vals = np.column_stack(
                [tbl[c].to_numpy(zero_copy_only=False).astype(np.float64) for c in self.channels]
            )
            t_ns, vals = merge(t_ns, vals)
            for p in group:
                p.path.unlink()
            path = group[0].path
            parquet.write_table(
                self._table(t_ns, vals, self._t0 or int(t_ns[0])), path, use_dictionary=False
            )
            out.append(_PieceFile(path, int(t_ns[0]), int(t_ns[-1]), int(t_ns.size)))
        self._pieces = out

    def commit(self, runs_row: dict[str, object]) -> bool:
        """Publish the run; False (and nothing changed) when it was already in the lake."""
        row = pa.Table.from_pylist([runs_row], schema=RUNS_SCHEMA)
        parquet.write_table(row, self.stage / "run.parquet")
        (self.lake / SAMPLES).mkdir(exist_ok=True)
        marker = runs_file(self.lake, self.run_id)
        marker.parent.mkdir(exist_ok=True)
        with run_lock(self.lake, self.run_id):
            if marker.exists():
                self.abort()
                return False
            dest = samples_dir(self.lake, self.run_id)
            pending = pending_dir(self.lake, self.run_id)
            for left in (dest, pending):  # left by an ingest killed before its commit
                if left.exists():
                    shutil.rmtree(left)
            self.hook("before_samples_rename")
            os.rename(self.stage / "samples", pending)
            self.hook("before_runs_rename")
            os.replace(self.stage / "run.parquet", marker)  # the commit
            self.hook("before_samples_publish")
            os.rename(pending, dest)
        self.abort()
        return True

    def abort(self) -> None:
        """Remove the staging folder (idempotent)."""
        shutil.rmtree(self.stage, ignore_errors=True)


@contextlib.contextmanager
def run_lock(lake: Path, run_id: str) -> Iterator[None]:
    """Exclusive lock on one run id across processes; released if the process dies."""
    locks = lake / LOCKS
    locks.mkdir(exist_ok=True)
    with (locks / f"{run_id}.lock").open("a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def sweep(lake: Path) -> int:
    """Finish or remove work left by killed ingests; how many leftovers were handled.

    A committed run's samples still in `_staging/run_id=<id>` are renamed into samples/; dead
    staging folders and samples of runs that never committed are removed. Safe while other
    ingests run: a staging folder is removed only when its process is gone, anything of a run
    only under that run's lock. Best effort: a leftover that cannot be touched (a read-only
    lake) stays, invisible to readers, for a later sweep.
    """
    removed = 0
    staging = lake / STAGING
    for d in _entries(staging):
        if d.name.startswith(f"{PARTITION}="):
            removed += _settle(lake, d.name.split("=", 1)[1])
            continue
        parts = d.name.split(".")
        if len(parts) == 3 and parts[1].isdigit() and not _alive(int(parts[1])):
            shutil.rmtree(d, ignore_errors=True)
            removed += 1
    for d in _entries(lake / SAMPLES):
        run_id = d.name.split("=", 1)[1] if d.name.startswith(f"{PARTITION}=") else None
        if run_id is not None and not runs_file(lake, run_id).exists():
            removed += _settle(lake, run_id)
    return removed


def _entries(folder: Path) -> list[Path]:
    try:
        return sorted(folder.iterdir()) if folder.is_dir() else []
    except OSError:
        return []


def _settle(lake: Path, run_id: str) -> int:
    """Under the run's lock: publish a committed run's pending samples, drop uncommitted ones."""
    pending, dest = pending_dir(lake, run_id), samples_dir(lake, run_id)
    try:
        with run_lock(lake, run_id):
            committed = runs_file(lake, run_id).exists()
            if committed and pending.exists() and not dest.exists():
                os.rename(pending, dest)
                return 1
            stale = [pending] if committed else [pending, dest]
            gone = [d for d in stale if d.exists()]
            for d in gone:
                shutil.rmtree(d)
            return len(gone)
    except OSError:
        return 0


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
