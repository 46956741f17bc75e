"""Write a recorded run as a ROS1 .bag, a ROS2 bag (.mcap or .db3 storage) or Parquet.

Bags carry /joint_states (sensor_msgs/JointState), /base/odom (nav_msgs/Odometry: pose in
the world, twist in the child frame as REP 105 says), /trajcheck/ground_truth
(std_msgs/String, one message) and, for a run with sensors, /l_foot/wrench and /r_foot/wrench
(geometry_msgs/WrenchStamped, foot frame, about the ankle) and /imu (sensor_msgs/Imu, pelvis
frame), stamped like the joint states (SENSORS.md; docs/reference.md). ROS2 bags also carry the
truth in their metadata (custom_data key `trajcheck.truth`). Parquet is one wide row per
sample, the sensors as `l_foot.force.x` ... `imu.linear_acceleration.z` columns, with the truth
in the file's key-value metadata. Every run also gets a `<file or folder>.truth.json` sidecar.
Everything is written next to the target first and moved into place at the end (files through
`trajcheck.core.files`), so a failed write leaves nothing behind.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from trajcheck.core import parquet
from trajcheck.core.files import atomic_write, write_text_atomic
from trajcheck.core.robot import JOINT_NAMES
from trajcheck.simulate.errors import RecordingError
from trajcheck.simulate.recorder import RecordedRun
from trajcheck.simulate.sensors import Sensors, rotate_into

__all__ = ["FORMATS", "TRUTH_KEY", "run_path", "write_run"]

FORMATS = ("bag", "mcap", "db3", "parquet")
TRUTH_KEY = "trajcheck.truth"
TOPIC_JOINTS = "/joint_states"
TOPIC_ODOM = "/base/odom"
TOPIC_TRUTH = "/trajcheck/ground_truth"
TOPIC_WRENCH = ("/l_foot/wrench", "/r_foot/wrench")
TOPIC_IMU = "/imu"
FOOT_FRAMES = ("l_foot", "r_foot")


def run_path(out_dir: Path, name: str, fmt: str) -> Path:
    """Where `write_run` puts run `name` in format `fmt` (a file, or a folder for ROS2)."""
    suffix = {"bag": ".bag", "parquet": ".parquet", "mcap": "", "db3": ""}[fmt]
    return Path(out_dir) / f"{name}{suffix}" if suffix else Path(out_dir) / f"{name}_{fmt}"


def _messages(rec: RecordedRun, store: Stores):
    """(typestore, iterator of (topic, log_ns, message)) in log-time order."""
    ts = get_typestore(store)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Pose, Point, Quat = (T[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion"))
    Twist, Vec = T["geometry_msgs/msg/Twist"], T["geometry_msgs/msg/Vector3"]
    PoseCov = T["geometry_msgs/msg/PoseWithCovariance"]
    TwistCov = T["geometry_msgs/msg/TwistWithCovariance"]
    JointState, Odometry = T["sensor_msgs/msg/JointState"], T["nav_msgs/msg/Odometry"]
    String = T["std_msgs/msg/String"]
    names = np.asarray(JOINT_NAMES)
    lin = rotate_into(rec.base_quat, rec.base_lin_vel)
    ang = rotate_into(rec.base_quat, rec.base_ang_vel)
    cov = np.zeros(36)
    ros1 = store == Stores.ROS1_NOETIC

    def header(i: int, frame: str):
        sec, nsec = divmod(int(rec.stamp_ns[i]), 1_000_000_000)
        kwargs = {"seq": i} if ros1 else {}
        return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame, **kwargs)

    def gen():
        yield TOPIC_TRUTH, int(rec.log_ns[0]), String(data=rec.truth_json())
        for i in range(len(rec.stamp_ns)):
            o = rec.order[i]
            yield (
                TOPIC_JOINTS,
                int(rec.log_ns[i]),
                JointState(
                    header=header(i, ""),
                    name=names[o].tolist(),
                    position=rec.position[i, o],
                    velocity=rec.velocity[i, o],
                    effort=rec.effort[i, o],
                ),
            )
            p, q = rec.base_pos[i], rec.base_quat[i]
            yield (
                TOPIC_ODOM,
                int(rec.log_ns[i]),
                Odometry(
                    header=header(i, "world"),
                    child_frame_id="pelvis",
                    pose=PoseCov(
                        pose=Pose(
                            position=Point(x=p[0], y=p[1], z=p[2]),
                            orientation=Quat(x=q[0], y=q[1], z=q[2], w=q[3]),
                        ),
                        covariance=cov,
                    ),
                    twist=TwistCov(
                        twist=Twist(
                            linear=Vec(x=lin[i, 0], y=lin[i, 1], z=lin[i, 2]),
                            angular=Vec(x=ang[i, 0], y=ang[i, 1], z=ang[i, 2]),
                        ),
                        covariance=cov,
                    ),
                ),
            )
            if rec.sensors is not None:
                yield from sensor_messages(i, int(rec.log_ns[i]))

    sensor_messages = _sensor_messages(ts, rec.sensors, header)
    return ts, gen()


def _sensor_messages(ts, sensors: Sensors | None, header):
    """sensor_messages(i, log_ns) -> the (topic, log_ns, message) of sample i's foot wrenches
    and IMU reading; header(i, frame) makes a header stamped like the joint states."""
    T = ts.types
    Vec, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    Wrench, WrenchStamped = T["geometry_msgs/msg/Wrench"], T["geometry_msgs/msg/WrenchStamped"]
    Imu = T["sensor_msgs/msg/Imu"]
    if sensors is None:
        return None
    cov = [np.diag(np.full(3, v)).ravel() for v in sensors.variances]

    def vec(v: np.ndarray):
        return Vec(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def messages(i: int, log_ns: int):
        for f, topic in enumerate(TOPIC_WRENCH):
            w = sensors.foot_wrench[i, f]
            msg = WrenchStamped(
                header=header(i, FOOT_FRAMES[f]), wrench=Wrench(force=vec(w[:3]), torque=vec(w[3:]))
            )
            yield topic, log_ns, msg
        o = sensors.orientation[i]
        yield (
            TOPIC_IMU,
            log_ns,
            Imu(
                header=header(i, "pelvis"),
                orientation=Quat(x=o[0], y=o[1], z=o[2], w=o[3]),
                orientation_covariance=cov[0],
                angular_velocity=vec(sensors.angular_velocity[i]),
                angular_velocity_covariance=cov[1],
                linear_acceleration=vec(sensors.linear_acceleration[i]),
                linear_acceleration_covariance=cov[2],
            ),
        )

    return messages


_TYPES = {
    TOPIC_JOINTS: "sensor_msgs/msg/JointState",
    TOPIC_ODOM: "nav_msgs/msg/Odometry",
    TOPIC_TRUTH: "std_msgs/msg/String",
}
_SENSOR_TYPES = {
    TOPIC_WRENCH[0]: "geometry_msgs/msg/WrenchStamped",
    TOPIC_WRENCH[1]: "geometry_msgs/msg/WrenchStamped",
    TOPIC_IMU: "sensor_msgs/msg/Imu",
}


def _types(rec: RecordedRun) -> dict[str, str]:
    """topic -> message type of the run's topics."""
    return _TYPES if rec.sensors is None else {**_TYPES, **_SENSOR_TYPES}


