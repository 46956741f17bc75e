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
        M = len(recorded.stamp_ns)
        assert counts == {
            "/joint_states": M,
            "/base/odom": M,
            "/trajcheck/ground_truth": 1,
            "/l_foot/wrench": M,
            "/r_foot/wrench": M,
            "/imu": M,
        }
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/l_foot/wrench"] == "geometry_msgs/msg/WrenchStamped"
        assert types["/imu"] == "sensor_msgs/msg/Imu"
        joints, odoms, truth, log_times = [], [], None, []
        sensors: dict[str, list] = {"/l_foot/wrench": [], "/r_foot/wrench": [], "/imu": []}
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/joint_states":
                joints.append(msg)
                log_times.append(log_ns)
            elif conn.topic == "/base/odom":
                odoms.append(msg)
            elif conn.topic in sensors:
                sensors[conn.topic].append(msg)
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
    # The sensors: stamped like the joint states, in their frames, the recorded numbers.
    s = recorded.sensors
    for f, topic in enumerate(("/l_foot/wrench", "/r_foot/wrench")):
        w = sensors[topic][i]
        assert w.header.frame_id == ("l_foot", "r_foot")[f]
        assert w.header.stamp == msg.header.stamp
        got = [w.wrench.force.x, w.wrench.force.y, w.wrench.force.z, w.wrench.torque.z]
        np.testing.assert_array_equal(got, s.foot_wrench[i, f, [0, 1, 2, 5]])
    imu = sensors["/imu"][i]
    assert imu.header.frame_id == "pelvis"
    assert imu.header.stamp == msg.header.stamp
    o = imu.orientation
    np.testing.assert_array_equal([o.x, o.y, o.z, o.w], s.orientation[i])
    assert imu.linear_acceleration.z == s.linear_acceleration[i, 2]
    assert imu.angular_velocity.y == s.angular_velocity[i, 1]
    opts = recorded.truth["recording"]
    np.testing.assert_array_equal(
        imu.linear_acceleration_covariance,
        np.diag(np.full(3, opts["imu_accel_noise"] ** 2)).ravel(),
    )
    assert imu.orientation_covariance[4] == opts["imu_orientation_noise"] ** 2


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
    assert len(names) == 2 + 3 * 28 + 13 + 12 + 10
    assert "l_leg_kny.effort" in names
    assert "base.orientation.w" in names
    sensor_cols = (
        [
            f"{foot}.{part}.{axis}"
            for foot in ("l_foot", "r_foot")
            for part in ("force", "torque")
            for axis in "xyz"
        ]
        + [f"imu.orientation.{a}" for a in "xyzw"]
        + [f"imu.{part}.{a}" for part in ("angular_velocity", "linear_acceleration") for a in "xyz"]
    )
    assert names[-22:] == sensor_cols  # SENSORS.md's names
    assert all(table.schema.field(c).type == "double" for c in sensor_cols)
    df = table.to_pandas()
    np.testing.assert_array_equal(df["t_ns"], recorded.stamp_ns)
    np.testing.assert_array_equal(df["t"], recorded.stamp_ns * 1e-9)
    k = JOINT_NAMES.index("l_leg_kny")
    np.testing.assert_array_equal(df["l_leg_kny.effort"], recorded.effort[:, k])
    np.testing.assert_array_equal(df["r_foot.force.z"], recorded.sensors.foot_wrench[:, 1, 2])
    np.testing.assert_array_equal(
        df["imu.linear_acceleration.x"], recorded.sensors.linear_acceleration[:, 0]
    )
    assert not df.isna().any().any()  # dropped samples are absent rows, never NaN rows
    meta = json.loads(table.schema.metadata[TRUTH_KEY.encode()])
    assert meta == recorded.truth


def test_same_run_same_bytes(tmp_path, recorded):
    for fmt in ("bag", "mcap", "db3", "parquet"):
        write_run(recorded, tmp_path / "a", fmt)
        write_run(recorded, tmp_path / "b", fmt)
    assert _files(tmp_path / "a") == _files(tmp_path / "b")


@pytest.mark.parametrize("fmt", ["bag", "db3", "parquet"])
def test_a_recording_without_sensors_has_no_sensor_topics(tmp_path, make_synthetic, fmt):
    sc = parse_scenario('name = "quiet"\n[recording]\nsensors = false\n')
    rec = record(make_synthetic(sc), None, np.random.default_rng(0))
    assert rec.sensors is None
    path = write_run(rec, tmp_path, fmt)
    if fmt == "parquet":
        assert len(pq.read_schema(path).names) == 2 + 3 * 28 + 13
        return
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        topics = {c.topic for c in reader.connections}
    assert topics == {"/joint_states", "/base/odom", "/trajcheck/ground_truth"}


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
