"""The structure-of-arrays CoM chain against pytorch-kinematics (float64), on three robots."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet_data
import pytest
import torch

from trajcheck.core.chain import ComChain
from trajcheck.core.errors import KinematicsError
from trajcheck.core.kinematics import CenterOfMass, quat_to_matrix
from trajcheck.core.robot import robot_urdf_path, write_urdf
from trajcheck.core.urdf import parse_urdf
from trajcheck.ingest.profiles import atlas_like_profile

DATA = Path(pybullet_data.getDataPath())
ROBOTS = {
    "atlas_like": (robot_urdf_path(), ("l_foot", "r_foot")),
    "panda": (DATA / "franka_panda" / "panda.urdf", ()),
    "a1": (DATA / "a1" / "a1.urdf", ("FR_toe", "FL_toe", "RR_toe", "RL_toe")),
}


def _inputs(J: int, B: int = 257, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    q, qd = rng.uniform(-1.5, 1.5, (B, J)), rng.normal(0, 2, (B, J))
    pos, quat = rng.normal(0, 1, (B, 3)), rng.normal(0, 1, (B, 4))
    lin, ang = rng.normal(0, 1, (B, 3)), rng.normal(0, 1, (B, 3))
    return q, qd, pos, quat, lin, ang


@pytest.fixture(scope="module", params=list(ROBOTS))
def pair(request: pytest.FixtureRequest) -> tuple[ComChain, CenterOfMass]:
    path, feet = ROBOTS[request.param]
    oracle = CenterOfMass(path, feet=feet, exact=True)
    chain = ComChain(parse_urdf(path.read_text(), str(path)), oracle.joint_names, feet=feet)
    assert chain.com_links == oracle.link_names
    return chain, oracle


def test_world_com_and_velocity_equal_pytorch_kinematics(pair) -> None:
    chain, oracle = pair
    q, qd, pos, quat, lin, ang = _inputs(len(chain.joint_names))
    got_p, got_v = chain.world(q, qd, pos, quat, lin, ang, twist_in_child=False)
    want_p = oracle.position(q, pos, quat).numpy()
    want_v = oracle.velocity(q, qd, pos, quat, lin, ang).numpy()
    assert np.abs(got_p - want_p).max() < 1e-9
    assert np.abs(got_v - want_v).max() < 1e-9


def test_a_twist_in_the_root_frame_is_rotated_into_the_world(pair) -> None:
    chain, oracle = pair
    q, qd, pos, quat, lin, ang = _inputs(len(chain.joint_names), seed=1)
    Rw = quat_to_matrix(torch.from_numpy(quat)).numpy()
    lin_w, ang_w = np.einsum("bij,bj->bi", Rw, lin), np.einsum("bij,bj->bi", Rw, ang)
    _, got_v = chain.world(q, qd, pos, quat, lin, ang, twist_in_child=True)
    want_v = oracle.velocity(q, qd, pos, quat, lin_w, ang_w).numpy()
    assert np.abs(got_v - want_v).max() < 1e-9


def test_stance_foot_com_and_velocity_equal_pytorch_kinematics(pair) -> None:
    chain, oracle = pair
    q, qd, *_ = _inputs(len(chain.joint_names), seed=2)
    if not chain.feet:
        with pytest.raises(KinematicsError, match="no feet"):
            chain.stance(q, qd)
        return
    got_p, got_v = chain.stance(q, qd)
    qt, qdt = torch.from_numpy(q), torch.from_numpy(qd)
    want_p, want_v = torch.func.jvp(oracle.position_in_stance_foot, (qt,), (qdt,))
    assert np.abs(got_p - want_p.numpy()).max() < 1e-9
    assert np.abs(got_v - want_v.numpy()).max() < 1e-9


def test_missing_inputs_give_missing_rows_only(pair) -> None:
    chain, _ = pair
    q, qd, pos, quat, lin, ang = _inputs(len(chain.joint_names), B=5, seed=3)
    q[1, 0], qd[2, 0], pos[3, 1], lin[4, 2] = np.nan, np.nan, np.nan, np.nan
    p, v = chain.world(q, qd, pos, quat, lin, ang)
    assert np.isnan(p).any(axis=1).tolist() == [False, True, False, True, False]
    assert np.isnan(v).any(axis=1).tolist() == [False, True, True, True, True]
    assert np.isfinite(p[[0, 2, 4]]).all()


def test_the_simulators_robot_is_a_profile_like_any_other() -> None:
    profile = atlas_like_profile()
    assert profile.urdf == robot_urdf_path().read_text()
    assert profile.feet == ("l_foot", "r_foot")
    assert profile.has_com
    assert profile.limits["l_leg_kny"].upper == pytest.approx(2.45)


def test_the_shipped_profile_is_what_the_table_generates(tmp_path: Path) -> None:
    fresh = write_urdf(tmp_path / "atlas_like.urdf").with_suffix(".toml")
    assert fresh.read_text() == robot_urdf_path().with_suffix(".toml").read_text()
