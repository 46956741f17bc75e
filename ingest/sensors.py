"""Sensor channels (foot wrenches, pelvis IMU): names, cleaning, alignment to joint-state times.

The sensor contract (docs/reference.md, lake schema): `/l_foot/wrench` and `/r_foot/wrench`
(geometry_msgs/WrenchStamped) become `l_foot.force.x` ... `r_foot.torque.z`, `/imu`
(sensor_msgs/Imu) becomes `imu.orientation.x|y|z|w`, `imu.angular_velocity.x|y|z` and
`imu.linear_acceleration.x|y|z`, after the joints and `com.*`.

A bag's sensors are stamped on their own: each is aligned to the joint-state times by linear
interpolation between its two samples around a joint time, when they are at most
`MAX_GAP_INTERVALS` of the sensor's median sample interval apart (the same stamp gives the
sample itself); otherwise the value is missing (NaN, null in the lake). The orientation
quaternion is interpolated component-wise on the shorter arc and renormalised.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from trajcheck.ingest.clean import missing_mask

WRENCH_FIELDS: tuple[str, ...] = (
    "force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z",
)  # fmt: skip
IMU_FIELDS: tuple[str, ...] = (
    "orientation.x", "orientation.y", "orientation.z", "orientation.w",
    "angular_velocity.x", "angular_velocity.y", "angular_velocity.z",
    "linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z",
)  # fmt: skip

#: |value| above which a sensor value is taken as damaged, per field (N, N m, quaternion
#: component, rad/s, m/s^2). Generous: a real humanoid stays far below.
_LIMITS = {"force": 1e6, "torque": 1e6, "orientation": 1.5, "angular_velocity": 1e4}
_LIMITS["linear_acceleration"] = 1e5

#: Interpolate across at most this many median sensor intervals; a longer gap gives NaN.
MAX_GAP_INTERVALS = 2.0


@dataclass(frozen=True)
class SensorGroup:
    """One sensor: its channel prefix, its default topic, its fields and its message types."""

    prefix: str
    topic: str
    fields: tuple[str, ...]
    msgtypes: frozenset[str]

    @property
    def channels(self) -> list[str]:
        """`<prefix>.<field>` for each field, in lake order."""
        return [f"{self.prefix}.{f}" for f in self.fields]


WRENCH_TYPES = frozenset({"geometry_msgs/msg/WrenchStamped", "geometry_msgs/WrenchStamped"})
IMU_TYPES = frozenset({"sensor_msgs/msg/Imu", "sensor_msgs/Imu"})

#: The sensors of the contract, in lake order.
SENSOR_GROUPS: tuple[SensorGroup, ...] = (
    SensorGroup("l_foot", "/l_foot/wrench", WRENCH_FIELDS, WRENCH_TYPES),
    SensorGroup("r_foot", "/r_foot/wrench", WRENCH_FIELDS, WRENCH_TYPES),
    SensorGroup("imu", "/imu", IMU_FIELDS, IMU_TYPES),
)
#: Every sensor channel, in lake order.
SENSOR_CHANNELS: tuple[str, ...] = tuple(c for g in SENSOR_GROUPS for c in g.channels)


def sensor_group(prefix: str) -> SensorGroup:
    """The group of `prefix` (l_foot, r_foot or imu); KeyError otherwise."""
    return next(g for g in SENSOR_GROUPS if g.prefix == prefix)


def limits(channels: list[str]) -> np.ndarray:
    """(S,) implausibility limit of each sensor channel (see `_LIMITS`)."""
    return np.array([_LIMITS[c.split(".")[1]] for c in channels])


def null_invalid_sensors(
    values: np.ndarray, channels: list[str], counts: Counter[str]
) -> np.ndarray:
    """`values` (K, S) of `channels` with non-finite and implausibly large values made NaN,
    counted as `sensor_nonfinite_nulled` / `sensor_implausible_nulled`. Values missing from
    the source (`clean.MISSING`) stay missing and are not counted."""
    if values.size == 0:
        return values
    nonfinite = np.isinf(values) | (np.isnan(values) & ~missing_mask(values))
    huge = np.isfinite(values) & (np.abs(values) > limits(channels))
    if not (nonfinite.any() or huge.any()):
        return values
    counts["sensor_nonfinite_nulled"] += int(nonfinite.sum())
    counts["sensor_implausible_nulled"] += int(huge.sum())
    return np.where(nonfinite | huge, np.nan, values)


class SensorTrack:
    """One sensor's cleaned samples, buffered until the joint-state samples they align to.

    group: which sensor; `add` takes decoded samples in any order, `align` gives the values at
    joint times, `trim` forgets samples no later joint time can need.
    """

    def __init__(self, group: SensorGroup) -> None:
        self.group = group
        self.t = np.empty(0, np.int64)
        self.v = np.empty((0, len(group.fields)))
        self.latest: int | None = None  # newest stamp seen so far
        self.conflicts = 0  # samples dropped: same stamp as an earlier one, other values

    def add(self, t_ns: np.ndarray, values: np.ndarray, counts: Counter[str]) -> None:
        """Buffer samples t_ns (K,) int64 ns, values (K, F); cleaned here (counted in counts)."""
        if t_ns.size == 0:
            return
        values = null_invalid_sensors(values, self.group.channels, counts)
        self.t = np.concatenate([self.t, t_ns])
        self.v = np.concatenate([self.v, values])
        top = int(t_ns.max())
        self.latest = top if self.latest is None else max(self.latest, top)
        order = np.argsort(self.t, kind="stable")
        self.t, self.v = self.t[order], self.v[order]
        same = np.flatnonzero(self.t[1:] == self.t[:-1]) + 1
        if same.size:  # the first sample of a stamp is kept
            differs = ~np.all((self.v[same] == self.v[same - 1]) | np.isnan(self.v[same]), axis=1)
            counts[f"{self.group.prefix}_conflicting_duplicate_dropped"] += int(differs.sum())
            counts[f"{self.group.prefix}_duplicates_dropped"] += int((~differs).sum())
            keep = np.ones(self.t.size, bool)
            keep[same] = False
            self.t, self.v = self.t[keep], self.v[keep]

    def interval_ns(self) -> float | None:
        """Median interval between the buffered samples, ns (None with fewer than 2)."""
        return float(np.median(np.diff(self.t))) if self.t.size >= 2 else None

    def align(self, t_ns: np.ndarray) -> np.ndarray:
        """(K, F) values at the joint times t_ns (K,); NaN where no sample is close enough."""
        return align(self.t, self.v, t_ns, quaternion=self.group.prefix == "imu")

    def trim(self, before_ns: int) -> None:
        """Forget samples older than the last one at or before `before_ns`."""
        i = max(int(np.searchsorted(self.t, before_ns, side="right")) - 1, 0)
        self.t, self.v = self.t[i:], self.v[i:]


def align(ts: np.ndarray, vs: np.ndarray, t_ns: np.ndarray, *, quaternion: bool) -> np.ndarray:
    """Sensor samples ts (M,) sorted unique int64 ns, vs (M, F) at the times t_ns (K,).

    The value of a sample with the same stamp, else the linear interpolation between the
    samples before and after when they are at most MAX_GAP_INTERVALS median intervals apart,
    else NaN. quaternion: columns 0-3 are a unit quaternion (interpolated on the shorter arc
    and renormalised).
    """
    out = np.full((t_ns.size, vs.shape[1]), np.nan)
    if ts.size == 0 or t_ns.size == 0:
        return out
    hi = np.searchsorted(ts, t_ns, side="left")
    exact = (hi < ts.size) & (ts[np.minimum(hi, ts.size - 1)] == t_ns)
    out[exact] = vs[hi[exact]]
    if ts.size < 2:
        return out
    gap = MAX_GAP_INTERVALS * float(np.median(np.diff(ts)))
    inner = ~exact & (hi > 0) & (hi < ts.size)
    lo_i, hi_i = hi[inner] - 1, hi[inner]
    span = (ts[hi_i] - ts[lo_i]).astype(np.float64)
    near = span <= gap
    lo_i, hi_i, span = lo_i[near], hi_i[near], span[near]
    rows = np.flatnonzero(inner)[near]
    w = ((t_ns[rows] - ts[lo_i]).astype(np.float64) / span)[:, None]
    a, b = vs[lo_i], vs[hi_i].copy()
    if quaternion:
        flip = np.sum(a[:, :4] * b[:, :4], axis=1) < 0  # q and -q are one rotation
        b[flip, :4] *= -1
    v = a + w * (b - a)
    if quaternion:
        with np.errstate(invalid="ignore", divide="ignore"):  # a zero quaternion stays NaN
            v[:, :4] /= np.linalg.norm(v[:, :4], axis=1, keepdims=True)
    out[rows] = v
    return out
