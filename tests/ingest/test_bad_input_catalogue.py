"""A catalogue of bad inputs (issue 11): each one through `trajcheck ingest` into a lake that
already holds a run. Each must give exit status 1, an `Error: <file>: ...` line naming the file
and the problem, no traceback, and leave every byte under the lake as it was.

Kinds: ROS1 bags, ROS2 bag folders (.db3 and .mcap), bare ROS2 storage files, Parquet in the
wide and the long layout, and paths (links, pipes, folders); CSV in test_csv_inputs.py.
Cut-off bags are recovered by default (test_cut_off_bags.py): here with `--no-recover`.
`CASES` lists them; `test_the_catalogue_has_at_least_40_kinds` counts them.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from ingest_inputs import (
    TS1,
    TS2,
    js_raw,
    lake_digest,
    make_recording,
    serialize,
    write_bag,
    write_long_parquet,
    write_wide_parquet,
)
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from typer.testing import CliRunner

from trajcheck.core.robot import JOINT_NAMES

J = len(JOINT_NAMES)


@dataclass
class Case:
    """A bad input: `path` goes on the command line, `named` must open the error line."""

    path: Path
    expect: str  # a piece of the error line, after the name
    named: Path | None = None  # default: path
    args: list[str] = field(default_factory=list)


Build = Callable[[Path], Case]
CASES: dict[str, tuple[str, Build]] = {}  # id -> (input kind, builder)


def case(kind: str) -> Callable[[Build], Build]:
    def register(fn: Build) -> Build:
        CASES[fn.__name__] = (kind, fn)
        return fn

    return register


def _storage(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))


def _zero_middle(path: Path, n: int = 4000) -> None:
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + n] = bytes(n)
    path.write_bytes(bytes(data))


def _truncate(path: Path, keep: float) -> None:
    path.write_bytes(path.read_bytes()[: int(path.stat().st_size * keep)])


def _rand(path: Path, n: int = 5000) -> Path:
    path.write_bytes(np.random.default_rng(11).bytes(n))
    return path


# -- ROS1 ----------------------------------------------------------------------------------------
@case("ros1")
def ros1_empty(tmp: Path) -> Case:
    (tmp / "e.bag").write_bytes(b"")
    return Case(tmp / "e.bag", "cannot open the bag: File")


@case("ros1")
def ros1_random_bytes(tmp: Path) -> Case:
    return Case(_rand(tmp / "noise.bag"), "cannot open the bag")


@case("ros1")
def ros1_truncated(tmp: Path) -> Case:
    bag = write_bag(tmp / "run", "ros1", make_recording(100))
    _truncate(bag, 0.5)
    return Case(bag, "Bag index looks damaged", args=["--no-recover"])  # else recovered


@case("ros1")
def ros1_unindexed(tmp: Path) -> Case:
    bag = write_bag(tmp / "run", "ros1", make_recording(50))
    data = bytearray(bag.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = bytes(8)  # what a killed writer leaves
    bag.write_bytes(bytes(data))
    return Case(bag, "Bag is not indexed", args=["--no-recover"])


@case("ros1")
def ros1_header_only(tmp: Path) -> Case:
    (tmp / "h.bag").write_bytes(b"#ROSBAG V2.0\n")
    return Case(tmp / "h.bag", "Header could not be read from file")


@case("ros1")
def ros1_wrong_version(tmp: Path) -> Case:
    bag = write_bag(tmp / "run", "ros1", make_recording(20))
    bag.write_bytes(bag.read_bytes().replace(b"#ROSBAG V2.0", b"#ROSBAG V1.2", 1))
    return Case(bag, "Bag version 102 is not supported")


@case("ros1")
def ros1_damaged_messages(tmp: Path) -> Case:
    bag = write_bag(tmp / "run", "ros1", make_recording(3000, base=False))
    _zero_middle(bag)
    return Case(bag, "cannot read message")


@case("ros1")
def ros1_no_joint_state_topic(tmp: Path) -> Case:
    path = tmp / "chat.bag"
    with Writer1(path) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TS1)
        msg = TS1.types["std_msgs/msg/String"](data="hi")
        w.write(c, 1, serialize("ros1", msg, "std_msgs/msg/String"))
    return Case(path, "no sensor_msgs/JointState topic; topics: /chatter")


@case("ros1")
def ros1_every_message_has_wrong_lengths(tmp: Path) -> Case:
    z = np.zeros(J)
    raws = [
        (10 + i, js_raw("ros1", 1000 * (i + 1), JOINT_NAMES, np.zeros(3), z, z)) for i in range(3)
    ]
    bag = write_bag(tmp / "run", "ros1", make_recording(1, base=False), raws=raws)
    return Case(bag, "no valid JointState message")


@case("ros1")
def ros1_joint_topic_without_messages(tmp: Path) -> Case:
    bag = write_bag(tmp / "run", "ros1", make_recording(1, base=False), raws=[])
    return Case(bag, "topic /joint_states has no valid JointState message")


@case("ros1")
def ros1_messages_without_names(tmp: Path) -> Case:
    raws = [(10 + i, js_raw("ros1", 1000 * (i + 1), [], [], [], [])) for i in range(3)]
    bag = write_bag(tmp / "run", "ros1", make_recording(1, base=False), raws=raws)
    return Case(bag, "no joint names in the samples")  # before: a run without channels


# -- ROS2 bag folders: sqlite3 ---------------------------------------------------------------------
def _db3(tmp: Path, n: int = 200) -> Path:
    return write_bag(tmp / "run", "ros2-sqlite3", make_recording(n))


@case("ros2-sqlite3")
def db3_truncated(tmp: Path) -> Case:
    bag = _db3(tmp)
    _truncate(_storage(bag), 1 / 3)
    return Case(bag, "database disk image is malformed")


@case("ros2-sqlite3")
def db3_random_storage(tmp: Path) -> Case:
    bag = _db3(tmp)
    _rand(_storage(bag))
    return Case(bag, "file is not a database")


@case("ros2-sqlite3")
def db3_empty_storage(tmp: Path) -> Case:
    bag = _db3(tmp)
    _storage(bag).write_bytes(b"")
    return Case(bag, "or database missing tables")


@case("ros2-sqlite3")
def db3_damaged_pages(tmp: Path) -> Case:
    bag = write_bag(tmp / "run", "ros2-sqlite3", make_recording(3000, base=False))
    _zero_middle(_storage(bag))
    return Case(bag, "database disk image is malformed")


@case("ros2-sqlite3")
def db3_no_joint_state_topic(tmp: Path) -> Case:
    path = tmp / "chat"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TS2)
        msg = TS2.types["std_msgs/msg/String"](data="hi")
        w.write(c, 1, serialize("ros2-sqlite3", msg, "std_msgs/msg/String"))
    return Case(path, "no sensor_msgs/JointState topic")


@case("ros2-sqlite3")
def db3_metadata_not_yaml(tmp: Path) -> Case:
    bag = _db3(tmp, 20)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n  :: {")
    return Case(bag, "Could not load YAML")


@case("ros2-sqlite3")
def db3_metadata_empty(tmp: Path) -> Case:
    bag = _db3(tmp, 20)
    (bag / "metadata.yaml").write_text("")
    return Case(bag, "Invalid bag metadata")


@case("ros2-sqlite3")
def db3_metadata_version_unknown(tmp: Path) -> Case:
    bag = _db3(tmp, 20)
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("version: 9", "version: 99", 1))
    return Case(bag, "Rosbag2 version 99 not supported")


@case("ros2-sqlite3")
def db3_storage_file_missing(tmp: Path) -> Case:
    bag = _db3(tmp, 20)
    _storage(bag).unlink()
    return Case(bag, "Some database files are missing")


@case("ros2-sqlite3")
def db3_sqlite_of_another_program(tmp: Path) -> Case:
    bag = _db3(tmp, 20)
    store = _storage(bag)
    store.unlink()
    with sqlite3.connect(store) as db:
        db.execute("create table notes (x text)")
    return Case(bag, "or database missing tables")


@case("ros2-sqlite3")
def db3_metadata_names_the_wrong_storage(tmp: Path) -> Case:
    bag = _db3(tmp, 20)
    meta = bag / "metadata.yaml"
    meta.write_text(
        meta.read_text().replace("storage_identifier: sqlite3", "storage_identifier: mcap")
    )
    return Case(bag, "File magic is invalid")


@case("ros2-sqlite3")
def bare_db3_random_bytes(tmp: Path) -> Case:
    return Case(_rand(tmp / "loose.db3"), "file is not a database")


# -- ROS2 bag folders: mcap ------------------------------------------------------------------------
def _mcap(tmp: Path, n: int = 200) -> Path:
    return write_bag(tmp / "run", "ros2-mcap", make_recording(n))


@case("ros2-mcap")
def mcap_empty_storage(tmp: Path) -> Case:
    bag = _mcap(tmp)
    _storage(bag).write_bytes(b"")
    return Case(bag, "seems to be empty")


@case("ros2-mcap")
def mcap_random_storage(tmp: Path) -> Case:
    bag = _mcap(tmp)
    _rand(_storage(bag))
    return Case(bag, "File magic is invalid")


@case("ros2-mcap")
def mcap_truncated(tmp: Path) -> Case:
    bag = _mcap(tmp)
    _truncate(_storage(bag), 1 / 3)
    return Case(bag, "File end magic is invalid", args=["--no-recover"])


@case("ros2-mcap")
def mcap_damaged_chunks(tmp: Path) -> Case:
    bag = write_bag(tmp / "run", "ros2-mcap", make_recording(3000, base=False))
    _zero_middle(_storage(bag))
    return Case(bag, "messages the bag's index lists; the file is damaged")


@case("ros2-mcap")
def mcap_no_joint_state_topic(tmp: Path) -> Case:
    path = tmp / "chat"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TS2)
        msg = TS2.types["std_msgs/msg/String"](data="hi")
        w.write(c, 1, serialize("ros2-mcap", msg, "std_msgs/msg/String"))
    return Case(path, "no sensor_msgs/JointState topic")


@case("ros2-mcap")
def mcap_bad_magic(tmp: Path) -> Case:
    bag = _mcap(tmp)
    store = _storage(bag)
    store.write_bytes(b"\x00NOTMCAP" + store.read_bytes()[8:])
    return Case(bag, "File magic is invalid")


@case("ros2-mcap")
def mcap_metadata_not_yaml(tmp: Path) -> Case:
    bag = _mcap(tmp, 20)
    (bag / "metadata.yaml").write_text("{{{")
    return Case(bag, "Could not load YAML")


@case("ros2-mcap")
def bare_mcap_truncated(tmp: Path) -> Case:
    bag = _mcap(tmp)
    loose = tmp / "loose.mcap"
    shutil.copy(_storage(bag), loose)
    _truncate(loose, 0.5)
    return Case(loose, "File end magic is invalid", args=["--no-recover"])


# -- Parquet, wide layout --------------------------------------------------------------------------
def _pq(tmp: Path, cols: dict[str, object], name: str = "bad.parquet") -> Path:
    path = tmp / name
    pq.write_table(pa.table(cols), path)
    return path


def _good_wide(tmp: Path, n: int = 2000) -> Path:
    return write_wide_parquet(tmp / "run.parquet", make_recording(n, base=False))


@case("parquet-wide")
def wide_empty(tmp: Path) -> Case:
    (tmp / "e.parquet").write_bytes(b"")
    return Case(tmp / "e.parquet", "not a readable Parquet file: Parquet file size is 0 bytes")


@case("parquet-wide")
def wide_random_bytes(tmp: Path) -> Case:
    return Case(_rand(tmp / "noise.parquet"), "not a readable Parquet file")


@case("parquet-wide")
def wide_footer_cut(tmp: Path) -> Case:
    path = _good_wide(tmp, 50)
    _truncate(path, 0.9)
    return Case(path, "not a readable Parquet file")


@case("parquet-wide")
def wide_magic_only(tmp: Path) -> Case:
    (tmp / "m.parquet").write_bytes(b"PAR1")
    return Case(tmp / "m.parquet", "not a readable Parquet file")


@case("parquet-wide")
def wide_damaged_pages(tmp: Path) -> Case:
    t = np.arange(2000) * 0.001
    path = tmp / "pages.parquet"
    pq.write_table(
        pa.table({"t": t, "x.position": t}), path, compression="zstd", use_dictionary=False
    )
    data = bytearray(path.read_bytes())
    data[8:600] = bytes(592)  # the first data pages; the footer stays readable
    path.write_bytes(bytes(data))
    return Case(path, "cannot read Parquet data")


@case("parquet-wide")
def wide_no_time_column(tmp: Path) -> Case:
    return Case(_pq(tmp, {"time": [0.0, 0.1], "x.position": [1.0, 2.0]}), "needs columns ['t']")


@case("parquet-wide")
def wide_no_channel_columns(tmp: Path) -> Case:
    return Case(
        _pq(tmp, {"t": [0.0, 0.1], "foo": [1.0, 2.0]}), "no `<joint>.position|velocity|effort`"
    )


@case("parquet-wide")
def wide_time_as_text(tmp: Path) -> Case:
    return Case(_pq(tmp, {"t": ["a", "b"], "x.position": [1.0, 2.0]}), "time column 't' has type")


@case("parquet-wide")
def wide_channel_as_text(tmp: Path) -> Case:
    return Case(
        _pq(tmp, {"t": [0.0, 1.0], "x.position": ["u", "v"]}), "column 'x.position' has type"
    )


@case("parquet-wide")
def wide_time_nulls(tmp: Path) -> Case:
    return Case(
        _pq(tmp, {"t": [0.0, None], "x.position": [1.0, 2.0]}), "time column 't' has 1 nulls"
    )


@case("parquet-wide")
def wide_time_infinite(tmp: Path) -> Case:
    return Case(_pq(tmp, {"t": [0.0, np.inf], "x.position": [1.0, 2.0]}), "non-finite values")


@case("parquet-wide")
def wide_time_nan(tmp: Path) -> Case:
    return Case(_pq(tmp, {"t": [np.nan, 0.0], "x.position": [1.0, 2.0]}), "non-finite values")


@case("parquet-wide")
def wide_time_overflows_as_seconds(tmp: Path) -> Case:
    return Case(_pq(tmp, {"t": [0.0, 1e12], "x.position": [1.0, 2.0]}), "out of range (1e+12 s)")


@case("parquet-wide")
def wide_time_beyond_int64(tmp: Path) -> Case:
    t = pa.array([0, 2**63 + 9], pa.uint64())
    return Case(
        _pq(tmp, {"t_ns": t, "x.position": [1.0, 2.0]}), "time column 't_ns' has a value out"
    )


@case("parquet-wide")
def wide_time_unit_makes_it_overflow(tmp: Path) -> Case:
    path = _pq(tmp, {"ms": [0, 10**13], "x.position": [1.0, 2.0]})
    return Case(path, "out of range (1e+13 ms)", args=["--time-column", "ms", "--time-unit", "ms"])


@case("parquet-wide")
def wide_timestamp_nulls(tmp: Path) -> Case:
    t = pa.array([0, None], pa.timestamp("ms"))
    return Case(_pq(tmp, {"t": t, "x.position": [1.0, 2.0]}), "has 1 nulls")


@case("parquet-wide")
def wide_no_rows(tmp: Path) -> Case:
    cols = {"t": pa.array([], pa.float64()), "x.position": pa.array([], pa.float64())}
    return Case(_pq(tmp, cols), "no valid sample to ingest")


@case("parquet-wide")
def wide_time_column_option_names_nothing(tmp: Path) -> Case:
    path = _good_wide(tmp, 10)
    return Case(path, "needs columns ['stamp']", args=["--time-column", "stamp"])


@case("parquet-wide")
def wide_read_as_long(tmp: Path) -> Case:
    return Case(_good_wide(tmp, 10), "long Parquet needs columns", args=["--layout", "long"])


# -- Parquet, long layout --------------------------------------------------------------------------
def _long(tmp: Path, n: int = 20) -> tuple[Path, pa.Table]:
    path = write_long_parquet(tmp / "long.parquet", {"a": make_recording(n)})
    return path, pq.read_table(path)


def _replace(path: Path, table: pa.Table, name: str, values: pa.Array) -> Path:
    pq.write_table(table.set_column(table.schema.get_field_index(name), name, values), path)
    return path


@case("parquet-long")
def long_no_run_column(tmp: Path) -> Case:
    path = _pq(tmp, {"t": [0.0], "joint": ["x"], "position": [1.0]})
    return Case(path, "long Parquet needs columns ['run']")


@case("parquet-long")
def long_no_value_columns(tmp: Path) -> Case:
    return Case(_pq(tmp, {"run": ["a"], "t": [0.0], "joint": ["x"]}), "needs columns ['position']")


@case("parquet-long")
def long_null_run(tmp: Path) -> Case:
    path, table = _long(tmp)
    keys = pa.array(["a"] * (table.num_rows - 1) + [None])
    return Case(_replace(path, table, "run", keys), "null 'run' or 'joint' values")


@case("parquet-long")
def long_null_joint(tmp: Path) -> Case:
    path, table = _long(tmp)
    names = table["joint"].to_pylist()
    names[5] = None
    return Case(_replace(path, table, "joint", pa.array(names)), "null 'run' or 'joint' values")


@case("parquet-long")
def long_time_overflows(tmp: Path) -> Case:
    path, table = _long(tmp)
    t = table["t_ns"].to_numpy().copy()
    t[-1] = 2**62
    return Case(_replace(path, table, "t_ns", pa.array(t)), "time column 't_ns' has a value out")


@case("parquet-long")
def long_time_as_text(tmp: Path) -> Case:
    path, table = _long(tmp)
    t = pa.array([str(x) for x in table["t_ns"].to_pylist()])
    return Case(_replace(path, table, "t_ns", t), "time column 't_ns' has type")


@case("parquet-long")
def long_time_nan(tmp: Path) -> Case:
    path, table = _long(tmp)
    t = table["t_ns"].to_numpy() * 1e-9
    t[3] = np.nan
    pq.write_table(table.drop_columns(["t_ns"]).append_column("t", pa.array(t)), path)
    return Case(path, "time column 't' has non-finite values")


@case("parquet-long")
def long_values_as_text(tmp: Path) -> Case:
    path, table = _long(tmp)
    pos = pa.array([str(x) for x in table["position"].to_pylist()])
    return Case(_replace(path, table, "position", pos), "column 'position' has type")


@case("parquet-long")
def long_no_rows(tmp: Path) -> Case:
    path, table = _long(tmp)
    pq.write_table(table.slice(0, 0), path)
    return Case(path, "long Parquet has no rows")


@case("parquet-long")
def long_damaged_pages(tmp: Path) -> Case:
    path, table = _long(tmp, 400)
    pq.write_table(table, path, compression="zstd", use_dictionary=False)
    data = bytearray(path.read_bytes())
    data[8:3000] = bytes(2992)
    path.write_bytes(bytes(data))
    return Case(path, "cannot read Parquet data")


@case("parquet-long")
def long_joint_as_binary(tmp: Path) -> Case:
    path, table = _long(tmp)
    names = pa.array([n.encode() + b"\xff" for n in table["joint"].to_pylist()], pa.binary())
    return Case(_replace(path, table, "joint", names), "column 'joint' has type binary")


# -- paths ----------------------------------------------------------------------------------------
@case("path")
def path_missing(tmp: Path) -> Case:
    return Case(tmp / "absent.bag", "no such file or folder")


@case("path")
def path_broken_link(tmp: Path) -> Case:
    (tmp / "gone.mcap").symlink_to(tmp / "nowhere.mcap")
    return Case(tmp / "gone.mcap", "a symbolic link to nothing")


@case("path")
def path_fifo(tmp: Path) -> Case:
    os.mkfifo(tmp / "pipe.parquet")
    return Case(tmp / "pipe.parquet", "not a regular file")


@case("path")
def path_unknown_suffix(tmp: Path) -> Case:
    (tmp / "log.txt").write_text("t,x\n0,1\n")
    return Case(tmp / "log.txt", "unknown file type '.txt'")


@case("path")
def path_folder_named_like_a_bag(tmp: Path) -> Case:
    (tmp / "dir.bag").mkdir()
    return Case(tmp / "dir.bag", "no bag, Parquet or CSV file in this folder")


@case("path")
def path_pattern_matching_nothing(tmp: Path) -> Case:
    return Case(Path(f"{tmp}/*.db3"), "the pattern matches no file")


@case("path")
def path_link_loops_around_a_bad_file(tmp: Path) -> Case:
    d = tmp / "d"
    (d / "a").mkdir(parents=True)
    (d / "a" / "up").symlink_to("..")
    (d / "a" / "self").symlink_to(".")
    (d / "a" / "x.bag").write_bytes(b"#ROSBAG V2.0\n")
    return Case(d, "cannot open the bag", named=d / "a" / "x.bag")


# -- the test -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lake_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A lake holding one committed run, copied for each case."""
    from trajcheck.ingest import ingest_paths

    root = tmp_path_factory.mktemp("template")
    bag = write_bag(root / "good", "ros1", make_recording(20))
    assert ingest_paths([bag], root / "lake", com=False).ok
    return root / "lake"


def test_the_catalogue_has_at_least_40_kinds() -> None:
    kinds = {kind for kind, _ in CASES.values()}
    assert kinds == {"ros1", "ros2-sqlite3", "ros2-mcap", "parquet-wide", "parquet-long", "path"}
    assert len(CASES) >= 40, len(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_fails_alone_and_leaves_the_lake_as_it_was(
    tmp_path: Path, lake_template: Path, name: str
) -> None:
    from trajcheck.eval.cli import app

    lake = tmp_path / "lake"
    shutil.copytree(lake_template, lake, symlinks=True)
    before = lake_digest(lake)
    (tmp_path / "in").mkdir()
    bad = CASES[name][1](tmp_path / "in")
    args = ["ingest", str(bad.path), "--lake", str(lake), "--no-com", *bad.args]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 1, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("Error: ")]
    assert len(errors) == 1, result.output
    named = bad.named or bad.path
    assert errors[0].startswith(f"Error: {named}: "), errors[0]
    assert bad.expect in errors[0], errors[0]
    assert lake_digest(lake) == before
