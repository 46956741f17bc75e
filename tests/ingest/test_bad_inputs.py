"""Bad files: one clear line naming the file, the good files still ingest, nothing half-done."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from ingest_inputs import FORMATS, TS2, js_raw, make_recording, write_bag, write_wide_parquet
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.ingest import (
    CorruptSourceError,
    Lake,
    MissingSourceError,
    NoJointStateError,
    ParquetSchemaError,
    SourceError,
    UnsupportedSourceError,
    ingest_paths,
)

J = len(JOINT_NAMES)


def _one_error(path: Path, lake: Path, *, recover: bool = True) -> str:
    report = ingest_paths([path], lake, com=False, recover=recover)
    assert not report.ok
    assert len(report.failed) == 1
    msg = report.failed[0].error
    assert msg is not None
    assert "\n" not in msg
    assert str(path) in msg
    assert Lake(lake).runs().empty
    return msg


def _storage(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))


@pytest.mark.parametrize("suffix", [".bag", ".db3", ".mcap", ".parquet"])
def test_empty_file(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(CorruptSourceError, match=r"empty"):
        ingest_paths([path], tmp_path / "lake", strict=True)
    _one_error(path, tmp_path / "lake")


@pytest.mark.parametrize("suffix", [".bag", ".db3", ".mcap", ".parquet"])
def test_random_bytes(tmp_path: Path, suffix: str, rng: np.random.Generator) -> None:
    path = tmp_path / f"noise{suffix}"
    path.write_bytes(rng.bytes(5000))
    with pytest.raises(CorruptSourceError, match=r"noise"):
        ingest_paths([path], tmp_path / "lake", strict=True)


def test_truncated_ros1_bag(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(100))
    data = bag.read_bytes()
    bag.write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptSourceError, match=r"run\.bag: cannot open the bag"):
        ingest_paths([bag], tmp_path / "lake", strict=True, recover=False)


def test_unindexed_ros1_bag_from_a_killed_writer(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros1", make_recording(50))
    data = bytearray(bag.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = bytes(8)  # what the writer leaves until close() patches it
    bag.write_bytes(bytes(data))
    with pytest.raises(CorruptSourceError, match=r"not indexed"):
        ingest_paths([bag], tmp_path / "lake", strict=True, recover=False)


@pytest.mark.parametrize("fmt", ["ros2-sqlite3", "ros2-mcap"])
def test_truncated_ros2_storage(tmp_path: Path, fmt: str) -> None:
    bag = write_bag(tmp_path / "run", fmt, make_recording(200))
    store = _storage(bag)
    data = store.read_bytes()
    store.write_bytes(data[: len(data) // 3])
    msg = _one_error(bag, tmp_path / "lake", recover=False)  # an MCAP file is recovered else
    assert "cannot" in msg


@pytest.mark.parametrize("fmt", FORMATS)
def test_bit_flips_fail_cleanly_or_leave_only_valid_values(tmp_path: Path, fmt: str) -> None:
    rng = np.random.default_rng(3)
    for trial in range(4):
        bag = write_bag(tmp_path / f"run{trial}", fmt, make_recording(120, seed=trial))
        store = bag if fmt == "ros1" else _storage(bag)
        data = bytearray(store.read_bytes())
        lo = len(data) // 10
        for i in rng.integers(lo, len(data), 40):
            data[i] ^= 1 << int(rng.integers(8))
        store.write_bytes(bytes(data))
        lake = tmp_path / f"lake{trial}"
        report = ingest_paths([bag], lake, com=False)
        if report.failed:
            msg = report.failed[0].error
            assert msg is not None
            assert "\n" not in msg
            assert str(bag) in msg
            assert Lake(lake).runs().empty
            continue
        row = Lake(lake).runs().iloc[0]
        assert row["n_samples"] <= 120
        df = Lake(lake).read_run(row["run_id"])
        values = df.drop(columns=["run_id", "t_ns", "t"]).to_numpy(dtype=float)
        assert np.all(np.isfinite(values) | np.isnan(values))
        assert np.nanmax(np.abs(values)) < 1e7
        assert df["t_ns"].is_monotonic_increasing


def test_ros2_folder_without_metadata_falls_back_to_the_storage_file(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run", "ros2-sqlite3", make_recording(30))
    (bag / "metadata.yaml").unlink()
    report = ingest_paths([bag], tmp_path / "lake", com=False)
    assert report.ok
    assert report.added[0].n_samples == 30
    assert "without metadata.yaml" in Lake(tmp_path / "lake").runs().iloc[0]["notes"]


def test_no_joint_state_topic(tmp_path: Path) -> None:
    path = tmp_path / "odom_only"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TS2)
        w.write(
            c,
            1,
            bytes(
                TS2.serialize_cdr(
                    TS2.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"
                )
            ),
        )
    with pytest.raises(
        NoJointStateError, match=r"no sensor_msgs/JointState topic; topics: /chatter"
    ):
        ingest_paths([path], tmp_path / "lake", strict=True)


def test_unknown_message_type_without_definitions_is_ignored(tmp_path: Path) -> None:
    rec = make_recording(20, base=False)
    path = tmp_path / "run"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        js = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=TS2)
        odd = w.add_connection(
            "/vendor/blob", "acme_msgs/msg/Blob", msgdef="", rihs01="RIHS01_" + "0" * 64
        )
        for i, stamp in enumerate(rec.t_ns):
            w.write(
                js,
                int(stamp) + 10,
                js_raw("ros2-sqlite3", int(stamp), JOINT_NAMES, rec.pos[i], rec.vel[i], rec.eff[i]),
            )
            w.write(odd, int(stamp) + 11, b"\x00\x01\x00\x00\xde\xad")
    report = ingest_paths([path], tmp_path / "lake", com=False)
    assert report.ok
    assert report.added[0].n_samples == 20


def _raw_bag(tmp_path: Path, fmt: str, raws: list[tuple[int, bytes]]) -> Path:
    return write_bag(tmp_path / "run", fmt, make_recording(1, base=False), raws=raws)


@pytest.mark.parametrize("fmt", FORMATS)
def test_name_position_length_mismatch_drops_that_message(tmp_path: Path, fmt: str) -> None:
    z = np.zeros(J)
    raws = [(10 + i, js_raw(fmt, 1_000_000 * (i + 1), JOINT_NAMES, z + i, z, z)) for i in range(5)]
    raws[2] = (12, js_raw(fmt, 3_000_000, JOINT_NAMES, np.zeros(J - 1), z, z))
    ingest_paths([_raw_bag(tmp_path, fmt, raws)], tmp_path / "lake", com=False)
    row = Lake(tmp_path / "lake").runs().iloc[0]
    assert row["n_samples"] == 4
    assert row["n_dropped"] == 1
    assert json.loads(row["dropped_reasons"]) == {"length_mismatch": 1}


@pytest.mark.parametrize("fmt", FORMATS)
def test_nan_inf_become_null_and_are_counted(tmp_path: Path, fmt: str) -> None:
    z = np.zeros(J)
    bad = z.copy()
    bad[[0, 3]] = [np.nan, np.inf]
    raws = [
        (10 + i, js_raw(fmt, 1_000_000 * (i + 1), JOINT_NAMES, bad if i == 1 else z, z, z))
        for i in range(3)
    ]
    ingest_paths([_raw_bag(tmp_path, fmt, raws)], tmp_path / "lake", com=False)
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert row["n_nulled"] == 2
    assert row["n_samples"] == 3
    df = lake.read_run(row["run_id"])
    assert df[f"{JOINT_NAMES[0]}.position"].isna().tolist() == [False, True, False]
    assert df[f"{JOINT_NAMES[3]}.position"].isna().tolist() == [False, True, False]
    assert df[f"{JOINT_NAMES[1]}.position"].notna().all()


@pytest.mark.parametrize("fmt", FORMATS)
def test_non_monotonic_and_duplicate_stamps(tmp_path: Path, fmt: str) -> None:
    z = np.zeros(J)
    stamps = [5, 1, 3, 3, 2, 4, 4]  # ms; the second 3 is an exact copy, the second 4 is not
    vals = [5, 1, 3, 3, 2, 4, 40]
    raws = [
        (100 + i, js_raw(fmt, s * 1_000_000, JOINT_NAMES, z + v, z, z))
        for i, (s, v) in enumerate(zip(stamps, vals, strict=True))
    ]
    ingest_paths([_raw_bag(tmp_path, fmt, raws)], tmp_path / "lake", com=False)
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert json.loads(row["dropped_reasons"]) == {"duplicates_dropped": 1}
    df = lake.read_run(row["run_id"])
    assert df["t_ns"].tolist() == [s * 1_000_000 for s in (1, 2, 3, 4, 4, 5)]
    assert df[f"{JOINT_NAMES[0]}.position"].tolist() == [1, 2, 3, 4, 40, 5]


@pytest.mark.parametrize("fmt", FORMATS)
def test_zero_stamps_fall_back_to_log_time(tmp_path: Path, fmt: str) -> None:
    z = np.zeros(J)
    raws = [
        (1_000 * (i + 1), js_raw(fmt, 0 if i < 2 else 7_000 * (i + 1), JOINT_NAMES, z, z, z))
        for i in range(4)
    ]
    ingest_paths([_raw_bag(tmp_path, fmt, raws)], tmp_path / "lake", com=False)
    lake = Lake(tmp_path / "lake")
    row = lake.runs().iloc[0]
    assert row["timestamp_source"] == "mixed"
    assert "'log_time': 2" in row["notes"]
    assert lake.read_run(row["run_id"])["t_ns"].tolist() == [1_000, 2_000, 21_000, 28_000]
    raws = [(1_000 * (i + 1), js_raw(fmt, 0, JOINT_NAMES, z, z, z)) for i in range(3)]
    shutil.rmtree(tmp_path / "run" if fmt != "ros1" else tmp_path / "lake")
    if fmt == "ros1":
        (tmp_path / "run.bag").unlink()
    else:
        shutil.rmtree(tmp_path / "lake")
    ingest_paths([_raw_bag(tmp_path, fmt, raws)], tmp_path / "lake", com=False)
    assert Lake(tmp_path / "lake").runs().iloc[0]["timestamp_source"] == "log_time"


def test_stamp_with_a_flipped_high_bit_is_dropped(tmp_path: Path) -> None:
    z = np.zeros(J)
    raws = [
        (5_000_000 + 1_000_000 * i, js_raw("ros1", 1_000_000 * i + 1, JOINT_NAMES, z, z, z))
        for i in range(6)
    ]
    raws[3] = (raws[3][0], js_raw("ros1", 1_000_000 * 3 + 1 + (1 << 40), JOINT_NAMES, z, z, z))
    ingest_paths([_raw_bag(tmp_path, "ros1", raws)], tmp_path / "lake", com=False)
    row = Lake(tmp_path / "lake").runs().iloc[0]
    assert row["n_samples"] == 5
    assert json.loads(row["dropped_reasons"]) == {"stamp_inconsistent_with_log_time": 1}


def test_parquet_with_the_wrong_schema(tmp_path: Path) -> None:
    path = tmp_path / "bad.parquet"
    pd.DataFrame({"time": [0.0, 0.1], "foo": [1.0, 2.0]}).to_parquet(path)
    with pytest.raises(
        ParquetSchemaError, match=r"bad\.parquet: wide Parquet needs columns \['t'\]"
    ):
        ingest_paths([path], tmp_path / "lake", strict=True)
    from trajcheck.ingest import ParquetMapping

    with pytest.raises(
        ParquetSchemaError, match=r"no `<joint>\.position\|velocity\|effort` column"
    ):
        ingest_paths([path], tmp_path / "lake", strict=True, mapping=ParquetMapping(time="time"))
    pd.DataFrame({"t": ["a", "b"], "x.position": [1.0, 2.0]}).to_parquet(path)
    with pytest.raises(
        ParquetSchemaError, match=r"time column 't' has type (large_)?string, not numbers"
    ):
        ingest_paths([path], tmp_path / "lake", strict=True)
    pd.DataFrame({"t": [0.0, 1.0], "x.position": ["u", "v"]}).to_parquet(path)
    with pytest.raises(ParquetSchemaError, match=r"column 'x.position' has type (large_)?string"):
        ingest_paths([path], tmp_path / "lake", strict=True)
    pd.DataFrame({"t": [0.0, None], "x.position": [1.0, 2.0]}).to_parquet(path)
    with pytest.raises(ParquetSchemaError, match=r"time column 't' has 1 nulls"):
        ingest_paths([path], tmp_path / "lake", strict=True)
    pd.DataFrame({"run": ["a"], "t": [0.0], "joint": ["x"]}).to_parquet(path)
    with pytest.raises(ParquetSchemaError, match=r"long Parquet needs columns \['position'\]"):
        ingest_paths([path], tmp_path / "lake", strict=True)
    pd.DataFrame(
        {"run": ["a", None], "t": [0.0, 1.0], "joint": ["x", "x"], "position": [1.0, 2.0]}
    ).to_parquet(path)
    with pytest.raises(ParquetSchemaError, match=r"null 'run' or 'joint' values"):
        ingest_paths([path], tmp_path / "lake", strict=True)


def test_good_files_still_ingest_and_strict_stops_at_the_first(tmp_path: Path) -> None:
    good = [write_bag(tmp_path / f"good{i}", "ros1", make_recording(10, seed=i)) for i in range(2)]
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"#ROSBAG V2.0\nnot a bag")
    report = ingest_paths([good[0], bad, good[1]], tmp_path / "lake", com=False)
    assert [r.status for r in report.results] == ["added", "failed", "added"]
    assert len(Lake(tmp_path / "lake").runs()) == 2
    with pytest.raises(SourceError, match=r"bad\.bag"):
        ingest_paths([bad, good[0]], tmp_path / "lake2", strict=True)
    assert Lake(tmp_path / "lake2").runs().empty


def test_paths_that_name_nothing_ingestible(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "empty_dir").mkdir()
    report = ingest_paths(
        [
            tmp_path / "missing.bag",
            tmp_path / "notes.txt",
            tmp_path / "empty_dir",
            str(tmp_path / "*.mcap"),
        ],
        tmp_path / "lake",
    )
    errors = [r.error for r in report.failed]
    assert errors == [
        f"{tmp_path / 'missing.bag'}: no such file or folder",
        f"{tmp_path / 'notes.txt'}: unknown file type '.txt'; "
        "expected .bag, .db3, .mcap, .parquet or .csv",
        f"{tmp_path / 'empty_dir'}: no bag, Parquet or CSV file in this folder",
        f"{tmp_path / '*.mcap'}: the pattern matches no file",
    ]
    with pytest.raises(UnsupportedSourceError, match=r"unknown file type '\.txt'"):
        ingest_paths([tmp_path / "notes.txt"], tmp_path / "lake", strict=True)
    with pytest.raises(MissingSourceError, match=r"missing\.bag: no such file or folder"):
        ingest_paths([tmp_path / "missing.bag"], tmp_path / "lake", strict=True)


def test_no_valid_sample_at_all(tmp_path: Path) -> None:
    z = np.zeros(J)
    raws = [(10, js_raw("ros1", 1_000, JOINT_NAMES, np.zeros(3), z, z))]
    with pytest.raises(
        NoJointStateError, match=r"has no valid JointState message.*length_mismatch"
    ):
        ingest_paths([_raw_bag(tmp_path, "ros1", raws)], tmp_path / "lake", strict=True)
    with pytest.raises(SourceError, match=r"no valid sample to ingest"):
        ingest_paths(
            [_raw_bag(tmp_path / "x", "ros1", raws) if (tmp_path / "x").mkdir() is None else None],
            tmp_path / "lake",
            strict=True,
            robot="atlas_like",
        )


def test_wide_parquet_that_is_not_parquet(tmp_path: Path) -> None:
    path = write_wide_parquet(tmp_path / "run.parquet", make_recording(5))
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CorruptSourceError, match=r"run\.parquet: not a readable Parquet file"):
        ingest_paths([path], tmp_path / "lake", strict=True)


def test_parquet_time_that_is_not_finite_and_bad_mapping_options(tmp_path: Path) -> None:
    from trajcheck.ingest import MappingError, ParquetMapping

    path = tmp_path / "inf.parquet"
    pd.DataFrame({"t": [0.0, np.inf], "x.position": [1.0, 2.0]}).to_parquet(path)
    with pytest.raises(ParquetSchemaError, match=r"inf\.parquet: time column 't' has non-finite"):
        ingest_paths([path], tmp_path / "lake", strict=True)
    with pytest.raises(MappingError, match=r"Parquet layout must be auto, wide or long"):
        ParquetMapping(layout="tall")
    with pytest.raises(MappingError, match=r"Parquet time unit must be auto, s, ms, us or ns"):
        ParquetMapping(time_unit="h")


def test_damaged_parquet_data_pages(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = tmp_path / "pages.parquet"
    table = pa.table({"t": np.arange(2000) * 0.001, "x.position": np.arange(2000.0)})
    pq.write_table(table, path, compression="zstd", use_dictionary=False)
    data = bytearray(path.read_bytes())
    data[8:600] = bytes(592)  # the first data pages; the footer stays readable
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptSourceError, match=r"pages\.parquet: cannot read Parquet data"):
        ingest_paths([path], tmp_path / "lake", strict=True)


def test_a_source_that_cannot_be_read(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from trajcheck.ingest.sources import Source

    bag = write_bag(tmp_path / "run", "ros1", make_recording(5))

    def gone(self: Source) -> str:
        raise FileNotFoundError(2, "No such file or directory")

    monkeypatch.setattr(Source, "sha256", gone)
    with pytest.raises(SourceError, match=r"run\.bag: cannot read: No such file or directory"):
        ingest_paths([bag], tmp_path / "lake", strict=True)


def test_classify_rejects_a_folder_that_is_not_a_bag(tmp_path: Path) -> None:
    from trajcheck.ingest.sources import classify

    with pytest.raises(UnsupportedSourceError, match=r"a folder without metadata\.yaml is not a"):
        classify(tmp_path)


@pytest.mark.parametrize(
    ("fmt", "expected"),
    [
        ("ros1", r"cannot read message \d+"),
        ("ros2-mcap", r"read \d+ of the 3000 messages the bag's index lists; the file is damaged"),
        ("ros2-sqlite3", r"database disk image is malformed"),
    ],
)
def test_damage_found_while_reading_messages(tmp_path: Path, fmt: str, expected: str) -> None:
    bag = write_bag(tmp_path / "run", fmt, make_recording(3000, base=False))
    store = bag if fmt == "ros1" else _storage(bag)
    data = bytearray(store.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 4000] = bytes(4000)
    store.write_bytes(bytes(data))
    with pytest.raises(CorruptSourceError, match=expected):
        ingest_paths([bag], tmp_path / "lake", strict=True)
    _one_error(bag, tmp_path / "lake")


def test_every_publisher_on_the_joint_topic_is_read(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer as Writer1

    z = np.zeros(J)
    path = tmp_path / "two_publishers.bag"
    with Writer1(path) as w:
        from ingest_inputs import TS1

        a = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=TS1,
                             callerid="/driver_a")  # fmt: skip
        b = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=TS1,
                             callerid="/driver_b")  # fmt: skip
        for i in range(6):
            raw = js_raw("ros1", 1_000_000 * (i + 1), JOINT_NAMES, z + i, z, z)
            w.write(a if i % 2 else b, 1_000_000 * (i + 1) + 10, raw)
    report = ingest_paths([path], tmp_path / "lake", com=False)
    assert report.added[0].n_samples == 6


def test_a_reader_without_a_profile_fails_its_file_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A reader that yields samples before it knows the robot is a defect: a clear error
    naming the file, nothing committed."""
    from trajcheck.ingest import NoProfileError
    from trajcheck.ingest import bag as bag_mod

    bag = write_bag(tmp_path / "run", "ros1", make_recording(10))
    real = bag_mod.BagRun.pieces

    def pieces(self: bag_mod.BagRun):  # type: ignore[no-untyped-def]
        for piece in real(self):
            self.profile = None
            yield piece

    monkeypatch.setattr(bag_mod.BagRun, "pieces", pieces)
    with pytest.raises(NoProfileError, match=r"before it knew the robot profile"):
        ingest_paths([bag], tmp_path / "lake", com=False, strict=True)
    msg = _one_error(bag, tmp_path / "lake")
    assert "robot profile" in msg
