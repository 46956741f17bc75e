"""Whole-body centre of mass by forward kinematics (torch, pytorch-kinematics, float64, batched).

The CoM is the mass-weighted mean of the links' CoMs, each placed by forward kinematics of the
pelvis-rooted URDF; the base pose (pelvis in the world) is applied on top. Velocities are exact
(forward-mode differentiation of the same map), not finite differences. Rows with a NaN input
give NaN output rows: nothing is invented for missing samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytorch_kinematics as pk
import torch

from trajcheck.core.errors import KinematicsError
from trajcheck.core.robot import JOINT_NAMES, robot_urdf_path

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["CenterOfMass", "quat_to_matrix"]

#: The Atlas-like robot's feet: the default stance-foot candidates when a URDF has both.
_FEET = ("l_foot", "r_foot")


def _tf(xyz: Sequence[float], rpy: Sequence[float]) -> pk.Transform3d:
    rot = pk.quaternion_from_euler(torch.tensor(rpy, dtype=torch.float64), "sxyz")
    return pk.Transform3d(rot=rot, pos=torch.tensor(xyz, dtype=torch.float64), dtype=torch.float64)


def float64_chain(text: str) -> pk.Chain:
    """The URDF's pytorch-kinematics chain with every constant parsed in float64.

    `pk.build_chain_from_urdf` rounds joint origins and axes to float32 (about 1e-8 m off on
    this robot); rebuilding the frames' offsets and axes from the parsed URDF keeps full
    precision. The oracle the fast chain (`trajcheck.core.chain`) is tested against.
    """
    parsed = pk.URDF.from_xml_string(text)
    joints = {j.name: j for j in parsed.joints}
    links = parsed.link_map
    chain = pk.build_chain_from_urdf(text)
    root = chain.find_frame(chain.get_frame_names(exclude_fixed=False)[0])  # breadth-first: root
    stack = [root]
    while stack:
        f = stack.pop()
        j = joints.get(f.joint.name)
        if j is not None:
            o = j.origin
            f.joint.offset = _tf(o.xyz, o.rpy) if o is not None else _tf((0, 0, 0), (0, 0, 0))
            xyz = j.axis if j.axis is not None else (0.0, 0.0, 1.0)
            axis = torch.tensor(xyz, dtype=torch.float64)
            f.joint.axis = axis / torch.linalg.norm(axis)
        lo = links[f.link.name].origin
        f.link.offset = _tf(lo.xyz, lo.rpy) if lo is not None else _tf((0, 0, 0), (0, 0, 0))
        stack.extend(f.children)
    return pk.Chain(root, dtype=torch.float64)


def quat_to_matrix(quat: torch.Tensor) -> torch.Tensor:
    """Rotation matrices from unit quaternions.

    quat: (B, 4) x, y, z, w (ROS / PyBullet order) -> (B, 3, 3); normalised first.
    """
    quat = quat / torch.linalg.norm(quat, dim=-1, keepdim=True)
    x, y, z, w = quat.unbind(-1)
    rows = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


class CenterOfMass:
    """Centre of mass of the robot from joint positions (and the base pose).

    com = CenterOfMass()                 # the project's robot, CPU
    com.position(q)                      # (B, 3) m in the pelvis frame
    com.position(q, base_pos, base_quat) # (B, 3) m in the world
    """

    def __init__(
        self,
        urdf_path: str | Path | None = None,
        device: str | None = None,
        *,
        feet: Sequence[str] | None = None,
        exact: bool = False,
    ) -> None:
        path = robot_urdf_path() if urdf_path is None else Path(urdf_path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            raise KinematicsError(f"{path}: cannot read the robot description: {err}") from err
        self.urdf_path = path
        self.device = torch.device("cpu" if device is None else device)
        try:
            chain = float64_chain(text) if exact else pk.build_chain_from_urdf(text)
            parsed = pk.URDF.from_xml_string(text)
        except Exception as err:  # the parser raises bare Exceptions on malformed XML
            raise KinematicsError(f"{path}: not a URDF pytorch-kinematics can read: {err}") from err
        self._chain = chain.to(dtype=torch.float64, device=self.device)
        chain_names = list(self._chain.get_joint_parameter_names())
        # Columns of q follow JOINT_NAMES when the file is ours; else the chain's own order.
        if sorted(chain_names) == sorted(JOINT_NAMES):
            self.joint_names: tuple[str, ...] = JOINT_NAMES
        else:
            self.joint_names = tuple(chain_names)
        self._perm = torch.tensor(
            [self.joint_names.index(n) for n in chain_names], device=self.device
        )
        links = [lk for lk in parsed.links if lk.inertial is not None and lk.inertial.mass > 0]
        if not links:
            raise KinematicsError(f"{path}: no link has a mass")
        self.link_names: tuple[str, ...] = tuple(lk.name for lk in links)
        masses = [float(lk.inertial.mass) for lk in links]
        coms = [
            list(lk.inertial.origin.xyz) if lk.inertial.origin is not None else [0.0, 0.0, 0.0]
            for lk in links
        ]
        self.total_mass = float(sum(masses))
        self._w = torch.tensor(masses, dtype=torch.float64, device=self.device) / self.total_mass
        # Homogeneous link-frame CoM points, (L, 4).
        self._c = torch.tensor([[*c, 1.0] for c in coms], dtype=torch.float64, device=self.device)
        self._identity = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64, device=self.device)
        self._frames = self._chain.get_frame_indices(*self.link_names)
        link_set = {lk.name for lk in parsed.links}
        self.feet = tuple(
            feet if feet is not None else (_FEET if link_set.issuperset(_FEET) else ())
        )

    # -- input handling -------------------------------------------------------------------------
    def _tensor(self, x: ArrayLike | torch.Tensor, cols: int, name: str) -> torch.Tensor:
        t = torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x)
        t = t.to(dtype=torch.float64, device=self.device)
        if t.ndim == 1:
            t = t[None, :]
        if t.ndim != 2 or t.shape[1] != cols:
            raise KinematicsError(
                f"{name} has shape {tuple(t.shape)}, expected (B, {cols})"
                + (
                    f" with columns in the order of joint_names ({cols} joints)"
                    if name[0] in "q"
                    else ""
                )
            )
        return t

    def _chain_q(self, q: torch.Tensor) -> torch.Tensor:
        return q[:, self._perm]

    def _link_coms(self, q: torch.Tensor) -> torch.Tensor:
        """(B, J) rad -> (B, L, 3) m, each link's CoM in the pelvis frame; q without NaN."""
        fk = self._chain.forward_kinematics(self._chain_q(q), frame_indices=self._frames)
        mats = torch.stack([fk[n].get_matrix() for n in self.link_names], dim=1)  # (B, L, 4, 4)
        return torch.einsum("blij,lj->bli", mats[:, :, :3, :], self._c)

    def _pelvis_com(self, q: torch.Tensor) -> torch.Tensor:
        """(B, J) rad -> (B, 3) m, pelvis frame; q without NaN."""
        return torch.einsum("bli,l->bi", self._link_coms(q), self._w)

    def link_coms(self, q: ArrayLike | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each link's CoM in the pelvis frame, (B, L, 3) m, and the link masses (L,) kg, in
        the order of `link_names`. q: (B, J) rad without NaN."""
        q = self._tensor(q, len(self.joint_names), "q")
        return self._link_coms(q), self._w * self.total_mass

    @staticmethod
    def _nan_rows(*xs: torch.Tensor) -> torch.Tensor:
        bad = torch.zeros(xs[0].shape[0], dtype=torch.bool, device=xs[0].device)
        for x in xs:
            bad |= torch.isnan(x).any(dim=1)
        return bad

    def _base(
        self, base_pos: ArrayLike | torch.Tensor | None, base_quat: ArrayLike | torch.Tensor | None,
        batch: int,
    ) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        if (base_pos is None) != (base_quat is None):
            raise KinematicsError("give both base_pos and base_quat, or neither")
        if base_pos is None:
            pos = torch.zeros(batch, 3, dtype=torch.float64, device=self.device)
            quat = torch.zeros(batch, 4, dtype=torch.float64, device=self.device)
            quat[:, 3] = 1.0
            return pos, quat
        pos = self._tensor(base_pos, 3, "base_pos")
        quat = self._tensor(base_quat, 4, "base_quat")
        if pos.shape[0] != batch or quat.shape[0] != batch:
            raise KinematicsError(
                f"q has {batch} rows but base_pos has {pos.shape[0]} and base_quat "
                f"{quat.shape[0]}; give one base pose per sample"
            )
        return pos, quat

    # -- public API -----------------------------------------------------------------------------
    def position(
        self,
        q: ArrayLike | torch.Tensor,
        base_pos: ArrayLike | torch.Tensor | None = None,
        base_quat: ArrayLike | torch.Tensor | None = None,
    ) -> torch.Tensor:
        """CoM position.

        q: (B, J) rad, columns in `joint_names` order; base_pos: (B, 3) m, pelvis origin in the
        world; base_quat: (B, 4) x, y, z, w, pelvis orientation. Returns (B, 3) m float64 in the
        world, or in the pelvis frame when the base pose is None.
        """
        q = self._tensor(q, len(self.joint_names), "q")
        pos, quat = self._base(base_pos, base_quat, q.shape[0])
        bad = self._nan_rows(q, pos, quat)
        q, pos, quat = (torch.where(bad[:, None], torch.zeros_like(x), x) for x in (q, pos, quat))
        quat = torch.where(bad[:, None], self._identity, quat)
        local = self._pelvis_com(q)
        world = torch.einsum("bij,bj->bi", quat_to_matrix(quat), local) + pos
        return world.masked_fill(bad[:, None], float("nan"))

    def velocity(
        self,
        q: ArrayLike | torch.Tensor,
        qd: ArrayLike | torch.Tensor,
        base_pos: ArrayLike | torch.Tensor,
        base_quat: ArrayLike | torch.Tensor,
        base_lin_vel: ArrayLike | torch.Tensor,
        base_ang_vel: ArrayLike | torch.Tensor,
    ) -> torch.Tensor:
        """CoM velocity in the world, (B, 3) m/s.

        q, qd: (B, J) rad, rad/s; base pose as in `position`; base_lin_vel: (B, 3) m/s, velocity
        of the pelvis origin; base_ang_vel: (B, 3) rad/s; both in the world frame (a ROS odometry
        twist is in the child frame: rotate it by the pose first). v = v_b + w x (R c) + R J qd.
        """
        q = self._tensor(q, len(self.joint_names), "q")
        qd = self._tensor(qd, len(self.joint_names), "qd")
        pos, quat = self._base(base_pos, base_quat, q.shape[0])
        vb = self._tensor(base_lin_vel, 3, "base_lin_vel")
        wb = self._tensor(base_ang_vel, 3, "base_ang_vel")
        bad = self._nan_rows(q, qd, pos, quat, vb, wb)
        q, qd, vb, wb = (torch.where(bad[:, None], torch.zeros_like(x), x) for x in (q, qd, vb, wb))
        quat = torch.where(bad[:, None], self._identity, quat)
        local, local_dot = torch.func.jvp(self._pelvis_com, (q,), (qd,))
        R = quat_to_matrix(quat)
        r = torch.einsum("bij,bj->bi", R, local)
        v = vb + torch.linalg.cross(wb, r) + torch.einsum("bij,bj->bi", R, local_dot)
        return v.masked_fill(bad[:, None], float("nan"))

    def position_in_stance_foot(self, q: ArrayLike | torch.Tensor) -> torch.Tensor:
        """CoM in the stance foot's frame, (B, 3) m, without a base pose (as the paper does).

        q: (B, J) rad. The stance foot is the one of `feet` lowest in the pelvis frame (z; the
        first on a tie), the pelvis taken as level.
        """
        if not self.feet:
            raise KinematicsError(f"{self.urdf_path}: no feet named: no stance-foot frame")
        q = self._tensor(q, len(self.joint_names), "q")
        bad = self._nan_rows(q)
        q = torch.where(bad[:, None], torch.zeros_like(q), q)
        fk = self._chain.forward_kinematics(self._chain_q(q))
        com = self._pelvis_com(q)
        foot = fk[self.feet[0]].get_matrix()
        for name in self.feet[1:]:
            other = fk[name].get_matrix()
            foot = torch.where((other[:, 2, 3] < foot[:, 2, 3])[:, None, None], other, foot)
        R, p = foot[:, :3, :3], foot[:, :3, 3]
        out = torch.einsum("bji,bj->bi", R, com - p)  # R^T (c - p)
        return out.masked_fill(bad[:, None], float("nan"))
