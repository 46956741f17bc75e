"""THE Parquet options: every file trajcheck writes carries page checksums, every read checks them.

Parquet pages may carry a CRC-32 of their bytes (the optional `crc` field of the page header).
trajcheck writes it on every page (`WRITE_OPTIONS`: pyarrow's `write_page_checksum`) and reads
with verification on (`READ_OPTIONS`: pyarrow's `page_checksum_verification`), so bytes damaged
after writing (a bad disk, a bad copy) are an error naming the file, not plausible wrong values.
Pages without a CRC (files other tools wrote) read as before; `has_page_checksums` tells them
apart, so ingest can say in a run's notes that its source could not be checked.

`write_table` and `read_table` are pyarrow's functions with these options; `ParquetFile` opens
one file for streaming with verification on. Errors name the damaged file, even where a folder
of files was read: `ParquetChecksumError` for a page failing its CRC, `ParquetReadError` (its
base, a `CoreError` and an `OSError`) for any other damage (a page header, the footer).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from trajcheck.core.errors import ParquetChecksumError, ParquetReadError

__all__ = [
    "READ_OPTIONS",
    "WRITE_OPTIONS",
    "ParquetFile",
    "damaged",
    "has_page_checksums",
    "is_checksum_error",
    "read_table",
    "write_table",
]

#: Keyword arguments of `pyarrow.parquet.write_table` / `ParquetWriter` for every file written.
WRITE_OPTIONS: Mapping[str, Any] = MappingProxyType({"write_page_checksum": True})

#: Keyword arguments of `pyarrow.parquet.read_table` / `ParquetFile` / `pandas.read_parquet`.
READ_OPTIONS: Mapping[str, Any] = MappingProxyType({"page_checksum_verification": True})

_CRC_MESSAGE = "CRC checksum verification failed"


def write_table(table: pa.Table, where: str | Path, **options: Any) -> None:
    """`pyarrow.parquet.write_table(table, where, **options)` with page checksums written."""
    pq.write_table(table, where, **WRITE_OPTIONS, **options)


def is_checksum_error(err: BaseException) -> bool:
    """Whether pyarrow's `err` says a page's bytes do not match its CRC."""
    return _CRC_MESSAGE in str(err)


def damaged(path: Path) -> ParquetChecksumError:
    """The error for the Parquet file `path` whose page checksums do not match its bytes."""
    return ParquetChecksumError(
        f"{path}: Parquet page checksum mismatch, the file was damaged after it was written "
        "(restore it from a copy or write it again)"
    )


def _culprit(source: Path) -> Path:
    """The first file under `source` (a file or a folder of .parquet files) that fails to read."""
    if source.is_file():
        return source
    for path in sorted(source.rglob("*.parquet")):
        try:
            pq.read_table(path, **READ_OPTIONS)
        except (OSError, pa.ArrowException):
            return path
    return source


def read_table(source: str | Path, **options: Any) -> pa.Table:
    """`pyarrow.parquet.read_table(source, **options)` with every page's CRC checked.

    source: a file or a (Hive-partitioned) folder. Raises ParquetChecksumError (a CRC
    mismatch) or ParquetReadError (other damage) naming the file, found by reading the
    folder's files one by one, only after a failure. A missing `source` is FileNotFoundError.
    """
    try:
        return pq.read_table(source, **READ_OPTIONS, **options)
    except FileNotFoundError:
        raise
    except (OSError, pa.ArrowException) as err:
        path = _culprit(Path(source))
        if is_checksum_error(err):
            raise damaged(path) from err
        raise ParquetReadError(f"{path}: not a readable Parquet file ({err})") from err


class ParquetFile(pq.ParquetFile):
    """`pyarrow.parquet.ParquetFile` with page checksums verified on every read.

    A page failing its CRC raises pyarrow's OSError (see `is_checksum_error`); the caller names
    the file (`damaged(path)`).
    """

    def __init__(self, source: str | Path, **options: Any) -> None:
        super().__init__(source, **READ_OPTIONS, **options)


def _has_crc(header: bytes) -> bool:
    """Whether a Thrift compact-encoded Parquet PageHeader holds field 4, `crc`.

    Fields 1-3 (type, uncompressed and compressed size) are i32 varints; fields come in id order.
    """
    pos, field_id = 0, 0
    while pos < len(header):
        byte = header[pos]
        pos += 1
        delta, kind = byte >> 4, byte & 0x0F
        if byte == 0 or delta == 0 or kind not in (4, 5, 6):  # stop, long form, not an int
            return False
        field_id += delta
        if field_id >= 4:
            return field_id == 4
        while pos < len(header) and header[pos] & 0x80:  # skip the varint
            pos += 1
        pos += 1
    return False


def has_page_checksums(path: str | Path) -> bool:
    """Whether every column chunk's first page in the Parquet file `path` carries a CRC.

    Reads the footer and the first bytes of each chunk's first page header; a file without
    pages counts as checked (there is nothing to verify).
    """
    meta = pq.read_metadata(path)
    with Path(path).open("rb") as fh:
        for i in range(meta.num_row_groups):
            group = meta.row_group(i)
            for j in range(group.num_columns):
                col = group.column(j)
                start = col.dictionary_page_offset if col.has_dictionary_page else None
                fh.seek(start if start is not None else col.data_page_offset)
                if not _has_crc(fh.read(32)):
                    return False
    return True
