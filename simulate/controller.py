"""The joint controller: feed-forward torque plus PD, clamped to the effort limits.

tau = clip(tau_ff + kp (q_ref - q) + kd (qd_ref - qd), -effort, effort), every 1 ms. The
feed-forward comes from a nominal position-controlled pass (see feedforward.py); without it a
pure PD walker of this stiffness falls within seconds. balance.py adds the two loops that
close the plan on the robot's actual state.
"""

from __future__ import annotations

import numpy as np

from trajcheck.core.robot import JOINT_NAMES, joint

__all__ = ["EFFORT_LIMITS", "KD", "KP", "pd_torque"]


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
KD = np.array([_gains(n)[1] for n in JOINT_NAMES])
#: Effort limits (J,) N m: PyBullet does not enforce the URDF's, so the controller does.
EFFORT_LIMITS = np.array([joint(n).effort for n in JOINT_NAMES])


def pd_torque(
    q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray, tau_ff: np.ndarray
) -> np.ndarray:
    """Joint torques (J,) N m from positions q (J,) rad, velocities qd (J,) rad/s, their
    references and the feed-forward tau_ff (J,) N m."""
    tau = tau_ff + KP * (q_ref - q) + KD * (qd_ref - qd)
    return np.clip(tau, -EFFORT_LIMITS, EFFORT_LIMITS)
