"""Read Parquet inputs: a wide layout (time plus channel columns) or a long layout
(`run, t, joint, position, velocity, effort`), with configurable column names. Both are read
in batches (the long layout by `parquet_long`), so memory does not grow with the file.

Pages that carry a CRC are verified as they are read (`core.parquet`): damaged bytes are a
CorruptSourceError naming the file. A file whose pages carry none ingests with
`NO_CHECKSUM_NOTE` in its runs' notes."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from trajcheck.core import parquet
from trajcheck.ingest.channels import BASE_FIELDS, FIELDS, Piece
from trajcheck.ingest.clean import MISSING
from trajcheck.ingest.errors import CorruptSourceError, MappingError, ParquetSchemaError
from trajcheck.ingest.parquet_long import (
    BatchSource,
    LongColumns,
    LongFile,
    ParquetTable,
    float_column,
)
from trajcheck.ingest.profiles import RobotProfile, resolve_profile
from trajcheck.ingest.rename import compile_renames, rename_columns
from trajcheck.ingest.sensors import SENSOR_CHANNELS, null_invalid_sensors
from trajcheck.ingest.sources import Source
from trajcheck.ingest.timecol import time_to_ns

TRUTH_KEY = b"trajcheck.truth"
WIDE = "parquet-wide"
LONG = "parquet-long"
#: A run's note when its source file's pages carry no CRC (`core.parquet.has_page_checksums`).
NO_CHECKSUM_NOTE = "source Parquet file has no page checksums: its bytes could not be verified"


@dataclass(frozen=True)
class ParquetMapping:
    """Column names of Parquet inputs.

    layout: "auto" (long when the joint column exists), "wide" or "long".
    time: time column; "auto" takes `t_ns` (int ns) when present, else `t` (seconds).
    time_unit: "auto" (ns for integer columns, s otherwise), "s", "ms", "us" or "ns".
    run, joint, position, velocity, effort: long-layout columns.
    separator: wide layout channel columns are `<joint><separator><field>`.
    rename: wide layout: source column or pattern -> `<joint>.<field>`, applied first
        (see `trajcheck.ingest.rename`: regular expressions matching whole names, groups).
    """

    layout: str = "auto"
    time: str = "auto"
    time_unit: str = "auto"
    run: str = "run"
    joint: str = "joint"
    position: str = "position"
    velocity: str = "velocity"
    effort: str = "effort"
    separator: str = "."
    rename: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.layout not in ("auto", "wide", "long"):
            raise MappingError(f"Parquet layout must be auto, wide or long, not {self.layout!r}")
        if self.time_unit not in ("auto", "s", "ms", "us", "ns"):
            raise MappingError(
                f"Parquet time unit must be auto, s, ms, us or ns, not {self.time_unit!r}"
            )
        compile_renames(self.rename)  # a bad pattern is an error before any file is read


@dataclass
class ParquetRun:
    """One run read from a Parquet file (a long file may hold several)."""

    key: str | None
    profile: RobotProfile
    pieces: Iterator[Piece]
    format: str
    timestamp_source: str
    dropped: Counter[str] = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)
    sensor_channels: list[str] = field(default_factory=list)  # lake order


class ParquetSource:
    """A Parquet input file: its truth metadata and its runs.

    Subclasses read other files in the same layouts (`csv_source.CsvSource`): they set
    `formats`, `kind` and `time_candidates` and give `_open_file` and `_fix_types`.
    """

    formats: tuple[str, str] = (WIDE, LONG)  # runs.format of the wide and the long layout
    kind = "Parquet"  # the file type, in messages
    time_candidates: tuple[str, ...] = ("t_ns", "t")  # time columns taken in "auto"

    def __init__(
        self,
        source: Source,
        *,
        mapping: ParquetMapping | None = None,
        profile: RobotProfile | None = None,
        rows_per_piece: int = 16384,
    ) -> None:
        self.source = source
        self.mapping = mapping or ParquetMapping()
        self.profile = profile
        self.rows_per_piece = rows_per_piece
        self._open_file(source.path)
        names = self.schema.names
        m = self.mapping
        self.layout = m.layout
        if self.layout == "auto":
            self.layout = "long" if m.joint in names else "wide"
        self.time_col = self._time_column(names)
        self.time_unit = m.time_unit

    def _open_file(self, path: Path) -> None:
        """Set `table`, `schema`, `notes` and `truth` (from the file's metadata)."""
        try:
            self.file = parquet.ParquetFile(path)  # pages with a CRC are verified
            self.notes = [] if parquet.has_page_checksums(path) else [NO_CHECKSUM_NOTE]
            self.schema = self.file.schema_arrow
        except (pa.ArrowException, OSError) as err:
            raise CorruptSourceError(f"{path}: not a readable Parquet file: {err}") from err
        self.table: BatchSource = ParquetTable(self.file)
        meta = self.schema.metadata or {}
        raw = meta.get(TRUTH_KEY)
        self.truth = raw.decode("utf-8", "replace") if raw is not None else None

    def _fix_types(self, value_columns: list[str], text_columns: list[str]) -> None:
        """Called with the columns a layout reads, before any is read (a Parquet file's
        types are its own; `CsvSource` fixes the types it infers)."""

    def _missing(self, needed: list[str], what: str) -> None:
        names = self.schema.names
        missing = [c for c in needed if c not in names]
        if missing:
            raise ParquetSchemaError(
                f"{self.source.path}: {what} {self.kind} needs columns {missing}, which are "
                f"absent; columns: {names[:12]}{' ...' if len(names) > 12 else ''} "
                "(map names with the column-mapping options)"
            )

    def _check_numbers(self, column: str) -> None:
        typ = self.schema.field(column).type
        if not (pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_null(typ)):
            raise ParquetSchemaError(
                f"{self.source.path}: column {column!r} has type {typ}, expected numbers"
            )

    def _time_column(self, names: list[str]) -> str:
        m = self.mapping
        if m.time != "auto":
            self._missing([m.time], self.layout)
            return m.time
        for cand in self.time_candidates:
            if cand in names:
                return cand
        self._missing(["t"], self.layout)
        return "t"

    def _to_ns(self, col: pa.ChunkedArray | pa.Array) -> np.ndarray:
        """(K,) int64 ns of the time column, checked (see `timecol.time_to_ns`)."""
        return time_to_ns(col, path=self.source.path, name=self.time_col, unit=self.time_unit)

    def runs(self) -> list[ParquetRun]:
        """The file's runs (one for the wide layout)."""
        return [self._wide()] if self.layout == "wide" else self._long()

    # -- wide -----------------------------------------------------------------------------------
    def _wide(self) -> ParquetRun:
        m = self.mapping
        names = rename_columns(self.schema.names, compile_renames(m.rename), self.source.path)
        joints: dict[str, dict[str, str]] = {}
        for src, name in zip(self.schema.names, names, strict=True):
            joint, sep, fld = name.rpartition(m.separator)
            if sep and fld in FIELDS and joint and not joint.startswith("base"):
                joints.setdefault(joint, {})[fld] = src
        if not joints:
            raise ParquetSchemaError(
                f"{self.source.path}: wide {self.kind} has no "
                f"`<joint>{m.separator}position|velocity|effort` column; columns: "
                f"{self.schema.names[:12]} (use the mapping options)"
            )
        notes: list[str] = list(self.notes)
        profile = resolve_profile(self.profile, joints, notes)
        index = profile.index_map()
        outside = [j for j in joints if j not in index]
        if outside:
            notes.append(f"columns of joints outside profile {profile.name} skipped: {outside[:5]}")
        base_cols = [f"base.{b}" for b in BASE_FIELDS]
        has_base = all(c in self.schema.names for c in base_cols)
        for src_cols in joints.values():
            for src in src_cols.values():
                self._check_numbers(src)
        sensors = {n: src for src, n in zip(self.schema.names, names, strict=True)}
        sensors = {c: sensors[c] for c in SENSOR_CHANNELS if c in sensors}
        for src in sensors.values():
            self._check_numbers(src)
        used = [c for cols in joints.values() for c in cols.values()] + list(sensors.values())
        self._fix_types(used + (base_cols if has_base else []), [])
        fmt = self.formats[0]
        run = ParquetRun(None, profile, iter(()), fmt, f"column:{self.time_col}", notes=notes)
        run.sensor_channels = list(sensors)
        run.pieces = self._wide_pieces(
            joints, index, profile, base_cols if has_base else None, sensors, run.dropped
        )
        return run

    def _wide_pieces(self, joints, index, profile, base_cols, sensors, counts) -> Iterator[Piece]:  # type: ignore[no-untyped-def]
        J = len(profile.joint_names)
        columns = [self.time_col] + [c for cols in joints.values() for c in cols.values()]
        columns += list(sensors.values()) + (base_cols or [])
        try:
            for batch in self.table.batches(
                list(dict.fromkeys(columns)), None, self.rows_per_piece
            ):
                t_ns = self._to_ns(batch.column(self.time_col))
                arr = np.full((batch.num_rows, J, 3), MISSING)
                for joint, cols in joints.items():
                    j = index.get(joint)
                    if j is None:
                        continue
                    for fld, src in cols.items():
                        arr[:, j, FIELDS.index(fld)] = float_column(batch.column(src))
                sens = None
                if sensors:
                    sens = np.column_stack(
                        [float_column(batch.column(c)) for c in sensors.values()]
                    )
                    sens = null_invalid_sensors(sens, list(sensors), counts)
                base = None
                if base_cols is not None:
                    base = np.column_stack(
                        [
                            batch.column(c).cast(pa.float64()).to_numpy(zero_copy_only=False)
                            for c in base_cols
                        ]
                    )
                yield Piece(t_ns, arr, base, twist_in_child=False, sensors=sens)  # world frame
        except (pa.ArrowException, OSError) as err:
            raise CorruptSourceError(
                f"{self.source.path}: cannot read {self.kind} data: {err}"
            ) from err

    # -- long -----------------------------------------------------------------------------------
    def _long(self) -> list[ParquetRun]:
        """The runs of a long file, scanned first (see `parquet_long`), each read lazily."""
        m = self.mapping
        self._missing([m.run, m.joint], "long")
        fields = (m.position, m.velocity, m.effort)
        values = tuple((c, k) for k, c in enumerate(fields) if c in self.schema.names)
        if not values:
            self._missing([m.position], "long")
        for c, _ in values:
            self._check_numbers(c)
        sensors = tuple(c for c in SENSOR_CHANNELS if c in self.schema.names)
        for c in sensors:
            self._check_numbers(c)
        self._fix_types([c for c, _ in values] + list(sensors), [m.run, m.joint])
        cols = LongColumns(m.run, m.joint, self.time_col, values, sensors)
        reader = LongFile(self.table, self.source.path, cols, self._to_ns, self.rows_per_piece)
        scans = reader.scan()
        if not scans:
            raise ParquetSchemaError(f"{self.source.path}: long {self.kind} has no rows")
        out = []
        for scan in scans:
            notes: list[str] = list(self.notes)
            profile = resolve_profile(self.profile, list(scan.joints), notes)
            index = profile.index_map()
            if any(n not in index for n in scan.joints):
                notes.append(f"rows of joints outside profile {profile.name} skipped")
            run = ParquetRun(
                scan.key, profile, iter(()), self.formats[1], f"column:{self.time_col}"
            )
            run.notes = notes
            run.sensor_channels = list(sensors)
            run.pieces = reader.pieces(scan, index, len(profile.joint_names), run.dropped)
            out.append(run)
        return out