def _write_ros1(rec: RecordedRun, path: Path) -> None:
    ts, messages = _messages(rec, Stores.ROS1_NOETIC)
    with Writer1(path) as writer:
        types = _types(rec)
        conns = {t: writer.add_connection(t, m, typestore=ts) for t, m in types.items()}
        for topic, log_ns, msg in messages:
            writer.write(conns[topic], log_ns, ts.serialize_ros1(msg, types[topic]))


def _write_ros2(rec: RecordedRun, path: Path, plugin: StoragePlugin) -> None:
    ts, messages = _messages(rec, Stores.ROS2_HUMBLE)
    with Writer2(path, version=9, storage_plugin=plugin) as writer:
        writer.set_custom_data(TRUTH_KEY, rec.truth_json())
        types = _types(rec)
        conns = {t: writer.add_connection(t, m, typestore=ts) for t, m in types.items()}
        for topic, log_ns, msg in messages:
            writer.write(conns[topic], log_ns, ts.serialize_cdr(msg, types[topic]))


def parquet_table(rec: RecordedRun) -> pa.Table:
    """The wide sample table: t_ns, t, <joint>.position|velocity|effort, base.* columns and,
    with sensors, l_foot.* / r_foot.* (force, torque) and imu.* columns (SENSORS.md)."""
    cols: dict[str, np.ndarray] = {"t_ns": rec.stamp_ns, "t": rec.stamp_ns * 1e-9}
    for j, name in enumerate(JOINT_NAMES):
        cols[f"{name}.position"] = rec.position[:, j]
        cols[f"{name}.velocity"] = rec.velocity[:, j]
        cols[f"{name}.effort"] = rec.effort[:, j]
    for prefix, arr, axes in (
        ("base.position", rec.base_pos, "xyz"),
        ("base.orientation", rec.base_quat, "xyzw"),
        ("base.linear_velocity", rec.base_lin_vel, "xyz"),
        ("base.angular_velocity", rec.base_ang_vel, "xyz"),
    ):
        for k, axis in enumerate(axes):
            cols[f"{prefix}.{axis}"] = arr[:, k]
    if rec.sensors is not None:
        cols.update(sensor_columns(rec.sensors))
    table = pa.table(cols)
    return table.replace_schema_metadata({TRUTH_KEY: rec.truth_json()})


