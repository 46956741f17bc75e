"""The joint controller: feed-forward torque plus PD, clamped to the effort limits.

tau = clip(tau_ff + kp (q_ref - q) + kd (qd_ref - qd), -effort, effort), every 1 ms. The
feed-forward comes from a nominal position-controlled pass (see feedforward.py); without it a
pure PD walker of this stiffness falls within seconds. balance.py adds the two loops that
close the plan on the robot's actual state.
"""

from __future__ import annotations

import numpy as np

from trajcheck.core.robot import JOINT_NAMES, joint
from trajcheck.simulate.gait import GaitParams
from trajcheck.simulate.scenario import JOINT_INERTIA

__all__ = ["EFFORT_LIMITS", "KD", "KD_STEP_RATIO", "KP", "pd_torque"]


def _gains(name: str) -> tuple[float, float]:
    """(kp N m/rad, kd N m s/rad) by joint group."""
    if "_leg_ak" in name:
        return 2500.0, 10.0
    if "_leg_" in name:
        return 5000.0, 40.0
    if name.startswith("back_"):
        return 3000.0, 30.0
    if name.startswith("neck_"):
        return 50.0, 0.5
    return 500.0, 5.0  # arms


KP = np.array([_gains(n)[0] for n in JOINT_NAMES])
#: PD damping is applied explicitly (read qd, apply torque, step), so on a joint of inertia I a
#: kd above about I / dt overshoots every step. The wrists (I = 0.003 kg m^2) at kd 5 (1.7 I/dt)
#: drove a 500 Hz limit cycle through the whole standing robot: the feet's summed normal force
#: alternated by +-147 N from one 1 ms step to the next. kd is held to KD_STEP_RATIO I / dt
#: (then +-0.5 N, the contact solver's own noise).
KD_STEP_RATIO = 0.5
_DT = GaitParams().dt  # s: the plan's step is the physics step
KD = np.array([min(_gains(n)[1], KD_STEP_RATIO * JOINT_INERTIA[n] / _DT) for n in JOINT_NAMES])
#: Effort limits (J,) N m: PyBullet does not enforce the URDF's, so the controller does.
EFFORT_LIMITS = np.array([joint(n).effort for n in JOINT_NAMES])
_LOWER = -EFFORT_LIMITS


def pd_torque(
    q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray, tau_ff: np.ndarray
) -> np.ndarray:
    """Joint torques (J,) N m from positions q (J,) rad, velocities qd (J,) rad/s, their
    references and the feed-forward tau_ff (J,) N m."""
    tau = tau_ff + KP * (q_ref - q) + KD * (qd_ref - qd)
    # np.minimum/np.maximum in place: np.clip's dispatch costs more than the arithmetic here.
    np.maximum(tau, _LOWER, out=tau)
    return np.minimum(tau, EFFORT_LIMITS, out=tau)
