"""The PyBullet world: ground, the free-floating robot, physical faults, obstacles and pushes.

One `World` owns one DIRECT-mode physics client (no GUI, no shared global state), so several
can live in one process and a process pool needs nothing but 'spawn'.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from trajcheck.core.files import write_text_atomic
from trajcheck.core.robot import JOINT_NAMES, LINK_NAMES, urdf_text
from trajcheck.simulate.bullet import direct_client, pybullet
from trajcheck.simulate.sensors import contact_sums

__all__ = ["DT", "State", "World"]

#: Physics step (s): 1 kHz, as the original Atlas simulator ran.
DT = 0.001
FOOT_FRICTION = 1.5
#: The solver: PyBullet's default 50 iterations, with friction as a pyramid (PyBullet's cone
#: is the default). Measured on 3-step walks (docs/benchmarks.md#simulator): 50 iterations
#: with the cone let a stance foot slip 12-15 mm and the walk overshoot by 26-30 %; the
#: pyramid at 50 iterations slips 6.5 mm (+4.5 %), near 100 iterations with the cone (4 mm,
#: +1-3 %), which cost 1.5x the step time. Friction anchors changed nothing measurable.
CONE_FRICTION = 0
#: Friction anchors on the soles: without them a stance foot turns on the ground about its
#: normal (measured on 3-step walks with the free base: pelvis yaw drifts to 0.11 rad while
#: the hip yaw joints hold within 0.005 rad; with anchors yaw stays within 0.04 rad).
FOOT_ANCHOR = 0


@dataclass
class State:
    """Robot state at one instant. q, qd: (J,) rad, rad/s; base_*: pelvis link frame in world."""

    q: np.ndarray
    qd: np.ndarray
    base_pos: np.ndarray
    base_quat: np.ndarray
    base_lin_vel: np.ndarray
    base_ang_vel: np.ndarray


class World:
    """Ground plane plus the robot, its pelvis free in space, ready to step at `DT`."""

    def __init__(self, pelvis_height: float) -> None:
        self.client = direct_client()
        c = self.client
        self._id = c._client  # the physics client id, for direct pybullet calls
        c.setGravity(0.0, 0.0, -9.81)
        c.setTimeStep(DT)
        c.setPhysicsEngineParameter(
            deterministicOverlappingPairs=1, enableConeFriction=CONE_FRICTION
        )
        plane = c.createCollisionShape(pybullet.GEOM_PLANE)
        self.ground = c.createMultiBody(0.0, plane)
        c.changeDynamics(self.ground, -1, lateralFriction=FOOT_FRICTION)
        self.pelvis_height = pelvis_height
        # PyBullet reads the robot from a file: a private scratch folder, removed at once.
        with tempfile.TemporaryDirectory(prefix="trajcheck_") as scratch:
            path = write_text_atomic(Path(scratch) / "robot.urdf", urdf_text())
            self.robot = c.loadURDF(
                str(path), useFixedBase=False, flags=pybullet.URDF_USE_INERTIA_FROM_FILE
            )
        # PyBullet's base frame is the pelvis's inertial frame; the pelvis link frame is this
        # transform away from it (pelvis <- inertial).
        info = c.getDynamicsInfo(self.robot, -1)
        self._inertial = (tuple(info[3]), tuple(info[4]))
        self._to_link = pybullet.invertTransform(*self._inertial)
        by_joint = {}
        by_link = {}
        for i in range(c.getNumJoints(self.robot)):
            info = c.getJointInfo(self.robot, i)
            by_joint[info[1].decode()] = i
            by_link[info[12].decode()] = i
        self.joint_index = [by_joint[n] for n in JOINT_NAMES]
        by_link["pelvis"] = -1  # the root link
        self.link_index = {n: by_link[n] for n in LINK_NAMES}
        self.pelvis = -1
        self.feet = [by_link["l_foot"], by_link["r_foot"]]
        for foot in ("l_foot", "r_foot"):
            c.changeDynamics(self.robot, by_link[foot], lateralFriction=FOOT_FRICTION)
        # The default motors hold every joint rigidly: release them (torque control from here).
        every = self.joint_index
        c.setJointMotorControlArray(
            self.robot, every, pybullet.VELOCITY_CONTROL, forces=[0.0] * len(every)
        )
        self.friction = np.zeros(len(JOINT_NAMES))
        self.obstacles: list[int] = []

    def close(self) -> None:
        """Disconnect the physics client."""
        self.client.disconnect()

    # -- state ----------------------------------------------------------------------------------
    def reset(
        self, q: np.ndarray, position: np.ndarray, orientation: tuple = (0.0, 0.0, 0.0, 1.0)
    ) -> None:
        """Place the robot at rest: q (J,) rad; the pelvis link frame at position (3,) m with
        orientation (4,) xyzw in the world."""
        c = self.client
        for i, value in zip(self.joint_index, q, strict=True):
            c.resetJointState(self.robot, i, float(value), 0.0)
        pos, orn = c.multiplyTransforms(
            [float(v) for v in position], [float(v) for v in orientation], *self._inertial
        )
        c.resetBasePositionAndOrientation(self.robot, pos, orn)
        c.resetBaseVelocity(self.robot, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def joints(self) -> tuple[list[float], list[float]]:
        """Joint positions (J,) rad and velocities (J,) rad/s, as lists (rows to store)."""
        # The hot per-step calls go to pybullet directly: the client wrapper's attribute
        # lookup costs as much as the call itself.
        states = pybullet.getJointStates(self.robot, self.joint_index, physicsClientId=self._id)
        return [s[0] for s in states], [s[1] for s in states]

    def base(self) -> tuple[tuple[float, ...], ...]:
        """Pelvis position (3,) m, quaternion (4,) xyzw, linear (3,) m/s, angular (3,) rad/s."""
        cid = self._id
        p, o = pybullet.getBasePositionAndOrientation(self.robot, physicsClientId=cid)
        v, w = pybullet.getBaseVelocity(self.robot, physicsClientId=cid)
        pos, orn = pybullet.multiplyTransforms(p, o, *self._to_link, physicsClientId=cid)
        # The link origin moves with the inertial frame's velocity plus w x (origin - CoM).
        rx, ry, rz = pos[0] - p[0], pos[1] - p[1], pos[2] - p[2]
        lin = (
            v[0] + w[1] * rz - w[2] * ry,
            v[1] + w[2] * rx - w[0] * rz,
            v[2] + w[0] * ry - w[1] * rx,
        )
        return pos, orn, lin, w

    def foot_state(self) -> tuple[tuple, list[tuple[float, ...]], set[int]]:
        """The feet and the robot's contacts now: (frames, contacts, touched).

        frames: per foot (left, right) the ankle's (position (3,) m, quaternion (4,) xyzw) in
        the world (the foot link frame); contacts: per foot `sensors.contact_sums` over every
        body touching it (N, N m, world frame); touched: the bodies any robot link touches.
        One contact query for the whole robot, split by link.
        """
        states = pybullet.getLinkStates(self.robot, self.feet, physicsClientId=self._id)
        points = pybullet.getContactPoints(bodyA=self.robot, physicsClientId=self._id)
        left, right = self.feet
        contacts = [
            contact_sums([cp for cp in points if cp[3] == left]),
            contact_sums([cp for cp in points if cp[3] == right]),
        ]
        touched = {cp[2] for cp in points}
        return ((states[0][4], states[0][5]), (states[1][4], states[1][5])), contacts, touched

    def link_com_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """CoM of every robot link in the world (L, 3) m and their masses (L,) kg (PyBullet's)."""
        c = self.client
        pos, mass = [], []
        for name in LINK_NAMES:
            i = self.link_index[name]
            if i == -1:
                pos.append(c.getBasePositionAndOrientation(self.robot)[0])
            else:
                pos.append(c.getLinkState(self.robot, i, computeForwardKinematics=1)[0])
            mass.append(c.getDynamicsInfo(self.robot, i)[0])
        return np.asarray(pos), np.asarray(mass)

    # -- actuation ------------------------------------------------------------------------------
    def position_control(self, q: np.ndarray, qd: np.ndarray, max_torque: np.ndarray) -> None:
        """Drive the joints with PyBullet's position motors toward q (J,) rad, qd (J,) rad/s."""
        self.client.setJointMotorControlArray(
            self.robot,
            self.joint_index,
            pybullet.POSITION_CONTROL,
            targetPositions=q.tolist(),
            targetVelocities=qd.tolist(),
            forces=max_torque.tolist(),
        )

    def applied_torques(self) -> np.ndarray:
        """Torques (J,) N m the motors applied in the last step."""
        states = self.client.getJointStates(self.robot, self.joint_index)
        return np.fromiter((s[3] for s in states), float, len(states))

    def torque_control(self, tau: np.ndarray) -> None:
        """Command joint torques tau (J,) N m for the next step (resent every step)."""
        pybullet.setJointMotorControlArray(
            self.robot,
            self.joint_index,
            pybullet.TORQUE_CONTROL,
            forces=tau.tolist(),
            physicsClientId=self._id,
        )

    def step(self) -> None:
        """Advance the physics by DT."""
        pybullet.stepSimulation(physicsClientId=self._id)

    # -- faults ---------------------------------------------------------------------------------
    def scale_link_mass(self, link: str, scale: float) -> None:
        """Multiply a link's mass by `scale`, its inertia with it (passed together: PyBullet
        would otherwise recompute the inertia from the collision shape)."""
        i = self.link_index[link]
        info = self.client.getDynamicsInfo(self.robot, i)
        mass, inertia = info[0], info[2]
        self.client.changeDynamics(
            self.robot, i, mass=mass * scale, localInertiaDiagonal=[v * scale for v in inertia]
        )

    def set_joint_damping(self, joint: str, damping: float) -> None:
        """Viscous joint damping (N m s/rad); PyBullet honours it (getJointInfo keeps the old)."""
        self.client.changeDynamics(
            self.robot, self.joint_index[JOINT_NAMES.index(joint)], jointDamping=damping
        )

    def set_joint_friction(self, joint: str, torque: float) -> None:
        """Coulomb friction torque (N m). URDF friction has no effect in PyBullet: emulate it by
        a velocity motor with target 0 and that force, which acts alongside torque control."""
        k = JOINT_NAMES.index(joint)
        self.friction[k] = torque
        self.client.setJointMotorControl2(
            self.robot, self.joint_index[k], pybullet.VELOCITY_CONTROL, targetVelocity=0.0,
            force=torque,
        )  # fmt: skip

    def add_box(self, center: np.ndarray, size: np.ndarray) -> int:
        """A static box obstacle, center (3,) m, full size (3,) m; returns its body id."""
        c = self.client
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(size / 2).tolist())
        body = c.createMultiBody(0.0, shape, basePosition=center.tolist())
        c.changeDynamics(body, -1, lateralFriction=FOOT_FRICTION)
        self.obstacles.append(body)
        return body

    def push(self, force: np.ndarray) -> None:
        """Apply force (3,) N at the pelvis CoM for the next step (world frame)."""
        pos = self.client.getBasePositionAndOrientation(self.robot)[0]
        self.client.applyExternalForce(self.robot, -1, force.tolist(), pos, pybullet.WORLD_FRAME)
