"""Bags and Parquet files with the sensor contract's topics and columns (docs/reference.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from ingest_inputs import JS, SUFFIX, TS1, TS2, Recording, js_raw, serialize
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2

from trajcheck.ingest.sensors import SENSOR_GROUPS

WRENCH = "geometry_msgs/msg/WrenchStamped"
IMU = "sensor_msgs/msg/Imu"

#: prefix -> (t_ns (M,), values (M, F) in the group's field order).
Sensors = dict[str, tuple[np.ndarray, np.ndarray]]


def make_sensors(
    t_ns: np.ndarray, *, prefixes: tuple[str, ...] = ("l_foot", "r_foot", "imu")
) -> Sensors:
    """Smooth sensor signals at the stamps t_ns: wrenches around a standing weight, an IMU
    with a slowly turning unit quaternion; values in the contract's units."""
    tt = (t_ns - t_ns[0]) * 1e-9
    out: Sensors = {}
    for g in SENSOR_GROUPS:
        if g.prefix not in prefixes:
            continue
        if g.prefix == "imu":
            half = 0.5 * (0.3 * np.sin(2 * np.pi * 0.4 * tt))
            axis = np.array([0.2, 0.3, 0.93]) / np.linalg.norm([0.2, 0.3, 0.93])
            quat = np.column_stack([np.sin(half)[:, None] * axis, np.cos(half)])
            rest = np.column_stack(
                [np.sin(2 * np.pi * f * tt + k) for k, f in enumerate((0.7, 1.1, 0.9, 1.3, 0.8))]
            )
            vals = np.column_stack([quat, rest, 9.81 + 0.5 * np.sin(2 * np.pi * 1.7 * tt)])
        else:
            vals = np.column_stack(
                [50 * np.sin(2 * np.pi * (0.5 + 0.1 * k) * tt + k) for k in range(6)]
            )
            vals[:, 2] += 400
        out[g.prefix] = (np.asarray(t_ns, np.int64), vals)
    return out


def _header(ts, ros1: bool, stamp: int, frame: str):  # type: ignore[no-untyped-def]
    T, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    sec, nsec = divmod(int(stamp), 1_000_000_000)
    t = T(sec=sec, nanosec=nsec)
    return H(seq=0, stamp=t, frame_id=frame) if ros1 else H(stamp=t, frame_id=frame)


def sensor_raw(fmt: str, prefix: str, stamp: int, v: np.ndarray) -> bytes:
    """One serialized WrenchStamped (l_foot, r_foot) or Imu (imu) message of `fmt`."""
    ros1 = fmt == "ros1"
    ts = TS1 if ros1 else TS2
    t = ts.types
    V3 = t["geometry_msgs/msg/Vector3"]
    if prefix == "imu":
        frame = "pelvis"
        msg = t[IMU](
            header=_header(ts, ros1, stamp, frame),
            orientation=t["geometry_msgs/msg/Quaternion"](x=v[0], y=v[1], z=v[2], w=v[3]),
            orientation_covariance=np.diag([1e-6] * 3).ravel(),
            angular_velocity=V3(x=v[4], y=v[5], z=v[6]),
            angular_velocity_covariance=np.diag([1e-4] * 3).ravel(),
            linear_acceleration=V3(x=v[7], y=v[8], z=v[9]),
            linear_acceleration_covariance=np.diag([1e-2] * 3).ravel(),
        )
        return serialize(fmt, msg, IMU)
    wrench = t["geometry_msgs/msg/Wrench"](
        force=V3(x=v[0], y=v[1], z=v[2]), torque=V3(x=v[3], y=v[4], z=v[5])
    )
    msg = t[WRENCH](header=_header(ts, ros1, stamp, prefix), wrench=wrench)
    return serialize(fmt, msg, WRENCH)


def write_sensor_bag(
    path: Path,
    fmt: str,
    rec: Recording,
    sensors: Sensors,
    *,
    topics: dict[str, str] | None = None,
    joint_topic: str = "/joint_states",
    log_delay_ns: int = 3_000_000,
) -> Path:
    """A bag of `fmt` with rec's joint states and the sensors' messages, logged in stamp order.

    topics: prefix -> topic, default the contract's (`/l_foot/wrench`, ...).
    """
    ros1 = fmt == "ros1"
    ts = TS1 if ros1 else TS2
    path = Path(str(path) + SUFFIX[fmt])
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    names = {g.prefix: g.topic for g in SENSOR_GROUPS} | (topics or {})
    events: list[tuple[int, int, str, bytes]] = []  # (log time, order, what, raw)
    for i, stamp in enumerate(rec.t_ns):
        raw = js_raw(fmt, int(stamp), rec.names, rec.pos[i], rec.vel[i], rec.eff[i])
        events.append((int(stamp) + log_delay_ns, 0, "js", raw))
    for k, (prefix, (st, vals)) in enumerate(sensors.items()):
        for stamp, v in zip(st, vals, strict=True):
            events.append(
                (int(stamp) + log_delay_ns, k + 1, prefix, sensor_raw(fmt, prefix, stamp, v))
            )
    events.sort(key=lambda e: (e[0], e[1]))
    with writer:
        conns = {"js": writer.add_connection(joint_topic, JS, typestore=ts)}
        for prefix in sensors:
            msgtype = IMU if prefix == "imu" else WRENCH
            conns[prefix] = writer.add_connection(names[prefix], msgtype, typestore=ts)
        for log, _, what, raw in events:
            writer.write(conns[what], log, raw)
    return path
