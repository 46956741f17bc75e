"""Torque residuals: measured joint effort minus what the nominal robot needs for the measured
motion (docs/method.md §7.1).

For each sample, inverse dynamics (pinocchio's RNEA) of the nominal robot description with a
free-flyer base at (q, q-dot, q-ddot) and the base pose, twist and its rate, plus the URDF's
joint damping times q-dot, gives the torques the nominal robot needs. The contact wrenches at the
feet enter as external forces: the measured foot wrenches where the run has them, otherwise the
wrenches that balance the base rows of the equations of motion (exact in single support; in
double support the least-norm split between the feet). Joint angles and the base twist are
smoothed by the run's own control-theoretic smoothing spline (`trajcheck.model`), which gives
the derivatives; the residual is `effort - tau_nominal`, N m, per joint.

Needs the `physics` extra (`pip install trajcheck[physics]`, pinocchio); `available()` says
whether it is installed, and ingest leaves the residual channels out without it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from trajcheck.ingest.channels import Piece

__all__ = [
    "RESIDUAL_FIELD",
    "SMOOTH_BANDWIDTH_S",
    "available",
    "describes",
    "piece_residuals",
    "residual_channels",
    "tare",
    "torque_residuals",
]

#: Lake channel field of a joint's torque residual: `<joint>.residual` (N m).
RESIDUAL_FIELD = "residual"
#: Half-width (s) of the smoothing the derivatives are taken from (docs/method.md §7.1).
SMOOTH_BANDWIDTH_S = 0.012
#: A foot touches the ground when its ankle is at most this high (m): the sole lies 0.081 m
#: below the ankle; 12 mm more covers heel and toe rolling while the foot still bears weight.
CONTACT_ANKLE_HEIGHT_M = 0.093
#: A foot whose measured normal force is below this (N) bears no weight (the robot's ~900 N
#: rest on the other): what its sensor reads then is its offset (docs/method.md §7.1).
UNLOADED_FORCE_N = 30.0
#: Fewest unloaded samples of a foot to estimate its sensor's offset from (else none is taken).
MIN_UNLOADED = 50
#: Foot frames of the robot description, left then right.
FEET = ("l_foot", "r_foot")
_MISSING_HINT = "pinocchio is not installed: `pip install 'trajcheck[physics]'` (package pin)"


def available() -> bool:
    """True when pinocchio (the `physics` extra) can be imported."""
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        return False
    return True


def describes(joint_names: tuple[str, ...]) -> bool:
    """True when `joint_names` hold every joint of the shipped robot description, whose
    dynamics the residuals are computed with (another robot gets none)."""
    from trajcheck.core.robot import JOINT_NAMES

    return set(JOINT_NAMES) <= set(joint_names)


def residual_channels(joint_names: tuple[str, ...]) -> list[str]:
    """`<joint>.residual` for every joint, in `joint_names` order."""
    return [f"{j}.{RESIDUAL_FIELD}" for j in joint_names]


@dataclass(frozen=True)
class _Robot:
    model: Any
    feet: tuple[int, int]
    #: index into the caller's joint order of each pinocchio joint velocity coordinate 6..
    damping: np.ndarray
    joint_names: tuple[str, ...]


@functools.cache
def _robot() -> _Robot:
    try:
        import pinocchio as pin
    except ImportError as err:
        raise ImportError(_MISSING_HINT) from err
    from trajcheck.core.robot import urdf_text

    model = pin.buildModelFromXML(urdf_text(), pin.JointModelFreeFlyer())
    names = tuple(model.names[2:])  # universe, root_joint, then one velocity per joint
    feet = tuple(model.getFrameId(f) for f in FEET)
    return _Robot(model, feet, np.asarray(model.damping[6:]).copy(), names)


def _smooth(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first and second derivative of each column of y (K, C) from one smoothing spline
    of bandwidth SMOOTH_BANDWIDTH_S (docs/method.md §2.9); t: (K,) s."""
    from trajcheck.model import SmoothingSpline
    from trajcheck.model.spline import rho_for_bandwidth

    rate = (len(t) - 1) / max(float(t[-1] - t[0]), 1e-9)
    rho = rho_for_bandwidth(SMOOTH_BANDWIDTH_S, rate)
    spline = SmoothingSpline(rho=rho, device="cpu").fit(t, y)
    v, d1, d2 = spline.predict_derivatives(t, (0, 1, 2))
    return v.numpy(), d1.numpy(), d2.numpy()


