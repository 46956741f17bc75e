"""Derived centre-of-mass channels, from the batched forward kinematics in `trajcheck.core`.

World frame when the source carries the base pose (odometry), otherwise the stance foot's
frame as the paper computes it without a base pose. Velocities are exact time derivatives
(forward-mode differentiation along the measured joint velocities), not finite differences.
Rows with a missing input give null outputs.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from trajcheck.ingest.channels import Piece

if TYPE_CHECKING:
    from trajcheck.core.kinematics import CenterOfMass

#: Samples per forward-kinematics batch: bounds the (B, links, 4, 4) intermediates.
BATCH = 4096

COM_FRAME_WORLD = "world"
COM_FRAME_STANCE = "stance_foot"


@functools.cache
def _model(device: str | None) -> CenterOfMass:
    from trajcheck.core.kinematics import CenterOfMass  # torch loads only when needed

    return CenterOfMass(device=device)


def com_frame(piece: Piece) -> str:
    """The frame `com_values` uses for this piece."""
    return COM_FRAME_STANCE if piece.base is None else COM_FRAME_WORLD


def com_values(
    piece: Piece, joint_names: tuple[str, ...], *, device: str | None = None
) -> np.ndarray:
    """(K, 6) com.x, y, z (m) and com.vx, vy, vz (m/s) for a cleaned piece.

    joint_names: the piece's joint order (axis 1 of `piece.joints`).
    """
    import torch

    model = _model(device)
    cols = [joint_names.index(n) for n in model.joint_names]
    q_all = piece.joints[:, cols, 0]
    qd_all = piece.joints[:, cols, 1]
    out = np.full((len(piece), 6), np.nan)
    # Forward kinematics is many small ops (4x4 matrices per link): intra-op threads buy
    # nothing and, on a busy machine, cost up to 8x (measured). Run single-threaded.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _fill(out, piece, model, q_all, qd_all)
    finally:
        torch.set_num_threads(threads)
    return out


def _fill(out, piece, model, q_all, qd_all) -> None:  # type: ignore[no-untyped-def]
    import torch

    for s in range(0, len(piece), BATCH):
        sl = slice(s, s + BATCH)
        dev = model.device  # tensors live where the model does (CPU or CUDA)
        q = torch.from_numpy(np.ascontiguousarray(q_all[sl])).to(dev)
        qd = torch.from_numpy(np.ascontiguousarray(qd_all[sl])).to(dev)
        with torch.no_grad():
            if piece.base is None:
                pos, vel = _stance(model, q, qd)
            else:
                base = torch.from_numpy(piece.base[sl].copy()).to(dev)
                pos, vel = _world(model, q, qd, base, piece.twist_in_child)
        out[sl, :3] = pos.cpu().numpy()
        out[sl, 3:] = vel.cpu().numpy()


def _quat_mul(a, b):  # type: ignore[no-untyped-def]
    """Hamilton product of (B, 4) x, y, z, w quaternions."""
    import torch

    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        dim=-1,
    )


def _world(model: CenterOfMass, q, qd, base, twist_in_child: bool):  # type: ignore[no-untyped-def]
    import torch

    from trajcheck.core.kinematics import quat_to_matrix

    pos, quat, lin, ang = base[:, 0:3], base[:, 3:7], base[:, 7:10], base[:, 10:13]
    pose_bad = q.isnan().any(dim=1) | pos.isnan().any(dim=1) | quat.isnan().any(dim=1)
    bad = pose_bad | qd.isnan().any(dim=1) | lin.isnan().any(dim=1) | ang.isnan().any(dim=1)
    identity = base.new_tensor([0.0, 0.0, 0.0, 1.0])
    q0 = q.masked_fill(pose_bad[:, None], 0.0)
    pos0 = pos.masked_fill(pose_bad[:, None], 0.0)
    quat0 = torch.where(pose_bad[:, None], identity, quat)
    quat0 = quat0 / torch.linalg.norm(quat0, dim=1, keepdim=True)
    qd0, lin0, ang0 = (x.masked_fill(bad[:, None], 0.0) for x in (qd, lin, ang))
    zero = torch.zeros_like(ang0[:, :1])
    if twist_in_child:
        # ROS odometry: twist in the child (pelvis) frame (REP 105).
        lin_w = (quat_to_matrix(quat0) @ lin0[:, :, None])[:, :, 0]
        quat_dot = 0.5 * _quat_mul(quat0, torch.cat([ang0, zero], dim=1))
    else:
        lin_w = lin0
        quat_dot = 0.5 * _quat_mul(torch.cat([ang0, zero], dim=1), quat0)
    # The time derivative of the world CoM along (qd, base velocity, quaternion rate), in the
    # same forward-mode pass as the position: 4x faster than position() plus velocity().
    p, v = torch.func.jvp(model.position, (q0, pos0, quat0), (qd0, lin_w, quat_dot))
    return p.masked_fill(pose_bad[:, None], float("nan")), v.masked_fill(bad[:, None], float("nan"))


def _stance(model: CenterOfMass, q, qd):  # type: ignore[no-untyped-def]
    import torch

    q_bad = q.isnan().any(dim=1)
    bad = q_bad | qd.isnan().any(dim=1)
    q0 = q.masked_fill(q_bad[:, None], 0.0)
    qd0 = qd.masked_fill(bad[:, None], 0.0)  # a position without a velocity keeps its CoM
    # The stance foot is chosen per sample; its choice is piecewise constant, so the derivative
    # along qd is that of the chosen foot's frame. jvp returns the position too (one pass).
    p, v = torch.func.jvp(model.position_in_stance_foot, (q0,), (qd0,))
    p = p.masked_fill(q_bad[:, None], float("nan"))
    return p, v.masked_fill(bad[:, None], float("nan"))
