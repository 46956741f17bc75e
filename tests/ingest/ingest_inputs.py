"""Inputs for the ingest tests, built in tmp_path with rosbags' own writers and pyarrow."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from trajcheck.core.robot import JOINT_NAMES

TS1 = get_typestore(Stores.ROS1_NOETIC)
TS2 = get_typestore(Stores.ROS2_HUMBLE)
JS = "sensor_msgs/msg/JointState"
ODOM = "nav_msgs/msg/Odometry"
STRING = "std_msgs/msg/String"
FORMATS = ("ros1", "ros2-sqlite3", "ros2-mcap")
SUFFIX = {"ros1": ".bag", "ros2-sqlite3": "", "ros2-mcap": ""}


@dataclass
class Recording:
    """What a test bag holds; the arrays are the truth the lake must reproduce.

    t_ns: (N,) stamps, ns; pos, vel, eff: (N, J) in `names` order; base: (N, 13) or None.
    """

    t_ns: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    eff: np.ndarray
    names: tuple[str, ...] = JOINT_NAMES
    base: np.ndarray | None = None
    truth: dict | None = None
    log_delay_ns: int = 3_000_000
    permute: bool = True
    seed: int = 7


def make_recording(
    n: int = 200,
    rate_hz: float = 500.0,
    *,
    seed: int = 1,
    base: bool = True,
    names: tuple[str, ...] = JOINT_NAMES,
    t0_ns: int = 1_700_000_000_000_000_000,
) -> Recording:
    rng = np.random.default_rng(seed)
    J = len(names)
    jitter = rng.integers(-50_000, 50_000, n)
    t_ns = t0_ns + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64) + jitter
    tt = (t_ns - t0_ns) * 1e-9
    pos = 0.2 * np.sin(2 * np.pi * 0.5 * tt[:, None] + np.arange(J)[None, :])
    vel = 0.2 * np.pi * np.cos(2 * np.pi * 0.5 * tt[:, None] + np.arange(J)[None, :])
    eff = rng.normal(0, 10, (n, J))
    b = None
    if base:
        b = np.zeros((n, 13))
        b[:, 0] = 0.1 * tt
        b[:, 2] = 0.85
        b[:, 6] = 1.0
        b[:, 7] = 0.1
    return Recording(t_ns, pos, vel, eff, names, b, None)


def _js_msg(ts, ros1: bool, stamp: int, names, pos, vel, eff):  # type: ignore[no-untyped-def]
    T = ts.types["builtin_interfaces/msg/Time"]
    H = ts.types["std_msgs/msg/Header"]
    sec, nsec = divmod(int(stamp), 1_000_000_000)
    hdr = (
        H(seq=0, stamp=T(sec=sec, nanosec=nsec), frame_id="")
        if ros1
        else H(stamp=T(sec=sec, nanosec=nsec), frame_id="")
    )
    return ts.types[JS](header=hdr, name=list(names), position=pos, velocity=vel, effort=eff)


def _odom_msg(ts, ros1: bool, stamp: int, v: np.ndarray):  # type: ignore[no-untyped-def]
    t = ts.types
    sec, nsec = divmod(int(stamp), 1_000_000_000)
    T, H = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
    hdr = (
        H(seq=0, stamp=T(sec=sec, nanosec=nsec), frame_id="world")
        if ros1
        else H(stamp=T(sec=sec, nanosec=nsec), frame_id="world")
    )
    P, Q, V3 = (
        t["geometry_msgs/msg/Point"],
        t["geometry_msgs/msg/Quaternion"],
        t["geometry_msgs/msg/Vector3"],
    )
    pose = t["geometry_msgs/msg/PoseWithCovariance"](
        pose=t["geometry_msgs/msg/Pose"](
            position=P(x=v[0], y=v[1], z=v[2]), orientation=Q(x=v[3], y=v[4], z=v[5], w=v[6])
        ),
        covariance=np.zeros(36),
    )
    twist = t["geometry_msgs/msg/TwistWithCovariance"](
        twist=t["geometry_msgs/msg/Twist"](
            linear=V3(x=v[7], y=v[8], z=v[9]), angular=V3(x=v[10], y=v[11], z=v[12])
        ),
        covariance=np.zeros(36),
    )
    return t[ODOM](header=hdr, child_frame_id="pelvis", pose=pose, twist=twist)


def serialize(fmt: str, msg, msgtype: str) -> bytes:  # type: ignore[no-untyped-def]
    if fmt == "ros1":
        return bytes(TS1.serialize_ros1(msg, msgtype))
    return bytes(TS2.serialize_cdr(msg, msgtype))


def js_raw(fmt: str, stamp: int, names, pos, vel, eff) -> bytes:  # type: ignore[no-untyped-def]
    ts = TS1 if fmt == "ros1" else TS2
    msg = _js_msg(
        ts,
        fmt == "ros1",
        stamp,
        names,
        np.asarray(pos, float),
        np.asarray(vel, float),
        np.asarray(eff, float),
    )
    return serialize(fmt, msg, JS)


def write_bag(
    path: Path, fmt: str, rec: Recording, *, raws: list[tuple[int, bytes]] | None = None
) -> Path:
    """Write `rec` as a bag of `fmt` at `path` (+ suffix); `raws` replaces the JointState bytes."""
    ros1 = fmt == "ros1"
    ts = TS1 if ros1 else TS2
    path = Path(str(path) + SUFFIX[fmt])
    rng = np.random.default_rng(rec.seed)
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        if rec.truth is not None and not ros1:
            writer.set_custom_data("trajcheck.truth", json.dumps(rec.truth))
        js = writer.add_connection("/joint_states", JS, typestore=ts)
        od = (
            writer.add_connection("/base/odom", ODOM, typestore=ts)
            if rec.base is not None
            else None
        )
        if rec.truth is not None:
            tr = writer.add_connection("/trajcheck/ground_truth", STRING, typestore=ts)
            writer.write(
                tr,
                int(rec.t_ns[0]) + rec.log_delay_ns - 1,
                serialize(fmt, ts.types[STRING](data=json.dumps(rec.truth)), STRING),
            )
        if raws is not None:
            for log, raw in raws:
                writer.write(js, log, raw)
            return path
        J = len(rec.names)
        for i, stamp in enumerate(rec.t_ns):
            order = rng.permutation(J) if rec.permute else np.arange(J)
            log = int(stamp) + rec.log_delay_ns
            raw = js_raw(
                fmt,
                int(stamp),
                [rec.names[k] for k in order],
                rec.pos[i, order],
                rec.vel[i, order],
                rec.eff[i, order],
            )
            writer.write(js, log, raw)
            if od is not None:
                writer.write(
                    od,
                    log + 1000,
                    serialize(fmt, _odom_msg(ts, ros1, int(stamp), rec.base[i]), ODOM),
                )
    return path


def write_wide_parquet(path: Path, rec: Recording, *, truth: dict | None = None) -> Path:
    """The simulator's wide layout (t_ns, t, <joint>.<field>, base.*)."""
    cols: dict[str, np.ndarray] = {"t_ns": rec.t_ns, "t": rec.t_ns * 1e-9}
    for j, name in enumerate(rec.names):
        cols[f"{name}.position"] = rec.pos[:, j]
        cols[f"{name}.velocity"] = rec.vel[:, j]
        cols[f"{name}.effort"] = rec.eff[:, j]
    if rec.base is not None:
        from trajcheck.ingest.channels import BASE_FIELDS

        for k, b in enumerate(BASE_FIELDS):
            cols[f"base.{b}"] = rec.base[:, k]
    table = pa.table(cols)
    if truth is not None:
        table = table.replace_schema_metadata({"trajcheck.truth": json.dumps(truth)})
    pq.write_table(table, path)
    return path


