"""Read CSV inputs, wide or long, streamed block by block: the Parquet readers' layouts, column
mapping and cleaning rules over pyarrow's streaming CSV reader.

A CSV file has no schema: the types are inferred from its first block, then fixed (the time
column as inferred, value columns float64, run and joint columns text), so every later block
is read the same way or the file fails with the value that does not fit. A row with the wrong
number of fields is dropped and counted (`csv_malformed_row_dropped`). The time unit is the one
given (`--time-unit`), else read from the column's name (`t_ms`, `stamp_ns`, ...), else from its
median interval (the unit that puts it between 0.1 ms and 100 ms, i.e. 10 Hz to 10 kHz); the
run's notes say which.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
from pyarrow import csv

from trajcheck.ingest.errors import CorruptSourceError, ParquetSchemaError
from trajcheck.ingest.parquet_source import ParquetRun, ParquetSource
from trajcheck.ingest.timecol import SCALE_NS

CSV_WIDE = "csv-wide"
CSV_LONG = "csv-long"
#: Bytes per block read: bounds memory whatever the file's size.
BLOCK_BYTES = 1 << 20
#: Median sample interval (s) a detected time unit must give: 10 Hz to 10 kHz.
INTERVAL_RANGE_S = (1e-4, 0.1)
_UNIT_IN_NAME = re.compile(r"(?:^|[_.\- ])(ns|us|ms|s)\Z")


class CsvTable:
    """A CSV file read in blocks with fixed column types (see the module docstring)."""

    def __init__(self, path: Path, counts: Counter[str]) -> None:
        self.path = path
        self.counts = counts  # csv_malformed_row_dropped of the latest full pass
        self.types: dict[str, pa.DataType] = {}
        try:
            reader = self._open(None)
            self.schema = reader.schema
            first = next(iter(reader), None)
        except (pa.ArrowException, OSError, UnicodeDecodeError) as err:
            raise self._fail(err) from err
        self.first = first if first is not None else pa.RecordBatch.from_pylist([], self.schema)

    def _fail(self, err: BaseException) -> CorruptSourceError:
        detail = " ".join(str(err).split()) or type(err).__name__
        return CorruptSourceError(f"{self.path}: cannot read CSV data: {detail}")

    def _open(self, columns: list[str] | None) -> csv.CSVStreamingReader:
        def skip(row) -> str:  # type: ignore[no-untyped-def]
            self._skipped += 1
            return "skip"

        self._skipped = 0
        convert = csv.ConvertOptions(
            column_types={c: t for c, t in self.types.items() if columns is None or c in columns},
            include_columns=columns or [],
        )
        return csv.open_csv(
            self.path,
            read_options=csv.ReadOptions(block_size=BLOCK_BYTES),
            parse_options=csv.ParseOptions(invalid_row_handler=skip),
            convert_options=convert,
        )

    def batches(
        self, columns: list[str] | None, groups: list[int] | None, size: int
    ) -> Iterator[pa.RecordBatch]:
        """Batches of `columns` (all when None), block by block; `groups` and `size` (row
        groups, rows per batch: Parquet's) do not apply to a CSV file."""
        try:
            reader = self._open(columns)
            yield from reader
        except (pa.ArrowException, OSError, UnicodeDecodeError) as err:
            raise self._fail(err) from err
        self.counts["csv_malformed_row_dropped"] = self._skipped

    def groups_with(self, column: str, key: str) -> list[int] | None:
        """Row groups that may hold run `key`: a CSV file has none to skip (None: all)."""
        return None


class CsvSource(ParquetSource):
    """A CSV input file: its runs, in the wide or long layout (as `ParquetSource`)."""

    formats = (CSV_WIDE, CSV_LONG)
    kind = "CSV"
    time_candidates = ("t_ns", "t", "time", "timestamp", "stamp")

    def _open_file(self, path: Path) -> None:
        self.counts: Counter[str] = Counter()
        self.table = CsvTable(path, self.counts)
        self.schema = self.table.schema
        self.notes = []
        self.truth = None
        if not self.table.first.num_rows:
            raise ParquetSchemaError(f"{path}: the CSV file has no data rows")

    def _fix_types(self, value_columns: list[str], text_columns: list[str]) -> None:
        """Read value columns as float64, text columns as text, the time as first inferred."""
        types: dict[str, pa.DataType] = {c: pa.float64() for c in value_columns}
        types |= {c: pa.string() for c in text_columns}
        types[self.time_col] = self.schema.field(self.time_col).type
        self.table.types = types
        self.time_unit, self.unit_note = self._unit()

    def _unit(self) -> tuple[str, str]:
        """The time unit (given, from the column's name or its interval) and a note saying so."""
        given = self.mapping.time_unit
        typ = self.schema.field(self.time_col).type
        name = self.time_col
        if given != "auto" or pa.types.is_timestamp(typ):
            how = "given" if given != "auto" else "a timestamp column"
            return given, f"time column {name!r}: {how}"
        m = _UNIT_IN_NAME.search(name.lower())
        if m is not None or name.lower() in SCALE_NS:
            unit = m[1] if m is not None else name.lower()
            return unit, f"time column {name!r} in {unit} (from its name)"
        v = self.table.first.column(name).to_numpy(zero_copy_only=False).astype(np.float64)
        steps = np.diff(np.unique(v[np.isfinite(v)]))
        if steps.size:
            med = float(np.median(steps))
            for unit, scale in SCALE_NS.items():
                if INTERVAL_RANGE_S[0] <= med * scale * 1e-9 < INTERVAL_RANGE_S[1]:
                    return (
                        unit,
                        f"time column {name!r} in {unit} "
                        f"(from its median interval, {med:.4g} {unit})",
                    )
        raise ParquetSchemaError(
            f"{self.source.path}: cannot tell the unit of time column {name!r} (median interval "
            f"{float(np.median(steps)) if steps.size else float('nan'):g}); give --time-unit"
        )

    def runs(self) -> list[ParquetRun]:
        """The file's runs, with the time unit noted and the malformed rows counted: in the
        wide layout in the run, in the long layout (the rows belong to no known run) in the
        first run, the others noting it."""
        runs = super().runs()
        for run in runs:
            run.notes.append(self.unit_note)
        if self.layout == "wide":
            self.table.counts = runs[0].dropped  # filled as its pieces are read
        elif n := self.counts["csv_malformed_row_dropped"]:  # counted by the scan
            runs[0].dropped["csv_malformed_row_dropped"] += n
            for run in runs[1:]:
                run.notes.append(f"{n} malformed CSV rows of the file counted in run {runs[0].key}")
        return runs
