"""Parquet page checksums at ingest: foreign files checked where they carry CRCs, noted where
not; lake files written with CRCs and verified on every read (`core.parquet`)."""

from __future__ import annotations

from pathlib import Path

import pytest
from ingest_inputs import make_recording, write_wide_parquet

from trajcheck.core import parquet
from trajcheck.core.errors import ParquetChecksumError
from trajcheck.ingest import CorruptSourceError, Lake, ingest_paths
from trajcheck.ingest.layout import samples_dir
from trajcheck.ingest.parquet_source import NO_CHECKSUM_NOTE


def _tree_bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_foreign_file_without_checksums_ingests_with_a_note(tmp_path: Path) -> None:
    src = write_wide_parquet(tmp_path / "foreign.parquet", make_recording(300))
    assert not parquet.has_page_checksums(src)
    report = ingest_paths([src], tmp_path / "lake", com=False, strict=True)
    assert report.ok
    row = Lake(tmp_path / "lake").runs().iloc[0]
    assert NO_CHECKSUM_NOTE in row["notes"]
    assert row["n_samples"] == 300


def test_foreign_file_with_checksums_is_verified(tmp_path: Path, flip_data_page) -> None:
    plain = write_wide_parquet(tmp_path / "plain.parquet", make_recording(3000))
    table = parquet.read_table(plain)
    good, bad = tmp_path / "good.parquet", tmp_path / "bad.parquet"
    parquet.write_table(table, good)
    parquet.write_table(table, bad)
    flip_data_page(bad, column=3)  # a joint's position column
    lake = tmp_path / "lake"
    ingest_paths([good], lake, com=False, strict=True)
    assert NO_CHECKSUM_NOTE not in str(Lake(lake).runs().iloc[0]["notes"])
    before = _tree_bytes(lake)
    with pytest.raises(CorruptSourceError) as err:
        ingest_paths([bad], lake, com=False, strict=True)
    assert str(err.value).startswith(f"{bad}: cannot read Parquet data: ")
    assert "CRC checksum verification failed" in str(err.value)
    assert {k: v for k, v in _tree_bytes(lake).items() if ".locks" not in k} == {
        k: v for k, v in before.items() if ".locks" not in k
    }


def test_lake_files_carry_checksums_and_damage_is_named(tmp_path: Path, flip_data_page) -> None:
    src = write_wide_parquet(tmp_path / "run.parquet", make_recording(3000))
    lake = Lake(tmp_path / "lake")
    ingest_paths([src], lake, com=False, strict=True)
    run_id = lake.run_ids()[0]
    part = sorted(samples_dir(lake.path, run_id).glob("part-*.parquet"))[0]
    assert parquet.has_page_checksums(part)
    assert parquet.has_page_checksums(next((lake.path / "runs").glob("*.parquet")))
    flip_data_page(part, column=2)
    with pytest.raises(ParquetChecksumError) as err:
        lake.read_run(run_id)
    assert str(err.value).startswith(f"{part}: Parquet page checksum mismatch")


def test_foreign_long_file_without_checksums_notes_each_run(tmp_path: Path) -> None:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    n = 100
    t = np.tile(np.arange(n) * 0.01, 2)
    table = pa.table(
        {
            "run": np.repeat(["a", "b"], n),
            "t": t,
            "joint": np.full(2 * n, "l_leg_kny"),
            "position": np.sin(t),
            "velocity": np.cos(t),
            "effort": 0.1 * t,
        }
    )
    src = tmp_path / "long.parquet"
    pq.write_table(table, src)
    ingest_paths([src], tmp_path / "lake", com=False, strict=True)
    runs = Lake(tmp_path / "lake").runs()
    assert len(runs) == 2
    assert all(NO_CHECKSUM_NOTE in notes for notes in runs["notes"])
