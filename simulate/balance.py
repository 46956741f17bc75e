"""Balance feedback on top of the open-loop plan: the walker's two corrective loops.

The feed-forward + PD recipe replays a plan without looking at where the robot actually is;
a few millimetres of slip or a heavier shank then add up to a fall. Two loops close it:

- ankle feedback: where the pelvis runs ahead of (or behind) the plan relative to the feet on
  the ground, the stance ankles add torque that moves the ZMP to pull it back (a CoM-ZMP
  feedback in the spirit of Kajita et al. 2010, with the pelvis as the CoM's proxy);
- foot force difference control (Kajita et al. 2010): in double support, the leg carrying
  more than the plan's share of the weight is shortened and the other lengthened, by moving
  the ankle targets apart in height and solving the leg IK again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.simulate.gait import HIP_PITCH, SOLE_CENTRE_X, GaitPlan, leg_ik_one

__all__ = ["BALANCE_KD", "BALANCE_KP", "FFDC_GAIN", "FFDC_TAU", "Balancer"]

#: Ankle feedback: N m per m of pelvis-to-feet error, N m per m/s of pelvis velocity error.
BALANCE_KP = 3000.0
BALANCE_KD = 1200.0
#: Foot force difference control: m/s of leg-length change per N of error; leak time (s).
FFDC_GAIN = 2e-4
FFDC_TAU = 0.1
ANKLES = [JOINT_NAMES.index("l_leg_aky"), JOINT_NAMES.index("r_leg_aky")]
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
    ground; rel_ref: (T,) m planned pelvis x relative to them; rel_ref_v: (T,) m/s planned
    pelvis velocity; feet: (T, 2, 2) ankle x, z (m); hips: (T, 2) hip pitch axis x, z (m);
    share: (T,) the left foot's planned share of the weight in double support.
    """

    stance: np.ndarray
    support: np.ndarray
    rel_ref: np.ndarray
    rel_ref_v: np.ndarray
    feet: np.ndarray
    hips: np.ndarray
    share: np.ndarray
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
        base_x = lerp(plan.base[:, 0], s, dt)
        rel_ref = base_x - np.sum(feet[:, :, 0] * support, axis=1)
        rel_ref_v = np.gradient(base_x, sim_dt)
        hip_z = plan.params.pelvis_height + HIP_PITCH[1]
        hips = np.stack([base_x + HIP_PITCH[0], np.full(T, hip_z)], axis=1)
        # The ZMP's place between the soles sets how the weight should split.
        zmp = lerp(plan.zmp, s, dt)
        gap = feet[:, 1, 0] - feet[:, 0, 0]
        safe = np.where(gap == 0, 1.0, gap)
        share = np.where(
            np.abs(gap) > 0.01, np.clip(1 - (zmp - SOLE_CENTRE_X - feet[:, 0, 0]) / safe, 0, 1), 0.5
        )
        return cls(stance, support, rel_ref, rel_ref_v, feet, hips, share)

    def __post_init__(self) -> None:
        # The per-step loop reads plain floats: numpy's per-element indexing costs more than
        # the arithmetic (docs/benchmarks.md#simulator).
        self._rows = list(
            zip(
                self.stance.tolist(),
                self.support.tolist(),
                self.rel_ref.tolist(),
                self.rel_ref_v.tolist(),
                self.share.tolist(),
                self.feet.tolist(),
                self.hips.tolist(),
                strict=True,
            )
        )

    def step(
        self,
        k: int,
        pelvis_x: float,
        pelvis_vx: float,
        feet_x: tuple[float, float],
        forces: tuple[float, float],
        q_ref: np.ndarray,
        tau_ff: np.ndarray,
        sim_dt: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Corrected (q_ref (J,) rad, tau_ff (J,) N m) for sim step k.

        pelvis_x (m), pelvis_vx (m/s): measured; feet_x: (2,) m ankle x; forces: (2,) N normal
        forces on the left and right foot.
        """
        stance, (wl, wr), rel_ref, rel_ref_v, share, feet, hips = self._rows[k]
        e = pelvis_x - feet_x[0] * wl - feet_x[1] * wr - rel_ref
        ed = pelvis_vx - rel_ref_v
        dF = forces[0] - forces[1]
        dF_ref = (2 * share - 1) * (forces[0] + forces[1]) if stance == 0 else dF
        self.dz += sim_dt * (FFDC_GAIN * (dF - dF_ref) - self.dz / FFDC_TAU)
        qr = q_ref.copy()
        if abs(self.dz) > 1e-6:
            hx, hz = hips
            (lx, lz), (rx, rz) = feet
            qr[LEG_PITCH] = (
                *leg_ik_one(lx - hx, lz + self.dz / 2 - hz),
                *leg_ik_one(rx - hx, rz - self.dz / 2 - hz),
            )
        tau = tau_ff.copy()
        u = BALANCE_KP * e + BALANCE_KD * ed
        tau[ANKLES[0]] += u * wl
        tau[ANKLES[1]] += u * wr
        return qr, tau