def _rotation(quat: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotation matrices world <- pelvis of unit xyzw quaternions (K, 4)."""
    x, y, z, w = (quat / np.linalg.norm(quat, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def torque_residuals(
    t: np.ndarray,
    q: np.ndarray,
    effort: np.ndarray,
    base: np.ndarray,
    joint_names: tuple[str, ...],
    *,
    twist_in_child: bool,
    wrenches: np.ndarray | None = None,
) -> np.ndarray:
    """(K, J) torque residual (N m): effort minus the nominal robot's inverse dynamics.

    t: (K,) s, sorted; q, effort: (K, J) rad, N m in `joint_names` order; base: (K, 13) base
    pose and twist (`channels.BASE_FIELDS`: position m, orientation xyzw, linear m/s and angular
    rad/s velocity, in the pelvis frame when twist_in_child, else the world frame); wrenches:
    None or (K, 2, 6) measured left/right foot force (N) and torque (N m) in the foot frame
    about the ankle. Rows with any missing input, and joints the robot description lacks, are
    NaN. ImportError (naming the extra) without pinocchio.
    """
    robot = _robot()
    out = np.full(q.shape, np.nan)
    cols = [joint_names.index(n) if n in joint_names else -1 for n in robot.joint_names]
    if -1 in cols or len(t) < 8:
        return out  # the nominal dynamics need every joint of the description
    qj, ej = q[:, cols], effort[:, cols]
    ok = np.isfinite(qj).all(1) & np.isfinite(ej).all(1) & np.isfinite(base).all(1)
    if wrenches is not None:
        ok &= np.isfinite(wrenches.reshape(len(t), -1)).all(1)
    idx = np.flatnonzero(ok)
    if len(idx) < 8:
        return out
    R = _rotation(base[idx, 3:7])
    lin, ang = base[idx, 7:10], base[idx, 10:13]
    if not twist_in_child:  # the free-flyer's velocity is in the pelvis frame
        lin, ang = np.einsum("kji,kj->ki", R, lin), np.einsum("kji,kj->ki", R, ang)
    J = len(cols)
    # The effort is smoothed like the motion: both sides of the residual see the same band
    # (the commanded torque of a light joint chatters at the control rate, e.g. the swing
    # ankle roll between +-90 N m, while its motion is mrad).
    qs, vs, as_ = _smooth(t[idx], np.concatenate([qj[idx], lin, ang, ej[idx]], axis=1))
    # Base velocity: the smoothed twist; its acceleration, the twist's rate in the pelvis frame.
    v_base, a_base = qs[:, J : J + 6], vs[:, J : J + 6]
    w = None if wrenches is None else wrenches[idx]
    e_s = qs[:, J + 6 :] - robot.damping * vs[:, :J]  # the torque the rigid bodies receive
    tau = _inverse_dynamics(robot, base[idx, :7], qs[:, :J], vs[:, :J], as_[:, :J],
                            v_base, a_base, w, e_s)  # fmt: skip
    res = e_s - tau
    out[np.ix_(idx, cols)] = res
    return out


def _inverse_dynamics(
    robot: _Robot,
    pose: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    v_base: np.ndarray,
    a_base: np.ndarray,
    wrenches: np.ndarray | None,
    effort: np.ndarray,
) -> np.ndarray:
    """(K, J) joint torques of the nominal robot for the given motion and contact wrenches.

    pose: (K, 7) base position and xyzw orientation; v_base, a_base: (K, 6) linear, angular
    velocity and acceleration in the pelvis frame; effort: (K, J) smoothed measured torques
    (they split a double support's wrench); the rest as in `torque_residuals`."""
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    K, J = q.shape
    full = np.empty((K, 6 + J))
    jac = np.empty((K, 2, 6, 6 + J))
    height = np.empty((K, 2))
    for k in range(K):
        qf = np.concatenate([pose[k], q[k]])
        full[k] = pin.rnea(model, data, qf, np.concatenate([v_base[k], qd[k]]),
                           np.concatenate([a_base[k], qdd[k]]))  # fmt: skip
        pin.computeJointJacobians(model, data, qf)
        pin.updateFramePlacements(model, data)
        for i, f in enumerate(robot.feet):
            jac[k, i] = pin.getFrameJacobian(model, data, f, pin.LOCAL)
            height[k, i] = data.oMf[f].translation[2]
    if wrenches is not None:
        return full[:, 6:] - np.einsum("kiaj,kia->kj", jac[..., 6:], wrenches)
    return full[:, 6:] - _contact_torques(full, jac, height <= CONTACT_ANKLE_HEIGHT_M, effort)


def _contact_torques(
    full: np.ndarray, jac: np.ndarray, touching: np.ndarray, effort: np.ndarray
) -> np.ndarray:
    """(K, J) joint torques the contact wrenches carry, sum_i J_i[:, 6:]^T f_i.

    full: (K, 6 + J) RNEA; jac: (K, 2, 6, 6 + J) LOCAL Jacobians of the feet; touching: (K, 2)
    which feet are on the ground; effort: (K, J) measured joint torques. The wrenches balance
    the base rows, full[:6] = sum_i J_i[:, :6]^T f_i: one foot, exactly; two feet leave 6
    internal components (the feet pushing against each other), chosen to explain the measured
    torques best (least squares), so a double support's residual is what no split of the
    wrench explains. No foot down: no contact torque (the base rows stay unbalanced).
    """
    out = np.zeros_like(effort)
    for foot in (0, 1):  # single support: A = J_b^T, 6 x 6
        k = np.flatnonzero(touching[:, foot] & ~touching[:, 1 - foot])
        A = np.swapaxes(jac[k, foot, :, :6], 1, 2)
        f = np.linalg.solve(A, full[k, :6, None])[..., 0]
        out[k] = np.einsum("kaj,ka->kj", jac[k, foot, :, 6:], f)
    k = np.flatnonzero(touching.all(1))
    if len(k):
        A = np.swapaxes(jac[k, :, :, :6].reshape(len(k), 12, 6), 1, 2)  # (n, 6, 12)
        Jc = jac[k, :, :, 6:].reshape(len(k), 12, -1)  # (n, 12, J)
        U, S, Vt = np.linalg.svd(A)
        f = np.einsum("nai,na->ni", Vt[:, :6], np.einsum("nba,nb->na", U, full[k, :6]) / S)
        null = np.swapaxes(Vt[:, 6:], 1, 2)  # (n, 12, 6) internal wrenches
        r0 = effort[k] - (full[k, 6:] - np.einsum("naj,na->nj", Jc, f))
        B = np.einsum("naj,nai->nji", Jc, null)  # (n, J, 6)
        rhs = np.einsum("nji,nj->ni", B, -r0)[..., None]
        z = np.linalg.solve(np.swapaxes(B, 1, 2) @ B, rhs)[..., 0]
        out[k] = np.einsum("naj,na->nj", Jc, f + np.einsum("nai,ni->na", null, z))
    return out


def piece_residuals(
    piece: Piece, joint_names: tuple[str, ...], sensors: tuple[str, ...] = ()
) -> np.ndarray:
    """(K, J) `<joint>.residual` values (N m) of one cleaned, sorted piece with a base pose.

    The smoothing spline is fitted to the piece (a whole run unless it is longer than ingest's
    rows_per_piece). joint_names: the piece's joint order (axis 1 of `piece.joints`); sensors:
    the piece's sensor channels (axis 1 of `piece.sensors`): where both feet's wrenches are
    among them, they are the contact wrenches.
    """
    if piece.base is None:
        return np.full((len(piece), len(joint_names)), np.nan)
    t = (piece.t_ns - piece.t_ns[0]) * 1e-9
    return torque_residuals(
        t, piece.joints[:, :, 0], piece.joints[:, :, 2], piece.base, joint_names,
        twist_in_child=piece.twist_in_child, wrenches=foot_wrenches(piece.sensors, sensors),
    )  # fmt: skip


def foot_wrenches(values: np.ndarray | None, names: tuple[str, ...]) -> np.ndarray | None:
    """(K, 2, 6) left/right foot force and torque from sensor values (K, S) named `names`
    (`l_foot.force.x` ... `r_foot.torque.z`), or None unless every one of them is there."""
    want = [f"{foot}.{kind}.{axis}" for foot in FEET for kind in ("force", "torque")
            for axis in "xyz"]  # fmt: skip
    if values is None or not set(want) <= set(names):
        return None
    cols = [names.index(w) for w in want]
    return tare(values[:, cols].reshape(len(values), 2, 6))


def tare(wrenches: np.ndarray) -> np.ndarray:
    """(K, 2, 6) foot wrenches less each sensor's offset: the median of what it reads while its
    foot bears no weight (normal force below UNLOADED_FORCE_N, at least MIN_UNLOADED samples;
    a swing foot's true wrench is zero), as a robot zeroes its force sensors in the air.

    A force sensor's offset (the simulator draws a few N and a few tenths of N m per run) is
    carried to every joint above the foot by the Jacobian, a run-to-run spread of the hip
    residuals of ~4 N m that would hide a heavier link (docs/method.md §7.1, measured)."""
    out = wrenches.copy()
    for foot in range(out.shape[1]):
        fz = out[:, foot, 2]
        unloaded = np.isfinite(fz) & (np.abs(fz) < UNLOADED_FORCE_N)
        if unloaded.sum() >= MIN_UNLOADED:
            out[:, foot] -= np.median(out[unloaded, foot], axis=0)
    return out
