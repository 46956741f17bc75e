"""Balance feedback on top of the open-loop plan: the walker's two corrective loops.

The feed-forward + PD recipe replays a plan without looking at where the robot actually is;
a few millimetres of slip or a heavier shank then add up to a fall. Two loops close it:

- ankle feedback: where the pelvis runs ahead of (or behind, or beside) the plan relative to
  the feet on the ground, the stance ankles' pitch and roll joints add torque that moves the
  ZMP to pull it back (a CoM-ZMP feedback in the spirit of Kajita et al. 2010, with the pelvis
  as the CoM's proxy), in both planes with the same gains;
- foot force difference control (Kajita et al. 2010): in double support, the leg carrying
  more than the plan's share of the weight is shortened and the other lengthened, by moving
  the ankle targets apart in height and solving the leg IK again.

And the swing foot is levelled: its ankle takes out the pelvis's roll and pitch, its leg the
hip's height error, so it lands flat and on time (a foot that lands on its edge or early
takes the weight within milliseconds off a position-stiff leg and rings the joints).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.simulate.gait import FOOT_Y, HIP_Y, SOLE_CENTRE_X, GaitPlan, leg_ik_one

__all__ = ["BALANCE_KD", "BALANCE_KP", "FFDC_GAIN", "FFDC_TAU", "Balancer"]

#: Ankle feedback: N m per m of pelvis-to-feet error, N m per m/s of pelvis velocity error.
BALANCE_KP = 3000.0
BALANCE_KD = 1200.0
#: Foot force difference control: m/s of leg-length change per N of error; leak time (s).
FFDC_GAIN = 2e-4
FFDC_TAU = 0.1
ANKLES = [JOINT_NAMES.index("l_leg_aky"), JOINT_NAMES.index("r_leg_aky")]
ANKLE_ROLLS = [JOINT_NAMES.index("l_leg_akx"), JOINT_NAMES.index("r_leg_akx")]
#: Swing foot levelling fades in over this time (s) after lift-off and out after touch-down.
LEVEL_FADE_S = 0.15
LEG_PITCH = [JOINT_NAMES.index(f"{side}_leg_{j}") for side in "lr" for j in ("hpy", "kny", "aky")]


def lerp(arr: np.ndarray, s: np.ndarray, dt: float) -> np.ndarray:
    """arr (T, ...) sampled every dt s, read at times s (M,) s by linear interpolation."""
    x = s / dt
    i0 = np.clip(np.floor(x).astype(np.int64), 0, len(arr) - 2)
    w = np.clip(x - i0, 0.0, 1.0).reshape(-1, *([1] * (arr.ndim - 1)))
    return arr[i0] * (1 - w) + arr[i0 + 1] * w


@dataclass
class Balancer:
    """The loops' references for one run, read from `plan` at plan times s (T,) s.

    stance: (T,) 0 both feet, 1 left, 2 right; support: (T, 2) weights of the feet on the
    ground; rel_ref: (T, 2) m planned pelvis x, y relative to them; rel_ref_v: (T, 2) m/s
    planned pelvis velocity; legs: (T, 2, 2) m each ankle from its hip pitch axis in the leg's
    plane (`GaitPlan.legs`); share: (T,) the left foot's planned share of the weight in double
    support; level: (T, 2) how much of the pelvis's tilt and height error each leg takes out
    (1 in swing, fading in after lift-off and out after touch-down), so the swing foot meets
    the ground flat and on time whatever the body's roll, pitch and height; pelvis_z: m the
    planned pelvis height.
    """

    stance: np.ndarray
    support: np.ndarray
    rel_ref: np.ndarray
    rel_ref_v: np.ndarray
    legs: np.ndarray
    share: np.ndarray
    level: np.ndarray
    pelvis_z: float
    dz: float = 0.0

    @classmethod
    def for_plan(cls, plan: GaitPlan, s: np.ndarray, sim_dt: float) -> Balancer:
        """References for a run that reads `plan` at times s (T,) s, one per sim step."""
        dt = plan.params.dt
        T = len(s)
        stance = plan.stance[np.clip(np.round(s / dt).astype(np.int64), 0, len(plan.t) - 1)]
        support = np.stack([stance != 2, stance != 1], axis=1).astype(float)
        support /= support.sum(axis=1, keepdims=True)
        feet = lerp(plan.feet, s, dt)
        base = lerp(np.stack([plan.base[:, 0], plan.base_y], axis=1), s, dt)
        feet_xy = np.stack([feet[:, :, 0], np.broadcast_to([FOOT_Y, -FOOT_Y], (T, 2))], axis=2)
        rel_ref = base - np.einsum("tf,tfa->ta", support, feet_xy)
        rel_ref_v = np.gradient(base, sim_dt, axis=0)
        # The ZMP's place between the soles sets how the weight should split.
        zmp = lerp(plan.zmp, s, dt)
        gap = feet[:, 1, 0] - feet[:, 0, 0]
        safe = np.where(gap == 0, 1.0, gap)
        share = np.where(
            np.abs(gap) > 0.01, np.clip(1 - (zmp - SOLE_CENTRE_X - feet[:, 0, 0]) / safe, 0, 1), 0.5
        )
        swinging = np.stack([stance == 2, stance == 1], axis=1).astype(float)
        n = max(round(LEVEL_FADE_S / sim_dt), 1)
        # A causal moving average: linear ramps that start at lift-off and at touch-down.
        c = np.cumsum(np.vstack([np.zeros((n, 2)), swinging]), axis=0)
        level = (c[n:] - c[:-n]) / n
        return cls(stance, support, rel_ref, rel_ref_v, lerp(plan.legs, s, dt), share, level,
                   plan.params.pelvis_height)  # fmt: skip

    def __post_init__(self) -> None:
        # The per-step loop reads plain floats: numpy's per-element indexing costs more than
        # the arithmetic. One flat list of floats, not a list of rows: floats are not tracked
        # by the garbage collector, while ~80 000 row lists and tuples per run set off one full
        # collection of the whole heap per walk (0.16-0.27 s, 6-10 % of a 10 s walk; measured,
        # docs/benchmarks.md#simulator).
        T = len(self.stance)
        cols = (self.stance, self.support, self.rel_ref, self.rel_ref_v, self.share,
                self.legs, self.level)  # fmt: skip
        table = np.concatenate([np.reshape(c, (T, -1)).astype(float) for c in cols], axis=1)
        self._width = table.shape[1]
        self._flat = table.ravel().tolist()

    def step(
        self,
        k: int,
        pelvis: tuple[float, ...],
        pelvis_quat: tuple[float, ...],
        pelvis_v: tuple[float, ...],
        feet: tuple[tuple[float, ...], tuple[float, ...]],
        forces: tuple[float, float],
        q_ref: np.ndarray,
        tau_ff: np.ndarray,
        sim_dt: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Corrected (q_ref (J,) rad, tau_ff (J,) N m) for sim step k.

        pelvis (m), pelvis_quat (xyzw), pelvis_v (m/s): measured position, orientation and
        velocity; feet: left and right ankle positions (x, y, ...) m; forces: (2,) N normal
        forces on the left and right foot.
        """
        n = self._width
        row = self._flat[k * n : (k + 1) * n]
        stance, wl, wr, ref_x, ref_y, ref_vx, ref_vy, share, lx, lz, rx, rz, lvl_l, lvl_r = row
        level = (lvl_l, lvl_r)
        (left_x, left_y, *_), (right_x, right_y, *_) = feet
        e = pelvis[0] - left_x * wl - right_x * wr - ref_x
        ed = pelvis_v[0] - ref_vx
        ey = pelvis[1] - left_y * wl - right_y * wr - ref_y
        edy = pelvis_v[1] - ref_vy
        dF = forces[0] - forces[1]
        dF_ref = (2 * share - 1) * (forces[0] + forces[1]) if stance == 0 else dF
        self.dz += sim_dt * (FFDC_GAIN * (dF - dF_ref) - self.dz / FFDC_TAU)
        qr = q_ref.copy()
        lz, rz = lz + self.dz / 2, rz - self.dz / 2
        if level[0] or level[1]:
            # Small angles: the sole's roll is the pelvis's plus hpx + akx, its pitch the
            # pelvis's plus hpy + kny + aky; the swing ankle takes the pelvis's tilt out, and
            # the swing leg its hip's height error (the hip roll axes lie HIP_Y to either
            # side of the pelvis origin), so the foot meets the ground flat and on time.
            qx, qy, _, qw = pelvis_quat
            roll, pitch = 2 * qx * qw, 2 * qy * qw
            dh = pelvis[2] - self.pelvis_z
            qr[LEG_PITCH] = (
                *leg_ik_one(lx, lz - level[0] * (dh + HIP_Y * roll)),
                *leg_ik_one(rx, rz - level[1] * (dh - HIP_Y * roll)),
            )
            for f in (0, 1):
                qr[ANKLE_ROLLS[f]] -= level[f] * roll
                qr[ANKLES[f]] -= level[f] * pitch
        elif abs(self.dz) > 1e-6:
            qr[LEG_PITCH] = (*leg_ik_one(lx, lz), *leg_ik_one(rx, rz))
        tau = tau_ff.copy()
        u = BALANCE_KP * e + BALANCE_KD * ed
        tau[ANKLES[0]] += u * wl
        tau[ANKLES[1]] += u * wr
        uy = BALANCE_KP * ey + BALANCE_KD * edy
        tau[ANKLE_ROLLS[0]] -= uy * wl
        tau[ANKLE_ROLLS[1]] -= uy * wr
        return qr, tau