def lake_digest(lake: Path) -> dict[str, str]:
    """Every entry under `lake`: relative path -> sha256 of a file's bytes, or "dir"."""
    import hashlib

    out: dict[str, str] = {}
    for p in sorted(lake.rglob("*")):
        rel = str(p.relative_to(lake))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


#: Run a command without root's permission overrides, so that file modes apply (None: cannot).
def unprivileged_prefix() -> list[str] | None:
    """[] for a normal user; `setpriv` dropping DAC overrides for root; None if neither works."""
    import os
    import shutil
    import subprocess

    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        return None
    prefix = [setpriv, "--bounding-set=-dac_override,-dac_read_search"]
    probe = subprocess.run([*prefix, "true"], capture_output=True, check=False)
    return prefix if probe.returncode == 0 else None


def write_long_parquet(
    path: Path,
    recs: dict[str, Recording],
    *,
    order: str = "time",
    row_group_size: int | None = None,
) -> Path:
    """Runs `recs` (run key -> recording) in the long layout (run, t_ns, joint, position,
    velocity, effort): one row per joint and sample.

    order: "time" (each run's rows by sample, then joint; runs interleaved sample by sample),
    "run" (one run after the other) or "joint" (each run's rows joint by joint, as
    `DataFrame.melt` leaves them).
    """
    parts = []
    for key, rec in recs.items():
        n, J = rec.pos.shape
        if order == "joint":
            s, j = np.repeat(np.arange(n)[None, :], J, 0).ravel(), np.repeat(np.arange(J), n)
        else:
            s, j = np.repeat(np.arange(n), J), np.tile(np.arange(J), n)
        parts.append(
            {
                "run": np.full(s.size, key, dtype=object),
                "t_ns": rec.t_ns[s],
                "joint": np.asarray(rec.names, dtype=object)[j],
                "position": rec.pos[s, j],
                "velocity": rec.vel[s, j],
                "effort": rec.eff[s, j],
                "_sample": s,
            }
        )
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    if order == "time" and len(parts) > 1:
        keep = np.argsort(cols["_sample"], kind="stable")  # interleave the runs
        cols = {k: v[keep] for k, v in cols.items()}
    del cols["_sample"]
    table = pa.table({k: pa.array(v) for k, v in cols.items()})
    pq.write_table(table, path, row_group_size=row_group_size)
    return path