def sensor_columns(sensors: Sensors) -> dict[str, np.ndarray]:
    """The sensors as wide columns named like the lake's channels (SENSORS.md)."""
    cols: dict[str, np.ndarray] = {}
    for f, foot in enumerate(FOOT_FRAMES):
        for k, part in enumerate(("force", "torque")):
            for a, axis in enumerate("xyz"):
                cols[f"{foot}.{part}.{axis}"] = sensors.foot_wrench[:, f, 3 * k + a]
    for prefix, arr, axes in (
        ("imu.orientation", sensors.orientation, "xyzw"),
        ("imu.angular_velocity", sensors.angular_velocity, "xyz"),
        ("imu.linear_acceleration", sensors.linear_acceleration, "xyz"),
    ):
        for k, axis in enumerate(axes):
            cols[f"{prefix}.{axis}"] = arr[:, k]
    return cols


def write_run(rec: RecordedRun, out_dir: str | Path, fmt: str) -> Path:
    """Write `rec` into out_dir as `fmt` (bag, mcap, db3, parquet) plus its truth sidecar.

    Returns the run's path (`run_path`). An existing run of the same name is replaced. Files
    (.bag, .parquet, the sidecar) are written atomically (`trajcheck.core.files`); a ROS2 bag
    folder is written in a staging folder next to it and renamed into place.
    """
    if fmt not in FORMATS:
        raise RecordingError(f"format {fmt!r} is not one of: {', '.join(FORMATS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    final = run_path(out, rec.name, fmt)
    if fmt == "bag":
        atomic_write(final, lambda tmp: _write_ros1(rec, _fresh(tmp)))
    elif fmt == "parquet":
        # Page checksums (`core.parquet`): ingest verifies them, so damage is caught.
        atomic_write(
            final, lambda tmp: parquet.write_table(parquet_table(rec), tmp, compression="zstd")
        )
    else:
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        _write_ros2_folder(rec, final, plugin)
    write_text_atomic(out / f"{final.name}.truth.json", rec.truth_json() + "\n")
    return final


def _fresh(path: Path) -> Path:
    """`path` removed: the ROS1 writer refuses to write over an existing file."""
    path.unlink()
    return path


def _write_ros2_folder(rec: RecordedRun, final: Path, plugin: StoragePlugin) -> None:
    """Write the ROS2 bag folder in a staging folder beside `final`, then rename it there."""
    staging = Path(tempfile.mkdtemp(prefix=".trajcheck-", dir=final.parent))
    try:
        tmp = staging / final.name
        _write_ros2(rec, tmp, plugin)
        if final.is_dir():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
