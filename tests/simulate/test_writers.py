"""Bags and Parquet files: read back with the libraries' own readers, same bytes every time."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

from trajcheck.simulate import JOINT_NAMES, TRUTH_KEY, RecordingError, parse_scenario, record
from trajcheck.simulate import writers as writers_module
from trajcheck.simulate.writers import write_run


@pytest.fixture
def recorded(make_synthetic):
    sc = parse_scenario(
        'name = "w"\n[[faults]]\nkind = "effort_gain"\njoint = "l_leg_kny"\nvalue = 2.0\n'
        "[recording]\nrate_hz = 200.0\n"
    )
    return record(make_synthetic(sc, seconds=2.0), None, np.random.default_rng(3))


def _files(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


@pytest.mark.parametrize("fmt", ["bag", "mcap", "db3"])
def test_bags_read_back(tmp_path, recorded, fmt):
    path = write_run(recorded, tmp_path, fmt)
    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([path], default_typestore=store) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {
            "/joint_states": len(recorded.stamp_ns),
            "/base/odom": len(recorded.stamp_ns),
            "/trajcheck/ground_truth": 1,
        }
        joints, odoms, truth, log_times = [], [], None, []
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/joint_states":
                joints.append(msg)
                log_times.append(log_ns)
            elif conn.topic == "/base/odom":
                odoms.append(msg)
            else:
                truth = json.loads(msg.data)
    assert truth == recorded.truth
    np.testing.assert_array_equal(log_times, recorded.log_ns)
    i = 17
    msg = joints[i]
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == recorded.stamp_ns[i]
    by_name = dict(zip(msg.name, msg.position, strict=True))
    assert set(by_name) == set(JOINT_NAMES)
    assert by_name["l_leg_kny"] == recorded.position[i, JOINT_NAMES.index("l_leg_kny")]
    odom = odoms[i]
    assert (odom.header.frame_id, odom.child_frame_id) == ("world", "pelvis")
    assert odom.pose.pose.position.x == recorded.base_pos[i, 0]
    # Twist in the child frame: the world velocity rotated by the inverse pelvis orientation.
    _, y, _, w = recorded.base_quat[i]
    pitch = 2 * np.arctan2(y, w)
    vx, _, vz = recorded.base_lin_vel[i]
    expected = np.cos(pitch) * vx - np.sin(pitch) * vz
    assert odom.twist.twist.linear.x == pytest.approx(expected, abs=1e-12)
    sidecar = path.parent / f"{path.name}.truth.json"
    assert json.loads(sidecar.read_text(encoding="utf-8")) == recorded.truth


@pytest.mark.parametrize("fmt", ["mcap", "db3"])
def test_ros2_metadata_carries_the_truth(tmp_path, recorded, fmt):
    path = write_run(recorded, tmp_path, fmt)
    meta = YAML(typ="safe").load((path / "metadata.yaml").read_text(encoding="utf-8"))
    custom = meta["rosbag2_bagfile_information"]["custom_data"]
    assert json.loads(custom[TRUTH_KEY]) == recorded.truth


def test_parquet_layout(tmp_path, recorded):
    path = write_run(recorded, tmp_path, "parquet")
    table = pq.read_table(path)
    assert table.num_rows == len(recorded.stamp_ns)
    names = table.schema.names
    assert names[:2] == ["t_ns", "t"]
    assert len(names) == 2 + 3 * 28 + 13
    assert "l_leg_kny.effort" in names
    assert "base.orientation.w" in names
    df = table.to_pandas()
    np.testing.assert_array_equal(df["t_ns"], recorded.stamp_ns)
    np.testing.assert_array_equal(df["t"], recorded.stamp_ns * 1e-9)
    k = JOINT_NAMES.index("l_leg_kny")
    np.testing.assert_array_equal(df["l_leg_kny.effort"], recorded.effort[:, k])
    assert not df.isna().any().any()  # dropped samples are absent rows, never NaN rows
    meta = json.loads(table.schema.metadata[TRUTH_KEY.encode()])
    assert meta == recorded.truth


def test_same_run_same_bytes(tmp_path, recorded):
    for fmt in ("bag", "mcap", "db3", "parquet"):
        write_run(recorded, tmp_path / "a", fmt)
        write_run(recorded, tmp_path / "b", fmt)
    assert _files(tmp_path / "a") == _files(tmp_path / "b")


def test_unknown_format(tmp_path, recorded):
    with pytest.raises(RecordingError, match="format 'rosbag3' is not one of: bag, mcap, db3"):
        write_run(recorded, tmp_path, "rosbag3")
    assert not any(tmp_path.iterdir())


def test_a_failed_write_leaves_nothing(tmp_path, recorded, monkeypatch):
    def broken(rec, path):
        path.write_bytes(b"half a bag")
        raise OSError("disk full")

    monkeypatch.setattr(writers_module, "_write_ros1", broken)
    with pytest.raises(OSError, match="disk full"):
        write_run(recorded, tmp_path, "bag")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("fmt", "step"), [("bag", "_write_ros1"), ("mcap", "_write_ros2"), ("parquet", "parquet_table")]
)
def test_a_failed_rewrite_keeps_the_old_run(tmp_path, recorded, monkeypatch, fmt, step):
    write_run(recorded, tmp_path, fmt)
    before = _files(tmp_path)

    def broken(*args):
        raise OSError("disk full")

    monkeypatch.setattr(writers_module, step, broken)
    with pytest.raises(OSError, match="disk full"):
        write_run(recorded, tmp_path, fmt)
    assert _files(tmp_path) == before  # the old run and its sidecar, unchanged
    assert {p.name for p in tmp_path.iterdir()} == {Path(k).parts[0] for k in before}
