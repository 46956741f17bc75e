"""Offline walking plan: ZMP preview control on a cart-table model, then analytic leg IK.

The walk: stand, N steps forward, a closing step, stand. The pelvis stays level at a constant
height and does not turn (yaw 0), the feet stay flat and parallel, the ankles FOOT_Y either
side of the centre line. The ZMP reference runs in both planes: forward from sole to sole, and
sideways from between the feet (standing) to under the stance sole (single support), so the
body sways over each stance foot. The CoM follows it in x and y through Kajita et al.'s (2003)
preview controller; the pelvis is then placed so that the robot's true CoM (by forward
kinematics of the whole body, arms included) lies on the planned one. The legs' IK: hip roll
tilts the leg into the hip-to-ankle plane, the ankle roll undoes it (foot flat), and the
sagittal three-link IK solves the rest in that plane.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import scipy.linalg

from trajcheck.core.kinematics import CenterOfMass
from trajcheck.core.robot import JOINT_NAMES, joint

__all__ = [
    "GaitParams",
    "GaitPlan",
    "footholds",
    "leg_ik",
    "leg_ik_one",
    "plan_walk",
    "preview_gains",
]

GRAVITY = 9.81
#: Sole geometry in the foot frame (m): centre ahead of the ankle, height of the ankle above it.
SOLE_CENTRE_X = 0.048
ANKLE_HEIGHT = 0.081
HIP_Y = 0.089
#: Ankle y (m) of the left foot (the right one mirrored): straight under the hip roll axis.
FOOT_Y = HIP_Y
#: In single support the lateral ZMP reference sits this far (m) inside the stance ankle's line
#: (toward the centre), so the body's sway over the stance foot stays short of its edge.
ZMP_INSET_Y = 0.02
#: The share of a swing at its start and at its end in which the foot moves only vertically.
SWING_VERTICAL = 0.1
#: The swing ends this high (m) above the ground and the foot is then set down in LANDING_S
#: (s). The legs are position-stiff (a landing foot 0.5 mm below its reference took 855 N
#: within 10 ms and bounced off, the joints ringing at 20-25 Hz); set down at ~5 mm/s the load
#: builds over tens of ms.
LANDING_HOVER_M = 0.0005
LANDING_S = 0.1
# Hip pitch axis in the pelvis frame, thigh (hip pitch axis -> knee) and shin (knee -> ankle).
HIP_PITCH = np.array([0.05, -0.05])
_THIGH = np.array(joint("l_leg_kny").xyz)[[0, 2]]
_SHIN = np.array(joint("l_leg_aky").xyz)[[0, 2]]

_A, _B = float(np.linalg.norm(_THIGH)), float(np.linalg.norm(_SHIN))
_KNEE_OFFSET = float(np.arctan2(_THIGH[1], _THIGH[0]) - np.arctan2(_SHIN[1], _SHIN[0]))
# The same as plain floats for leg_ik_one (numpy scalars cost 5x a float's arithmetic).
_TX, _TZ = (float(v) for v in _THIGH)
_SX, _SZ = (float(v) for v in _SHIN)

#: Arms hang by the body; everything not a leg joint holds this pose (rad).
REST_POSE = {"l_arm_shx": -1.3, "r_arm_shx": 1.3, "l_arm_elx": 0.3, "r_arm_elx": -0.3}


@dataclass(frozen=True)
class GaitParams:
    """Seed-independent walk parameters (s, m). Their values key the feed-forward cache."""

    steps: int = 6  # steps forward; a closing step follows
    step_length: float = 0.15  # m
    single_s: float = 0.7  # s on one foot per step
    double_s: float = 0.3  # s on both feet between steps
    swing_height: float = 0.05  # m the swing foot lifts
    pelvis_height: float = 0.88  # m, constant through the walk
    stand_start_s: float = 1.5  # s standing before the first step
    stand_end_s: float = 2.2  # s standing after the closing step
    dt: float = 0.001  # s between plan samples (the physics step)
    preview_s: float = 1.6  # s of ZMP reference the preview controller looks ahead
    zmp_iterations: int = 2  # passes of the multi-body ZMP correction (second preview stage)

    def as_dict(self) -> dict[str, float | int]:
        """The parameters as a JSON-ready dict."""
        return asdict(self)

    @property
    def duration_s(self) -> float:
        """Length of the whole walk (s)."""
        return (
            self.stand_start_s
            + self.steps * (self.double_s + self.single_s)
            + self.double_s
            + self.stand_end_s
        )

    @property
    def distance_m(self) -> float:
        """How far the robot advances: the closing step brings the feet together."""
        return max(self.steps - 1, 0) * self.step_length


@dataclass(frozen=True)
class GaitPlan:
    """A planned walk sampled every `dt` s.

    t: (T,) s; q: (T, J) rad and qd: (T, J) rad/s in JOINT_NAMES order; base: (T, 3) pelvis
    x (m), z (m), pitch (rad) in the world; com: (T, 3) m; zmp: (T,) m (x); stance: (T,) int,
    0 both feet, 1 left only, 2 right only; swing: (T,) int, number of the step in flight
    (1-based, 0 none); feet: (T, 2, 2) ankle x, z of left and right (m), their y being
    +-FOOT_Y; step_starts: (N,) s, start of each single-support phase; base_y: (T,) m pelvis
    y; zmp_y: (T,) m the lateral ZMP reference; legs: (T, 2, 2) m each leg's ankle from its
    hip pitch axis, x and z in the leg's rolled plane (the sagittal IK's input).
    """

    params: GaitParams
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    base: np.ndarray
    com: np.ndarray
    zmp: np.ndarray
    stance: np.ndarray
    swing: np.ndarray
    feet: np.ndarray
    step_starts: np.ndarray
    base_y: np.ndarray
    zmp_y: np.ndarray
    legs: np.ndarray


def preview_gains(
    dt: float, zc: float, horizon: int, qe: float = 1.0, r: float = 1e-6
) -> tuple[float, np.ndarray, np.ndarray]:
    """Preview-control gains of the cart-table model (Kajita et al. 2003, Katayama's form).

    Returns (Gi, Gx (3,), Gd (horizon,)) for u_k = -Gi sum(e) - Gx x_k - sum_j Gd[j] p_ref[k+j],
    where x = (c, c', c''), u = c''' and p = c - zc / g c''.
    """
    A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([[dt**3 / 6], [dt * dt / 2], [dt]])
    C = np.array([[1.0, 0.0, -zc / GRAVITY]])
    At = np.block([[np.eye(1), C @ A], [np.zeros((3, 1)), A]])
    Bt = np.vstack([C @ B, B])
    It = np.array([[1.0], [0.0], [0.0], [0.0]])
    Q = qe * It @ It.T
    P = scipy.linalg.solve_discrete_are(At, Bt, Q, np.array([[r]]))
    S = float(r + (Bt.T @ P @ Bt)[0, 0])
    K = (Bt.T @ P @ At) / S
    Ac = At - Bt @ K
    X = -Ac.T @ P @ It
    Gd = np.empty(horizon)
    Gd[0] = -K[0, 0]
    for j in range(1, horizon):
        Gd[j] = float((Bt.T @ X)[0, 0]) / S
        X = Ac.T @ X
    return float(K[0, 0]), K[0, 1:].copy(), Gd


def _com_by_preview(zmp_ref: np.ndarray, dt: float, zc: float, horizon: int) -> np.ndarray:
    """CoM x (T,) m whose cart-table ZMP follows zmp_ref (T,) m."""
    Gi, Gx, Gd = preview_gains(dt, zc, horizon)
    A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([dt**3 / 6, dt * dt / 2, dt])
    padded = np.concatenate([zmp_ref, np.full(horizon, zmp_ref[-1])])
    # Future references enter as a sliding window: (T, horizon) @ (horizon,) at once.
    preview = np.lib.stride_tricks.sliding_window_view(padded[1:], horizon)[: len(zmp_ref)] @ Gd
    x = np.array([zmp_ref[0], 0.0, 0.0])
    err_sum = 0.0
    out = np.empty(len(zmp_ref))
    for k in range(len(zmp_ref)):
        out[k] = x[0]
        err_sum += x[0] - zc / GRAVITY * x[2] - zmp_ref[k]
        u = -Gi * err_sum - Gx @ x - preview[k]
        x = A @ x + B * u
    return out


def _smooth(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk blend 0 -> 1 on s in [0, 1] (zero velocity and acceleration at the ends)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def footholds(p: GaitParams) -> tuple[list[int], list[float]]:
    """Swing foot (0 left, 1 right) and landing ankle x of each step; the last one closes."""
    feet, xs = [], []
    for i in range(1, p.steps + 1):
        feet.append(1 if i % 2 else 0)  # the right foot steps first
        xs.append((i - 1 if i == p.steps else i) * p.step_length)
    return feet, xs


def _feet_and_zmp(p: GaitParams, t: np.ndarray) -> tuple[np.ndarray, ...]:
    T = len(t)
    feet = np.zeros((T, 2, 2))
    feet[:, :, 1] = ANKLE_HEIGHT
    stance = np.zeros(T, dtype=np.int64)
    swing = np.zeros(T, dtype=np.int64)
    zmp = np.zeros(T)
    pos = [0.0, 0.0]
    swing_feet, targets = footholds(p)
    starts = []
    # ZMP: between the soles while standing, under the stance sole in single support, moving
    # linearly from one support to the next in double support.
    zmp_prev = SOLE_CENTRE_X
    t0 = p.stand_start_s
    zmp[:] = SOLE_CENTRE_X
    for i, (f, target) in enumerate(zip(swing_feet, targets, strict=True)):
        stance_x = pos[1 - f] + SOLE_CENTRE_X
        ds = (t >= t0) & (t < t0 + p.double_s)
        zmp[ds] = zmp_prev + (stance_x - zmp_prev) * (t[ds] - t0) / p.double_s
        ts = t0 + p.double_s
        starts.append(ts)
        ss = (t >= ts) & (t < ts + p.single_s)
        zmp[ss] = stance_x
        s = (t[ss] - ts) / p.single_s
        start_x = pos[f]
        # The foot lifts and lands straight up and down (no forward motion in the first and
        # last SWING_VERTICAL share of the swing), and its height is a plain raised cosine:
        # it leaves and meets the ground at zero vertical speed yet within tens of ms, where a
        # minimum-jerk height skims within 1 mm of the ground for the last 0.12 s (a walker
        # 1 mm low then touches down 0.12 s early, the foot still sliding forward).
        reach = (s - SWING_VERTICAL) / (1 - 2 * SWING_VERTICAL)
        feet[ss, f, 0] = start_x + (target - start_x) * _smooth(reach)
        feet[ss, f, 1] = (
            ANKLE_HEIGHT
            + p.swing_height * 0.5 * (1 - np.cos(2 * np.pi * s))
            + LANDING_HOVER_M * _smooth((s - 0.5) / 0.5)
        )
        # Set down: from the hover to the ground in the first LANDING_S of double support.
        land = (t >= ts + p.single_s) & (t < ts + p.single_s + LANDING_S)
        feet[land, f, 1] += LANDING_HOVER_M * (1 - _smooth((t[land] - ts - p.single_s) / LANDING_S))
        later = t >= ts + p.single_s
        feet[later, f, 0] = target
        stance[ss] = 2 - f  # 1 = left stands while the right swings
        swing[ss] = i + 1
        pos[f] = target
        zmp_prev = stance_x
        t0 = ts + p.single_s
        zmp[t >= t0] = stance_x
    end = 0.5 * (pos[0] + pos[1]) + SOLE_CENTRE_X
    ds = t >= t0
    zmp[ds] = zmp_prev + (end - zmp_prev) * np.clip((t[ds] - t0) / p.double_s, 0.0, 1.0)
    return feet, stance, swing, zmp, np.array(starts)


def _lateral_zmp(p: GaitParams, t: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """ZMP y (T,) m: 0 between the feet while standing, ZMP_INSET_Y inside the stance ankle in
    single support, moving linearly from one to the next in double support."""
    side = FOOT_Y - ZMP_INSET_Y
    target = np.where(stance == 1, side, np.where(stance == 2, -side, np.nan))
    walk_end = p.duration_s - p.stand_end_s
    target[(t < p.stand_start_s) | (t >= walk_end)] = 0.0
    known = ~np.isnan(target)
    return np.interp(t, t[known], target[known])


def leg_ik(hip_to_ankle: np.ndarray) -> np.ndarray:
    """Sagittal leg IK with the pelvis level and the foot flat.

    hip_to_ankle: (T, 2) x, z (m) from the hip pitch axis to the ankle. Returns (T, 3) hip
    pitch, knee, ankle pitch (rad). A rotation by theta about y turns the angle of an (x, z)
    vector by -theta, so the angles below subtract.
    """
    a, b = np.linalg.norm(_THIGH), np.linalg.norm(_SHIN)
    ang_u = np.arctan2(_THIGH[1], _THIGH[0])
    ang_s = np.arctan2(_SHIN[1], _SHIN[0])
    d2 = np.sum(hip_to_ankle**2, axis=1)
    cos_delta = np.clip((d2 - a * a - b * b) / (2 * a * b), -1.0, 1.0)
    knee = np.arccos(cos_delta) - (ang_u - ang_s)
    # w = u + R(knee) s, the ankle in the thigh's frame.
    wx = _THIGH[0] + _SHIN[0] * np.cos(knee) + _SHIN[1] * np.sin(knee)
    wz = _THIGH[1] - _SHIN[0] * np.sin(knee) + _SHIN[1] * np.cos(knee)
    hip = np.arctan2(wz, wx) - np.arctan2(hip_to_ankle[:, 1], hip_to_ankle[:, 0])
    hip = (hip + np.pi) % (2 * np.pi) - np.pi
    return np.stack([hip, knee, -(hip + knee)], axis=1)


def leg_ik_one(dx: float, dz: float) -> tuple[float, float, float]:
    """`leg_ik` for one leg and one sample, in plain floats (the per-step controller's)."""
    a, b = _A, _B
    cos_delta = min(1.0, max(-1.0, (dx * dx + dz * dz - a * a - b * b) / (2 * a * b)))
    knee = math.acos(cos_delta) - _KNEE_OFFSET
    c, s = math.cos(knee), math.sin(knee)
    wx = _TX + _SX * c + _SZ * s
    wz = _TZ - _SX * s + _SZ * c
    hip = math.atan2(wz, wx) - math.atan2(dz, dx)
    hip = (hip + math.pi) % (2 * math.pi) - math.pi
    return hip, knee, -(hip + knee)


def _legs(base: np.ndarray, p: GaitParams, feet: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hip roll (T, 2) rad and the sagittal IK's input (T, 2, 2) m of both legs.

    base: (T, 2) pelvis x, y (m), level at p.pelvis_height; feet: (T, 2, 2) ankle x, z. The
    leg from the hip roll axis (y = +-HIP_Y) to the ankle (y = +-FOOT_Y) is rolled by
    atan2(dy, -dz) into its own plane, where the ankle lies r = |(dy, dz)| below the axis.
    """
    T = len(base)
    roll = np.empty((T, 2))
    planar = np.empty((T, 2, 2))
    for f, sign in enumerate((1.0, -1.0)):
        dx = feet[:, f, 0] - base[:, 0]
        dy = sign * FOOT_Y - (base[:, 1] + sign * HIP_Y)
        dz = feet[:, f, 1] - p.pelvis_height
        roll[:, f] = np.arctan2(dy, -dz)
        planar[:, f, 0] = dx - HIP_PITCH[0]
        planar[:, f, 1] = -np.hypot(dy, dz) - HIP_PITCH[1]
    return roll, planar


def _joint_angles(base: np.ndarray, p: GaitParams, feet: np.ndarray) -> np.ndarray:
    """Joint angles (T, J) rad for pelvis x, y (T, 2) m and ankles (T, 2, 2) m (`_legs`)."""
    T = len(base)
    q = np.zeros((T, len(JOINT_NAMES)))
    for name, value in REST_POSE.items():
        q[:, JOINT_NAMES.index(name)] = value
    roll, planar = _legs(base, p, feet)
    for f, side in enumerate(("l", "r")):
        angles = leg_ik(planar[:, f])
        for k, part in enumerate(("hpy", "kny", "aky")):
            q[:, JOINT_NAMES.index(f"{side}_leg_{part}")] = angles[:, k]
        q[:, JOINT_NAMES.index(f"{side}_leg_hpx")] = roll[:, f]
        q[:, JOINT_NAMES.index(f"{side}_leg_akx")] = -roll[:, f]  # the foot stays flat
    return q


def _multibody_zmp(com_model: object, q: np.ndarray, base: np.ndarray, p: GaitParams) -> np.ndarray:
    """ZMP x, y (T, 2) m of the planned motion from every link's CoM (link rotations
    neglected); base: (T, 2) pelvis x, y (m)."""
    local, mass = com_model.link_coms(q)
    local, mass = local.numpy(), mass.numpy()
    z = local[:, :, 2] + p.pelvis_height
    zdd = np.gradient(np.gradient(z, p.dt, axis=0), p.dt, axis=0)
    out = np.empty((len(base), 2))
    for a in (0, 1):
        x = local[:, :, a] + base[:, a, None]
        xdd = np.gradient(np.gradient(x, p.dt, axis=0), p.dt, axis=0)
        out[:, a] = (((zdd + GRAVITY) * x - xdd * z) @ mass) / ((zdd + GRAVITY) @ mass)
    return out


def plan_walk(params: GaitParams | None = None) -> GaitPlan:
    """Plan the walk: ZMP reference -> CoM by preview control -> pelvis x, y and joint angles."""
    p = GaitParams() if params is None else params
    T = round(p.duration_s / p.dt) + 1
    t = np.arange(T) * p.dt
    feet, stance, swing, zmp_x, starts = _feet_and_zmp(p, t)
    zmp = np.stack([zmp_x, _lateral_zmp(p, t, stance)], axis=1)
    com_model = CenterOfMass()
    q0 = _joint_angles(np.zeros((1, 2)), p, feet[:1])
    zc = p.pelvis_height + float(com_model.position(q0)[0, 2])
    horizon = round(p.preview_s / p.dt)
    com = np.stack([_com_by_preview(zmp[:, a], p.dt, zc, horizon) for a in (0, 1)], axis=1)
    base = com.copy()
    for _ in range(p.zmp_iterations):
        for _ in range(3):  # fixed point: pelvis x, y so that the whole-body CoM lands on com
            q = _joint_angles(base, p, feet)
            base = com - com_model.position(q).numpy()[:, :2]
        # Second stage (Kajita 2003, sec. 4): the cart-table model ignores how the legs
        # swing; preview the multi-body ZMP's error and shift the CoM to cancel it.
        q = _joint_angles(base, p, feet)
        error = zmp - _multibody_zmp(com_model, q, base, p)
        error[:5] = 0.0  # one-sided differences at the ends are not accelerations
        error[-5:] = 0.0
        com = com + np.stack(
            [_com_by_preview(error[:, a], p.dt, zc, horizon) for a in (0, 1)], axis=1
        )
    for _ in range(3):
        q = _joint_angles(base, p, feet)
        base = com - com_model.position(q).numpy()[:, :2]
    q = _joint_angles(base, p, feet)
    local = com_model.position(q).numpy()
    com3 = np.concatenate([base + local[:, :2], p.pelvis_height + local[:, 2:3]], axis=1)
    pose = np.stack([base[:, 0], np.full(T, p.pelvis_height), np.zeros(T)], axis=1)
    qd = np.gradient(q, p.dt, axis=0)
    legs = _legs(base, p, feet)[1]
    return GaitPlan(
        p, t, q, qd, pose, com3, zmp[:, 0], stance, swing, feet, starts, base[:, 1], zmp[:, 1],
        legs,
    )  # fmt: skip
