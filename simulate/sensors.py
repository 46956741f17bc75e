"""The sensors a real humanoid logs besides its joints: foot force/torque and a pelvis IMU.

Truth comes from the physics (SENSORS.md, docs/reference.md "Sensors"):

- foot wrench: the force (N) and torque (N m) the ground and every other body exert on each
  foot, summed over PyBullet's contact points (normal plus both friction components), taken
  about the ankle joint origin and expressed in the foot link frame, as Atlas's ankle
  force/torque sensors report it. The contact sum, not `enableJointForceTorqueSensor` on the
  ankle joint: the joint's reaction leaves out the foot's own weight (1.63 kg each, 3.6 % of the
  robot), so a standing robot's two readings would not add up to m g.
- IMU at the pelvis link's centre of mass, axes of the pelvis frame: orientation (world <-
  pelvis), angular velocity in the pelvis frame, and specific force (acceleration minus
  gravity: +9.81 m/s^2 up at rest) in the pelvis frame. The acceleration is the mean over the
  logging interval (the velocity difference across it), as an accelerometer's anti-alias
  filter delivers; the wrench is averaged over the interval too.

The recorder adds per-run bias (drawn once) and per-sample white noise (`add_noise`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "GRAVITY",
    "Sensors",
    "add_noise",
    "contact_sums",
    "foot_wrench",
    "imu_readings",
    "interval_mean",
    "rotate_into",
]

GRAVITY = 9.81  # m/s^2, as the simulated world's (world.World sets -9.81 along z)


@dataclass
class Sensors:
    """Sensor readings at M samples.

    foot_wrench: (M, 2, 6) left, right: force x, y, z (N), torque x, y, z (N m), foot frame,
    about the ankle; orientation: (M, 4) xyzw world <- pelvis; angular_velocity: (M, 3) rad/s,
    pelvis frame; linear_acceleration: (M, 3) m/s^2 specific force, pelvis frame; variances:
    (3,) the white-noise variances of orientation (rad^2), angular velocity ((rad/s)^2) and
    linear acceleration ((m/s^2)^2), for the Imu message's covariances.
    """

    foot_wrench: np.ndarray
    orientation: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray
    variances: tuple[float, float, float] = (0.0, 0.0, 0.0)


def rotate_into(quat: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """R(quat)^T vec: world vectors (M, 3) expressed in the frames of quat (M, 4) xyzw."""
    return Rotation.from_quat(quat).inv().apply(vec)


def contact_sums(points: tuple) -> tuple[float, ...]:
    """Sums over PyBullet contact points (getContactPoints with bodyA = the robot): (normal
    force N, force x, y, z N on the robot, moment x, y, z N m about the world origin).

    Each point's force on A is normalForce n + f1 d1 + f2 d2 (n: contactNormalOnB, toward A);
    it acts at positionOnB. Plain floats: this runs twice per physics step.
    """
    fn = fx = fy = fz = mx = my = mz = 0.0
    for cp in points:
        px, py, pz = cp[6]
        n, a = cp[7], cp[9]
        d1, b = cp[11], cp[10]
        d2, c = cp[13], cp[12]
        f0 = a * n[0] + b * d1[0] + c * d2[0]
        f1 = a * n[1] + b * d1[1] + c * d2[1]
        f2 = a * n[2] + b * d1[2] + c * d2[2]
        fn += a
        fx += f0
        fy += f1
        fz += f2
        mx += py * f2 - pz * f1
        my += pz * f0 - px * f2
        mz += px * f1 - py * f0
    return fn, fx, fy, fz, mx, my, mz


def foot_wrench(
    force: np.ndarray, moment_origin: np.ndarray, ankle_pos: np.ndarray, ankle_quat: np.ndarray
) -> np.ndarray:
    """Wrenches (T, 6) about the ankle in the foot frame.

    force: (T, 3) N world; moment_origin: (T, 3) N m about the world origin; ankle_pos (T, 3) m
    and ankle_quat (T, 4) xyzw: the foot link frame (its origin is the ankle joint's).
    """
    moment = moment_origin - np.cross(ankle_pos, force)
    return np.concatenate([rotate_into(ankle_quat, force), rotate_into(ankle_quat, moment)], axis=1)


def interval_mean(x: np.ndarray, idx: np.ndarray, n: int) -> np.ndarray:
    """Mean of x (T, ...) over the n samples ending at each idx (M,) (fewer at the start)."""
    c = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(x, axis=0)])
    lo = np.maximum(idx + 1 - n, 0)
    count = (idx + 1 - lo).reshape(-1, *([1] * (x.ndim - 1)))
    return (c[idx + 1] - c[lo]) / count


def imu_readings(
    quat: np.ndarray, lin_vel: np.ndarray, ang_vel: np.ndarray, idx: np.ndarray, n: int, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free IMU (orientation (M, 4), angular velocity (M, 3), specific force (M, 3)) at
    sim steps idx (M,) of a run sampled every dt s: quat (T, 4) xyzw, lin_vel (T, 3) m/s and
    ang_vel (T, 3) rad/s of the pelvis in the world; n: sim steps per logging interval."""
    back = np.maximum(idx - n, 0)
    span = np.maximum(idx - back, 1)[:, None] * dt
    acc = (lin_vel[idx] - lin_vel[back]) / span
    acc[:, 2] += GRAVITY
    q = quat[idx]
    return q.copy(), rotate_into(q, ang_vel[idx]), rotate_into(q, acc)


def add_noise(
    truth: Sensors,
    rng: np.random.Generator,
    *,
    orientation: tuple[float, float],
    gyro: tuple[float, float],
    accel: tuple[float, float],
    force: tuple[float, float],
    torque: tuple[float, float],
) -> Sensors:
    """`truth` with a per-run bias (drawn once per axis) and white noise per sample: each
    argument is (noise std, bias std) in the reading's unit (rad, rad/s, m/s^2, N, N m); the
    orientation's error is a small rotation in the pelvis frame. Draws in a fixed order."""
    M = len(truth.orientation)

    def err(shape: tuple[int, ...], std: tuple[float, float]) -> np.ndarray:
        bias = rng.normal(0.0, std[1], shape[1:])
        return bias + rng.normal(0.0, std[0], shape)

    wrench = truth.foot_wrench.copy()
    wrench[:, :, :3] += err((M, 2, 3), force)
    wrench[:, :, 3:] += err((M, 2, 3), torque)
    turn = Rotation.from_rotvec(err((M, 3), orientation))
    quat = (Rotation.from_quat(truth.orientation) * turn).as_quat()
    quat *= np.where(np.sum(quat * truth.orientation, axis=1) < 0, -1.0, 1.0)[:, None]
    gyro_r = truth.angular_velocity + err((M, 3), gyro)
    accel_r = truth.linear_acceleration + err((M, 3), accel)
    variances = (orientation[0] ** 2, gyro[0] ** 2, accel[0] ** 2)
    return Sensors(wrench, quat, gyro_r, accel_r, variances)
