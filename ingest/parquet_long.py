"""The long Parquet layout (`run, t, joint, position, velocity, effort`), streamed in batches.

One row holds one joint of one sample. Two passes, each reading the file batch by batch:

1. `LongFile.scan` reads the run, joint and time columns: each run's joint names in first-seen
   order (for its robot profile), whether its rows come in time order, and the checks (no null
   run or joint, valid times) before anything is written.
2. `LongFile.pieces` reads one run (row groups whose run statistics exclude it are skipped) and
   pivots its rows into pieces of samples. The rows of one sample may straddle two batches: the
   rows of the newest stamp are held back for the next piece, so every sample is whole.

Memory is bounded by a batch, whatever the file size, when each run's rows are in time order
(runs may interleave). A run whose rows are not (a file sorted by joint) is gathered whole
before it is pivoted: memory then grows with that run.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from trajcheck.ingest.channels import Piece
from trajcheck.ingest.clean import MISSING, missing_mask
from trajcheck.ingest.errors import CorruptSourceError, ParquetSchemaError
from trajcheck.ingest.sensors import null_invalid_sensors

#: Rows read per batch in the scan, and per sample-piece joint in the pivot.
SCAN_ROWS = 1 << 16


@dataclass(frozen=True)
class LongColumns:
    """Column names of a long file: run, joint, time, and the value columns present.

    values: (column, field index: 0 position, 1 velocity, 2 effort) for each value column.
    sensors: sensor channel columns present (`sensors.SENSOR_CHANNELS`, lake order); a
        sample's value is the first non-null one among its rows.
    """

    run: str
    joint: str
    time: str
    values: tuple[tuple[str, int], ...]
    sensors: tuple[str, ...] = ()


@dataclass
class LongRun:
    """What the scan learnt about one run of a long file."""

    key: str
    joints: dict[str, None] = field(default_factory=dict)  # names, first-seen order
    ordered: bool = True  # rows in non-decreasing time order
    last_t: int | None = None
    rows: int = 0


class BatchSource(Protocol):
    """A table file read in batches: Parquet (`ParquetTable`) or CSV (`csv_source.CsvTable`)."""

    def batches(
        self, columns: list[str] | None, groups: list[int] | None, size: int
    ) -> Iterator[pa.RecordBatch]:
        """Batches of `columns` (None: all) of the row groups `groups` (None: all)."""
        ...

    def groups_with(self, column: str, key: str) -> list[int] | None:
        """Row groups whose `column` may hold `key` (None: all)."""
        ...


class ParquetTable:
    """A Parquet file as a `BatchSource`: one row group after the other, statistics used to
    skip row groups without a run."""

    def __init__(self, file: pq.ParquetFile) -> None:
        self.file = file

    def batches(
        self, columns: list[str] | None, groups: list[int] | None, size: int
    ) -> Iterator[pa.RecordBatch]:
        """See `row_group_batches`."""
        return row_group_batches(self.file, columns, groups, size)

    def groups_with(self, column: str, key: str) -> list[int] | None:
        """Row groups that may hold `key` by their `column` statistics (None: all)."""
        meta = self.file.metadata
        names = [meta.schema.column(k).path for k in range(meta.num_columns)]
        if column not in names or not pa.types.is_string(self.file.schema_arrow.field(column).type):
            return None
        k = names.index(column)
        groups = []
        for i in range(meta.num_row_groups):
            st = meta.row_group(i).column(k).statistics
            try:
                if st is None or not st.has_min_max or st.min <= key <= st.max:
                    groups.append(i)
            except TypeError:  # statistics as bytes: cannot tell
                groups.append(i)
        return groups


class LongFile:
    """A long-layout table file (Parquet or CSV) read in batches.

    time_of: time column (pyarrow array) -> (K,) int64 ns, checked (see `timecol`).
    rows_per_piece: samples per piece handed on.
    """

    def __init__(
        self,
        table: BatchSource,
        path: Path,
        cols: LongColumns,
        time_of: Callable[[pa.Array], np.ndarray],
        rows_per_piece: int,
    ) -> None:
        self.table, self.path, self.cols = table, path, cols
        self.time_of = time_of
        self.rows_per_piece = max(1, rows_per_piece)

    # -- reading --------------------------------------------------------------------------------
    def _batches(
        self, columns: list[str], groups: list[int] | None, size: int
    ) -> Iterator[pa.RecordBatch]:
        try:
            yield from self.table.batches(columns, groups, size)
        except (pa.ArrowException, OSError) as err:
            raise CorruptSourceError(f"{self.path}: cannot read Parquet data: {err}") from err

    def _codes(self, batch: pa.RecordBatch, name: str) -> tuple[np.ndarray, list[str]]:
        """(K,) int codes of a text column and the texts they stand for."""
        col = batch.column(name)
        if col.null_count:
            c = self.cols
            raise ParquetSchemaError(
                f"{self.path}: long Parquet has null {c.run!r} or {c.joint!r} values"
            )
        try:
            enc = pc.dictionary_encode(col.cast(pa.string()))
        except pa.ArrowException as err:
            raise ParquetSchemaError(
                f"{self.path}: column {name!r} has type {col.type}, expected text or integers"
            ) from err
        return enc.indices.to_numpy(zero_copy_only=False), enc.dictionary.to_pylist()

    # -- pass 1 ---------------------------------------------------------------------------------
    def scan(self) -> list[LongRun]:
        """Every run of the file in first-seen order; raises on null keys and bad times."""
        c = self.cols
        runs: dict[str, LongRun] = {}
        for batch in self._batches([c.run, c.joint, c.time], None, SCAN_ROWS):
            keys, key_names = self._codes(batch, c.run)
            joints, joint_names = self._codes(batch, c.joint)
            t = self.time_of(batch.column(c.time))
            for rows in _groups(keys):
                run = runs.setdefault(key_names[keys[rows[0]]], LongRun(key_names[keys[rows[0]]]))
                seen, first = np.unique(joints[rows], return_index=True)
                run.joints.update(dict.fromkeys(joint_names[j] for j in seen[np.argsort(first)]))
                tr = t[rows]
                if run.ordered and (
                    (run.last_t is not None and tr[0] < run.last_t) or np.any(np.diff(tr) < 0)
                ):
                    run.ordered = False
                run.last_t = int(tr[-1]) if run.last_t is None else max(run.last_t, int(tr.max()))
                run.rows += rows.size
        return list(runs.values())

    # -- pass 2 ---------------------------------------------------------------------------------
    def pieces(
        self, run: LongRun, index: dict[str, int], n_joints: int, dropped: Counter[str]
    ) -> Iterator[Piece]:
        """The run's samples as pieces (sorted stamps, (S, J, 3) values, MISSING = absent).

        index: joint name -> canonical index (names outside it are skipped); dropped: counts
        (t, joint) rows met twice (`duplicates_dropped`, `conflicting_duplicate_dropped`).
        """
        c = self.cols
        limit = self.rows_per_piece * max(1, len(run.joints))
        columns = [c.run, c.time, c.joint, *(v for v, _ in c.values), *c.sensors]
        held: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        n_held = 0
        for batch in self._batches(columns, self.table.groups_with(c.run, run.key), limit):
            rows = self._rows(batch, run.key, index, n_joints)
            if rows is None:
                continue
            held.append(rows)
            n_held += rows[0].size
            if run.ordered and n_held >= limit:
                t, col, vals, sens = (np.concatenate(x) for x in zip(*held, strict=True))
                cut = int(np.searchsorted(t, t[-1], side="left"))  # rows of the newest stamp wait
                if cut:
                    yield self._pivot(t[:cut], col[:cut], vals[:cut], sens[:cut], n_joints, dropped)
                held, n_held = [(t[cut:], col[cut:], vals[cut:], sens[cut:])], t.size - cut
        if n_held:
            t, col, vals, sens = (np.concatenate(x) for x in zip(*held, strict=True))
            yield self._pivot(t, col, vals, sens, n_joints, dropped)

    def _pivot(self, t, col, vals, sens, n_joints, dropped) -> Piece:  # type: ignore[no-untyped-def]
        piece = pivot(t, col, vals, n_joints, dropped)
        if self.cols.sensors:
            values = first_per_stamp(t, sens, piece.t_ns, dropped)
            piece.sensors = null_invalid_sensors(values, list(self.cols.sensors), dropped)
        return piece

    def _rows(
        self, batch: pa.RecordBatch, key: str, index: dict[str, int], n_joints: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """(t_ns, joint index, (K, 3) values, (K, S) sensor values) of the batch's rows of
        run `key`, or None."""
        c = self.cols
        batch = batch.filter(pc.equal(batch.column(c.run).cast(pa.string()), key))
        if batch.num_rows == 0:
            return None
        t = self.time_of(batch.column(c.time))
        codes, names = self._codes(batch, c.joint)
        lut = np.array([index.get(n, n_joints) for n in names], dtype=np.intp)
        vals = np.full((batch.num_rows, 3), MISSING)
        for name, k in c.values:
            vals[:, k] = float_column(batch.column(name))
        sens = np.empty((batch.num_rows, len(c.sensors)))
        for k, name in enumerate(c.sensors):
            sens[:, k] = float_column(batch.column(name))
        return t, lut[codes], vals, sens


def float_column(col: pa.Array | pa.ChunkedArray) -> np.ndarray:
    """(K,) float64 of a numeric column, `clean.MISSING` where it is null."""
    col = col.cast(pa.float64())
    v = col.to_numpy(zero_copy_only=False)
    if col.null_count:
        v = np.where(col.is_null().to_numpy(zero_copy_only=False), MISSING, v)
    return v


def first_per_stamp(
    t_ns: np.ndarray, values: np.ndarray, stamps: np.ndarray, dropped: Counter[str]
) -> np.ndarray:
    """(S, C) per stamp of `stamps` (sorted unique), the first value of each column among the
    rows t_ns (K,) / values (K, C) with that stamp that is not missing (MISSING where none).
    Other non-missing values that differ are counted as `sensor_conflicting_value_dropped`."""
    out = np.full((stamps.size, values.shape[1]), MISSING)
    row = np.searchsorted(stamps, t_ns)
    for k in range(values.shape[1]):
        v = values[:, k]
        have = np.flatnonzero(~missing_mask(v))
        if have.size == 0:
            continue
        _, first = np.unique(row[have], return_index=True)
        out[row[have[first]], k] = v[have[first]]
        chosen = out[row[have], k]
        differs = ~((v[have] == chosen) | (np.isnan(v[have]) & np.isnan(chosen)))
        dropped["sensor_conflicting_value_dropped"] += int(differs.sum())
    return out


def row_group_batches(
    file: pq.ParquetFile, columns: list[str] | None, groups: list[int] | None, size: int
) -> Iterator[pa.RecordBatch]:
    """Batches of at most `size` rows of `columns`, one row group (of `groups`, None = all)
    after the other, each through a reader of its own: pyarrow's reader over many row groups
    keeps memory that grows with the file (apache/arrow#43387), one per row group does not."""
    for g in range(file.num_row_groups) if groups is None else groups:
        yield from file.iter_batches(batch_size=size, columns=columns, row_groups=[g])


def _groups(codes: np.ndarray) -> list[np.ndarray]:
    """Row indices per distinct code, groups in first-seen order, rows in file order."""
    order = np.argsort(codes, kind="stable")
    bounds = np.flatnonzero(np.diff(codes[order])) + 1
    groups = np.split(order, bounds)
    return sorted(groups, key=lambda g: int(g[0]))


def pivot(
    t_ns: np.ndarray, col: np.ndarray, values: np.ndarray, n_joints: int, dropped: Counter[str]
) -> Piece:
    """Rows (t_ns (K,), joint index (K,) with n_joints = outside the profile, values (K, 3))
    -> one Piece: sorted unique stamps, (S, n_joints, 3) values, MISSING where no row.

    (t, joint) pairs that occur twice: exact copies are dropped, conflicts keep the first row;
    both are counted in `dropped`.
    """
    stamps, row = np.unique(t_ns, return_inverse=True)
    arr = np.full((stamps.size, n_joints + 1, 3), MISSING)
    pair = row.astype(np.int64) * (n_joints + 1) + col
    _, first = np.unique(pair, return_index=True)
    if first.size < pair.size:
        rest = np.setdiff1d(np.arange(pair.size), first)
        kept = {int(pair[i]): i for i in first}
        for i in rest:
            k = kept[int(pair[i])]
            same = np.array_equal(values[i], values[k], equal_nan=True)
            dropped["duplicates_dropped" if same else "conflicting_duplicate_dropped"] += 1
    arr[row[first], col[first]] = values[first]
    return Piece(stamps, arr[:, :n_joints])
