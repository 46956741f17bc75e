"""The robot description: generated from the table, committed, and carrying the paper's numbers."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pybullet
import pytest
from pybullet_utils import bullet_client

from trajcheck.core.robot import joint, total_mass, urdf_text, write_urdf
from trajcheck.simulate import JOINT_NAMES, LINK_NAMES, robot_urdf_path


def test_committed_urdf_is_regenerated_identically(tmp_path):
    assert robot_urdf_path().read_text(encoding="utf-8") == urdf_text()
    fresh = write_urdf(tmp_path / "atlas_like.urdf")
    assert fresh.read_bytes() == robot_urdf_path().read_bytes()


def test_urdf_carries_the_papers_numbers():
    root = ET.fromstring(robot_urdf_path().read_text(encoding="utf-8"))
    links = {lk.get("name"): lk for lk in root.findall("link")}
    joints = {j.get("name"): j for j in root.findall("joint")}
    assert float(links["l_lleg"].find("inertial/mass").get("value")) == 4.367
    knee = joints["l_leg_kny"].find("dynamics")
    assert float(knee.get("damping")) == 1.0
    assert float(knee.get("friction")) == 0.0
    assert len(joints) == 28
    assert len(links) == 29  # a tree: the pelvis plus one child link per joint
    assert set(joints) == set(JOINT_NAMES)
    assert set(links) == set(LINK_NAMES)
    # Every link that can touch the ground has a primitive shape; no meshes anywhere.
    assert root.find(".//mesh") is None
    assert links["l_foot"].find("collision/geometry/box").get("size") == "0.26 0.125 0.05"


def test_right_side_mirrors_the_left():
    assert (joint("r_leg_hpz").lower, joint("r_leg_hpz").upper) == (-1.14, 0.32)
    assert (joint("r_leg_hpx").lower, joint("r_leg_hpx").upper) == (-0.495, 0.47)
    assert joint("r_leg_kny").xyz == (-0.05, 0.0, -0.374)
    assert joint("r_leg_hpz").xyz == (0.0, -0.089, 0.0)
    assert joint("r_arm_shy").axis == (0.0, 0.5, -0.866025)


def test_mass_matches_atlas_v1():
    # The first DRC Atlas model: 89.2 kg without the head, about 90.7 kg with it.
    assert total_mass() == pytest.approx(90.7, abs=0.05)


def test_pybullet_loads_the_planar_model(tmp_path):
    client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        path = tmp_path / "planar.urdf"
        path.write_text(urdf_text(planar_base=True, pelvis_height=0.88), encoding="utf-8")
        robot = client.loadURDF(str(path), useFixedBase=True)
        kinds = [client.getJointInfo(robot, i)[2] for i in range(client.getNumJoints(robot))]
        assert kinds[:3] == [
            pybullet.JOINT_PRISMATIC,
            pybullet.JOINT_PRISMATIC,
            pybullet.JOINT_REVOLUTE,
        ]
        assert kinds[3:] == [pybullet.JOINT_REVOLUTE] * 28
    finally:
        client.disconnect()
