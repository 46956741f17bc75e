"""Channel names of the lake and the layout of one decoded piece of a run."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Per-joint fields, in column order, with their units.
FIELDS: tuple[str, ...] = ("position", "velocity", "effort")  # rad, rad/s, N m
#: Derived centre-of-mass channels (m, m/s), after the joint channels.
COM_CHANNELS: tuple[str, ...] = ("com.x", "com.y", "com.z", "com.vx", "com.vy", "com.vz")
#: Base (odometry) values carried alongside the joints, never written to the lake.
BASE_FIELDS: tuple[str, ...] = (
    "position.x", "position.y", "position.z",
    "orientation.x", "orientation.y", "orientation.z", "orientation.w",
    "linear_velocity.x", "linear_velocity.y", "linear_velocity.z",
    "angular_velocity.x", "angular_velocity.y", "angular_velocity.z",
)  # fmt: skip


def joint_channels(joint_names: tuple[str, ...]) -> list[str]:
    """`<joint>.<field>` for every joint, joint-major: j0.position, j0.velocity, j0.effort, ..."""
    return [f"{j}.{f}" for j in joint_names for f in FIELDS]


def lake_channels(
    joint_names: tuple[str, ...], *, com: bool, sensors: list[str] | tuple[str, ...] = ()
) -> list[str]:
    """Every channel column of a run, in lake order: canonical joints, com.*, then the
    sensor channels the run has (`sensors.SENSOR_CHANNELS` order)."""
    return joint_channels(joint_names) + (list(COM_CHANNELS) if com else []) + list(sensors)


@dataclass
class Piece:
    """A stretch of one run's samples, as decoded (not yet sorted or cleaned).

    t_ns: (K,) int64 timestamps, ns.
    joints: (K, J, 3) float64 position (rad), velocity (rad/s), effort (N m); NaN = missing.
    base: (K, 13) float64 base pose and twist (see BASE_FIELDS) or None when the source has
        no base pose; NaN rows where a sample has none.
    twist_in_child: the twist is in the pelvis frame (ROS odometry, REP 105) rather than the
        world frame (the simulator's Parquet base columns).
    sensors: (K, S) float64 sensor values at the samples' times, in the run's sensor channel
        order (see `trajcheck.ingest.sensors`), or None when the run has no sensor; NaN = none.
    """

    t_ns: np.ndarray
    joints: np.ndarray
    base: np.ndarray | None = None
    twist_in_child: bool = True
    sensors: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def take(self, idx: np.ndarray) -> Piece:
        """The rows `idx`, in that order."""
        base = None if self.base is None else self.base[idx]
        sensors = None if self.sensors is None else self.sensors[idx]
        return Piece(self.t_ns[idx], self.joints[idx], base, self.twist_in_child, sensors)

    def flat(self) -> np.ndarray:
        """(K, 3J) joint values in `joint_channels` order."""
        return self.joints.reshape(len(self), -1)
