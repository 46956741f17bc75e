"""Foot force/torque sensors and the pelvis IMU: physically right, noisy as configured."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from trajcheck.core.robot import total_mass
from trajcheck.simulate import RecordingOptions, record
from trajcheck.simulate.gait import ANKLE_HEIGHT
from trajcheck.simulate.sensors import rotate_into

pytestmark = pytest.mark.slow
MG = total_mass() * 9.81  # N, the robot's weight (90.7 kg)
QUIET = RecordingOptions(
    drop_prob=0.0,
    burst_prob=0.0,
    start_offset_max_s=0.0,
    truncate_max_s=0.0,
    imu_orientation_noise=0.0,
    imu_orientation_bias=0.0,
    imu_gyro_noise=0.0,
    imu_gyro_bias=0.0,
    imu_accel_noise=0.0,
    imu_accel_bias=0.0,
    ft_force_noise=0.0,
    ft_force_bias=0.0,
    ft_torque_noise=0.0,
    ft_torque_bias=0.0,
)


def _standing(run) -> slice:
    """Sim steps of the first stand, after the contact transient and before the weight shift
    toward the first stance foot (the lateral ZMP preview starts it ~0.8 s ahead of the first
    step: pelvis y 0.7 mm at 0.7 s, 2.6 mm at 1.0 s, 14 mm at 1.5 s)."""
    return slice(200, round(0.7 / 0.001))


def test_standing_feet_carry_the_weight(sim_run):
    run = sim_run("normal", 0)
    w = run.foot_wrench[_standing(run)]
    total = w[:, :, 2].sum(axis=1)
    assert np.abs(total / MG - 1).max() < 0.02  # every 1 ms step within 2 % of m g
    assert total.mean() == pytest.approx(MG, rel=2e-3)
    share = w[:, 0, 2] / total
    assert np.abs(share - 0.5).max() < 0.1  # feet side by side: about half each
    # Nothing pushes sideways or forward on a standing robot: shear below 1 % of the weight.
    assert np.abs(w[:, :, :2].sum(axis=1)).max() < 0.01 * MG


def test_swing_foot_is_unloaded_and_the_centre_of_pressure_lies_under_the_sole(sim_run):
    run = sim_run("normal", 0)
    w = run.foot_wrench
    fz = w[:, :, 2]
    # Single support somewhere: one foot carries the robot, the other nothing.
    alone = (fz.min(axis=1) < 1.0) & (fz.max(axis=1) > 0.8 * MG)
    assert alone.sum() > 1000  # 3 steps of 0.7 s, at 1 kHz
    # The centre of pressure from the torque about the ankle, at the sole (0.081 m below):
    # tau = p x F with p = (px, py, -h) gives px = (-h Fx - tau_y) / Fz.
    for f in (0, 1):
        loaded = fz[:, f] > 100.0
        px = (-ANKLE_HEIGHT * w[loaded, f, 0] - w[loaded, f, 4]) / fz[loaded, f]
        py = (w[loaded, f, 3] - ANKLE_HEIGHT * w[loaded, f, 1]) / fz[loaded, f]
        assert px.min() > -0.082 - 0.005  # the sole's length: heel
        assert px.max() < 0.178 + 0.005  # toe
        assert np.abs(py).max() < 0.0625 + 0.005  # and its width


def test_imu_reads_gravity_at_rest_and_the_pelvis_motion_while_walking(sim_run):
    run = sim_run("normal", 0)
    rec = record(run, QUIET, np.random.default_rng(0))
    s = rec.sensors
    k = np.round((rec.stamp_ns - rec.truth["sim_start_ns"]) * 1e-6).astype(int)
    still = (k > 200) & (k < 700)  # `_standing`
    np.testing.assert_allclose(s.linear_acceleration[still].mean(axis=0), [0, 0, 9.81], atol=0.05)
    assert np.abs(s.angular_velocity[still]).max() < 0.01
    np.testing.assert_allclose(s.orientation, run.base_quat[k])
    # While walking: the accelerometer, back in the world and less gravity, against the
    # pelvis link origin's acceleration from its positions (20 ms central differences).
    world = Rotation.from_quat(s.orientation).apply(s.linear_acceleration)
    world[:, 2] -= 9.81
    h = 20
    inner = (k > h) & (k < len(run.t) - h)
    pos = run.base_pos
    from_pos = (pos[k[inner] + h] - 2 * pos[k[inner]] + pos[k[inner] - h]) / (h * 0.001) ** 2
    box = np.array([world[max(0, i - h) : i + h].mean(axis=0) for i in np.flatnonzero(inner)])
    x = slice(None), 0
    assert np.corrcoef(box[x], from_pos[x])[0, 1] > 0.9
    # and the gyro in the pelvis frame is the world angular velocity rotated into it.
    np.testing.assert_allclose(
        s.angular_velocity, rotate_into(run.base_quat[k], run.base_ang_vel[k])
    )


def test_noise_and_bias_are_as_configured(sim_run):
    run = sim_run("normal", 0)
    quiet = record(run, QUIET, np.random.default_rng(5)).sensors
    noisy_opts = replace(
        QUIET,
        imu_gyro_noise=0.01,
        imu_gyro_bias=0.002,
        imu_accel_noise=0.2,
        ft_force_noise=2.0,
        ft_force_bias=5.0,
    )
    a = record(run, noisy_opts, np.random.default_rng(5)).sensors
    b = record(run, noisy_opts, np.random.default_rng(6)).sensors
    err = a.angular_velocity - quiet.angular_velocity
    assert err.std(axis=0) == pytest.approx([0.01] * 3, rel=0.05)
    assert np.abs(err.mean(axis=0)).max() < 4 * 0.002 + 0.001  # a per-run bias of that order
    assert (a.linear_acceleration - quiet.linear_acceleration).std() == pytest.approx(0.2, rel=0.05)
    ferr = a.foot_wrench[:, :, :3] - quiet.foot_wrench[:, :, :3]
    assert ferr.std(axis=0).ravel() == pytest.approx([2.0] * 6, rel=0.05)
    bias_a, bias_b = ferr.mean(axis=0), (b.foot_wrench - quiet.foot_wrench)[:, :, :3].mean(axis=0)
    assert np.abs(bias_a - bias_b).max() > 1.0  # the bias is drawn per run
    np.testing.assert_array_equal(a.foot_wrench[:, :, 3:], quiet.foot_wrench[:, :, 3:])
    assert a.variances == (0.0, 0.01**2, 0.2**2)
