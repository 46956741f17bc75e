"""core.parquet: page checksums written, verified on read, damage named by file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from trajcheck.core import parquet
from trajcheck.core.errors import CoreError, ParquetChecksumError, ParquetReadError


def _table(n: int = 20_000) -> pa.Table:
    rng = np.random.default_rng(0)
    return pa.table({"t": np.arange(n, dtype=np.float64), "x": rng.normal(size=n)})


def test_written_files_carry_checksums_and_foreign_ones_are_told_apart(tmp_path: Path) -> None:
    ours, theirs = tmp_path / "ours.parquet", tmp_path / "theirs.parquet"
    parquet.write_table(_table(), ours, compression="zstd", row_group_size=5000)
    pq.write_table(_table(), theirs)
    assert parquet.has_page_checksums(ours)
    assert not parquet.has_page_checksums(theirs)
    # A file without checksums still reads with verification on.
    assert parquet.read_table(theirs).equals(_table())
    assert parquet.ParquetFile(theirs).read().equals(_table())


def test_flipped_bytes_in_a_data_page_name_the_file(tmp_path: Path, flip_data_page) -> None:
    folder = tmp_path / "samples" / "run_id=a"
    folder.mkdir(parents=True)
    good, bad = folder / "part-0.parquet", folder / "part-1.parquet"
    parquet.write_table(_table(), good)
    parquet.write_table(_table(), bad)
    flip_data_page(bad)
    assert pq.read_table(bad).num_rows == 20_000  # without the check: plausible wrong values
    message = (
        f"{bad}: Parquet page checksum mismatch, the file was damaged after it was written "
        "(restore it from a copy or write it again)"
    )
    for source in (bad, tmp_path / "samples"):
        with pytest.raises(ParquetChecksumError) as err:
            parquet.read_table(source)
        assert str(err.value) == message
        assert isinstance(err.value, CoreError)
        assert isinstance(err.value, OSError)
    with pytest.raises(OSError, match="CRC checksum verification failed") as raw_err:
        parquet.ParquetFile(bad).read()
    assert parquet.is_checksum_error(raw_err.value)
    assert str(parquet.damaged(bad)) == message


def test_same_table_same_bytes(tmp_path: Path) -> None:
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    parquet.write_table(_table(), a)
    parquet.write_table(_table(), b)
    assert a.read_bytes() == b.read_bytes()


def test_other_damage_is_a_read_error_naming_the_file(tmp_path: Path) -> None:
    folder = tmp_path / "samples"
    folder.mkdir()
    parquet.write_table(_table(), folder / "a.parquet")
    bad = folder / "b.parquet"
    parquet.write_table(_table(), bad)
    raw = bytearray(bad.read_bytes())
    start = pq.read_metadata(bad).row_group(0).column(1).data_page_offset
    raw[start : start + 4] = b"\xff\xff\xff\xff"  # a page header: the CRC does not cover it
    bad.write_bytes(raw)
    for source in (bad, folder):
        with pytest.raises(ParquetReadError, match=f"^{bad}: not a readable Parquet file"):
            parquet.read_table(source)
    with pytest.raises(FileNotFoundError):
        parquet.read_table(tmp_path / "none.parquet")
