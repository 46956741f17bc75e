"""CenterOfMass against PyBullet's own link CoMs, batching, NaN rows, velocities."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trajcheck.simulate import CenterOfMass, KinematicsError
from trajcheck.simulate.world import World


@pytest.fixture(scope="module")
def com() -> CenterOfMass:
    return CenterOfMass()


def _pybullet_com(world: World) -> np.ndarray:
    pos, mass = world.link_com_positions()
    return mass @ pos / mass.sum()


def test_matches_pybullet_over_a_recorded_run(com, sim_run):
    run = sim_run("normal", 0)
    rows = np.arange(0, len(run.t), 97)  # every 97th sample of the whole walk
    world = World(0.88)
    try:
        expected = []
        for k in rows:
            # Put PyBullet in the recorded state: joints and the free base's pose.
            world.reset(run.q[k], run.base_pos[k], run.base_quat[k])
            expected.append(_pybullet_com(world))
    finally:
        world.close()
    got = com.position(run.q[rows], run.base_pos[rows], run.base_quat[rows]).numpy()
    assert np.abs(got - np.asarray(expected)).max() < 1e-6


def test_batched_equals_one_at_a_time(com, rng):
    q = rng.uniform(-0.4, 0.4, (7, 28))
    pos = rng.normal(0, 1, (7, 3))
    quat = rng.normal(0, 1, (7, 4))
    batch = com.position(q, pos, quat)
    single = torch.cat([com.position(q[i], pos[i], quat[i]) for i in range(7)])
    torch.testing.assert_close(batch, single, rtol=0, atol=1e-12)


def test_nan_rows_give_nan_rows_only(com, rng):
    q = rng.uniform(-0.4, 0.4, (4, 28))
    q[1, 5] = np.nan
    out = com.position(q).numpy()
    assert np.isnan(out[1]).all()
    assert np.isfinite(out[[0, 2, 3]]).all()
    qd = np.ones((4, 28))
    pose = np.zeros((4, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))
    v = com.velocity(q, qd, *pose, np.zeros((4, 3)), np.zeros((4, 3))).numpy()
    assert np.isnan(v[1]).all()
    assert np.isfinite(v[[0, 2, 3]]).all()


def test_velocity_is_the_derivative_of_position(com, rng):
    q = rng.uniform(-0.4, 0.4, (3, 28))
    qd = rng.normal(0, 1, (3, 28))
    pos = rng.normal(0, 1, (3, 3))
    axis = rng.normal(0, 1, (3, 3))
    quat = np.concatenate([np.sin(0.2) * axis / np.linalg.norm(axis, axis=1)[:, None],
                           np.full((3, 1), np.cos(0.2))], axis=1)  # fmt: skip
    v_lin = rng.normal(0, 1, (3, 3))
    w = rng.normal(0, 1, (3, 3))
    v = com.velocity(q, qd, pos, quat, v_lin, w).numpy()
    h = 1e-6

    def rotate(quat, w, h):
        # quat advanced by angular velocity w (world frame) for h seconds.
        dq = np.concatenate([0.5 * w * h, np.ones((len(w), 1))], axis=1)
        x1, y1, z1, w1 = dq.T
        x2, y2, z2, w2 = quat.T
        return np.stack([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                         w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                         w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                         w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2], axis=1)  # fmt: skip

    plus = com.position(q + h * qd, pos + h * v_lin, rotate(quat, w, h)).numpy()
    minus = com.position(q - h * qd, pos - h * v_lin, rotate(quat, w, -h)).numpy()
    np.testing.assert_allclose(v, (plus - minus) / (2 * h), atol=1e-6)


def test_stance_foot_frame_at_the_standing_pose(com, sim_run):
    run = sim_run("normal", 0)
    c = com.position_in_stance_foot(run.q[:1]).numpy()[0]
    # Standing on flat feet: the CoM is above the ankle, ahead of it by a few cm.
    assert 0.75 < c[2] < 0.85
    assert 0.0 < c[0] < 0.1


def test_bad_shapes_are_named(com):
    with pytest.raises(KinematicsError, match=r"q has shape \(3, 5\), expected \(B, 28\)"):
        com.position(np.zeros((3, 5)))
    with pytest.raises(KinematicsError, match="give both base_pos and base_quat"):
        com.position(np.zeros((3, 28)), base_pos=np.zeros((3, 3)))
    with pytest.raises(KinematicsError, match="q has 3 rows but base_pos has 2"):
        com.position(np.zeros((3, 28)), np.zeros((2, 3)), np.zeros((2, 4)))


def test_unreadable_robot_file_is_named(tmp_path):
    with pytest.raises(KinematicsError, match=r"missing\.urdf: cannot read"):
        CenterOfMass(tmp_path / "missing.urdf")
