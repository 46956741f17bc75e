"""How humanlike a simulated walk is: the measures of issue 12's acceptance, on one run.

- sway: the whole-body CoM's lateral excursion (peak to peak, m) and, per single-support
  phase, its mean y (m): a walk that balances over each stance foot sways toward it, step
  after step (left stance y > 0, right stance y < 0);
- tilt: the pelvis's largest |roll| and |pitch| (rad);
- chatter: per joint, the RMS (rad) of the true joint position's content above CHATTER_HZ,
  to compare with the position sensor's noise (`RecordingOptions.position_noise`);
- advance: pelvis x at the end minus at the start (m), against the plan's distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from trajcheck.core.kinematics import CenterOfMass
from trajcheck.simulate.run import RunResult, roll_pitch_yaw
from trajcheck.simulate.world import DT

__all__ = ["CHATTER_HZ", "GaitQuality", "gait_quality"]

#: Joint motion above this frequency (Hz) is chatter: a walk's joint angles have next to none.
CHATTER_HZ = 20.0
#: A foot is off the ground when its normal force is below this (N).
UNLOADED_N = 20.0
#: The filter's start and end transients (s) are left out of the chatter RMS.
_EDGE_S = 0.2


@dataclass(frozen=True)
class GaitQuality:
    """The measures of one run (see the module docstring); stance_sway: (S, 2) per
    single-support phase, the stance foot (0 left, 1 right) and the CoM's mean y (m) in it;
    chatter: (J,) rad, JOINT_NAMES order."""

    sway_pp_m: float
    stance_sway: np.ndarray
    max_roll_rad: float
    max_pitch_rad: float
    max_yaw_rad: float
    chatter: np.ndarray
    advance_m: float
    planned_m: float

    @property
    def sways_with_steps(self) -> bool:
        """Every single-support phase's CoM lies on its stance foot's side."""
        s = self.stance_sway
        return len(s) > 0 and bool(np.all(np.where(s[:, 0] == 0, s[:, 1] > 0, s[:, 1] < 0)))

    @property
    def advance_error(self) -> float:
        """Advance over planned distance, minus 1."""
        return self.advance_m / self.planned_m - 1.0


def _single_support(fz: np.ndarray) -> list[tuple[int, int, int]]:
    """(stance foot, first, last + 1) of each run of samples with exactly one foot loaded;
    fz: (T, 2) N."""
    one = (fz > UNLOADED_N).sum(axis=1) == 1
    foot = np.argmax(fz, axis=1)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], one.astype(int), [0]])))
    return [(int(foot[a]), int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def gait_quality(run: RunResult) -> GaitQuality:
    """The measures of `run` (a run with foot sensors)."""
    com = CenterOfMass().position(run.q, run.base_pos, run.base_quat).numpy()
    phases = [(f, a, b) for f, a, b in _single_support(run.foot_wrench[:, :, 2]) if b - a > 100]
    sway = np.array([(f, com[a:b, 1].mean()) for f, a, b in phases]).reshape(-1, 2)
    rpy = np.abs(roll_pitch_yaw(run.base_quat)).max(axis=0)
    b, a = scipy.signal.butter(4, CHATTER_HZ * 2 * DT, "highpass")
    edge = round(_EDGE_S / DT)
    high = scipy.signal.filtfilt(b, a, run.q, axis=0)[edge:-edge]
    return GaitQuality(
        sway_pp_m=float(np.ptp(com[:, 1])),
        stance_sway=sway,
        max_roll_rad=float(rpy[0]),
        max_pitch_rad=float(rpy[1]),
        max_yaw_rad=float(rpy[2]),
        chatter=np.sqrt(np.mean(high**2, axis=0)),
        advance_m=float(run.base_pos[-1, 0] - run.base_pos[0, 0]),
        planned_m=float(run.truth["planned_distance_m"]),
    )
