"""Which joint is at fault: the joints ranked by the evidence of their own cause channels
(docs/method.md §7.2).

A pure function of one run's per-channel scores (`RunScores.channel_excess`, the score of each
channel alone against its normal band, > 1 beyond it) on the rows that carry the alarm. The
evidence is the channels that name a cause rather than a consequence:

- the torque residual `<joint>.residual` (measured effort minus the nominal robot's inverse
  dynamics of the measured motion, `trajcheck.ingest.dynamics`): a damped or rubbing joint, a
  weak actuator or a mis-scaled torque sensor shows at that joint, a heavier link at the joints
  that carry it, while the controller's reaction elsewhere (changed motion, changed effort)
  stays consistent with the nominal dynamics and leaves the residuals normal;
- the position `<joint>.position` on the rows where the joint's velocity stays in its band: an
  encoder bias moves the reading, not the robot; a joint moved in reaction deviates in both.

Each joint's score is the sum over the rows of those channels' excess above 1 (max(excess - 1,
0), so merely noisy channels do not accumulate), sorted; then a joint below the leader on its
chain with at least `DESCEND_RATIO` of its score is named first (a heavier link loads its
parent joint and every joint above it). Joints whose channels the model lacks get no score;
joints with at least `TIE_RATIO` of a joint's score are named in its `ambiguous_with`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from trajcheck.eval.detect.scoring import ScoringModel

__all__ = ["JointEvidence", "alarm_rows", "explain_joints", "rank_joints", "top_joints"]

#: The channel kinds of a joint read by the ranking (docs/method.md §7.2).
KINDS = ("residual", "position", "velocity", "effort")
#: Scores within this ratio of each other are reported as not told apart.
TIE_RATIO = 0.8
#: A joint below the leader on its chain with at least this share of the leader's evidence is
#: named first: a heavier link loads its parent joint and every joint above it (docs/method.md
#: §7.2), so the leader's evidence is explained by the lower joint, not the other way round.
DESCEND_RATIO = 0.7
#: The fault hypotheses are fitted on at most this many of the rows (evenly spaced).
MAX_FIT_ROWS = 2000


@dataclass(frozen=True)
class JointEvidence:
    """One joint's evidence in one run.

    score: the ranking score (summed cause evidence); residual, position, velocity, effort:
    each channel's summed excess above 1 over the rows (NaN where the model lacks it);
    onset_s: the first row time (s, the run's t) with cause evidence (NaN in the hypotheses'
    ranking, which does not use onsets); ambiguous_with: joints
    not told apart from this one; cause, amplitude: the fault hypothesis that explains the
    run best at this joint and its fitted amplitude (`hypotheses.Explanation`; "" and NaN
    where the ranking read the channels' excess alone).
    """

    joint: str
    score: float
    residual: float
    position: float
    velocity: float
    effort: float
    onset_s: float
    ambiguous_with: tuple[str, ...] = ()
    cause: str = ""
    amplitude: float = float("nan")


def _by_joint(channels: list[str]) -> dict[str, dict[str, int]]:
    """joint -> {kind: column} for the `<joint>.<kind>` channels (CoM and sensors left out)."""
    out: dict[str, dict[str, int]] = {}
    for i, ch in enumerate(channels):
        head, _, kind = ch.rpartition(".")
        if kind in KINDS and head and "." not in head and head != "com":
            out.setdefault(head, {})[kind] = i
    return out


def rank_joints(
    excess: np.ndarray, channels: list[str], rows: np.ndarray, t: np.ndarray
) -> list[JointEvidence]:
    """Joints ranked by their evidence, most likely cause first.

    excess: (N, C) each channel's own score (NaN = unknown); channels: (C,) names; rows: (N,)
    bool, the samples that carry the alarm (all known samples for a normal run); t: (N,) s.
    Joints with a zero score are left out.
    """
    ex = np.where(np.isfinite(excess[rows]), excess[rows], 0.0)
    over = np.maximum(ex - 1.0, 0.0)  # (n, C)
    tr = t[rows]
    found: list[JointEvidence] = []
    for joint, cols in _by_joint(channels).items():
        kinds = {k: float(over[:, c].sum()) for k, c in cols.items()}
        cause = _cause(over, cols)  # (n,) this joint's cause evidence per row
        score = float(cause.sum())
        if score <= 0:
            continue
        beyond = np.flatnonzero(cause > 0)
        per_kind = (kinds.get(k, float("nan")) for k in KINDS)
        found.append(JointEvidence(joint, score, *per_kind, float(tr[beyond[0]])))
    found.sort(key=lambda e: -e.score)
    return _ties(_descend(found))


def _descendants() -> dict[str, set[str]]:
    """joint -> the joints below it on the robot's tree (the shipped robot description)."""
    from trajcheck.core.robot import JOINTS

    below_link: dict[str, list[str]] = {}
    for j in JOINTS:
        below_link.setdefault(j.parent, []).append(j.name)
    by_name = {j.name: j for j in JOINTS}

    def walk(name: str) -> set[str]:
        out: set[str] = set()
        for c in below_link.get(by_name[name].child, []):
            out |= {c} | walk(c)
        return out

    return {j.name: walk(j.name) for j in JOINTS}


def _descend(ranked: list[JointEvidence]) -> list[JointEvidence]:
    """The ranking with the leader replaced by the joint below it on its chain that carries
    at least DESCEND_RATIO of its evidence (the strongest such, repeatedly); joints the robot
    description lacks are left as they are."""
    if not ranked:
        return ranked
    below = _descendants()
    lead = ranked[0]
    while True:
        lower = [e for e in ranked if e.joint in below.get(lead.joint, ())
                 and e.score >= DESCEND_RATIO * lead.score]  # fmt: skip
        if not lower:
            break
        lead = max(lower, key=lambda e: e.score)
    return [lead, *(e for e in ranked if e is not lead)]


def _cause(over: np.ndarray, cols: dict[str, int]) -> np.ndarray:
    """(n,) a joint's cause evidence per row: its residual's excess, plus its position's where
    its velocity is within its band. over: (n, C) excess above 1; cols: kind -> column."""
    n = over.shape[0]
    res = over[:, cols["residual"]] if "residual" in cols else np.zeros(n)
    pos = over[:, cols["position"]] if "position" in cols else np.zeros(n)
    if "velocity" in cols:
        pos = np.where(over[:, cols["velocity"]] > 0, 0.0, pos)
    return res + pos


def _ties(ranked: list[JointEvidence]) -> list[JointEvidence]:
    """The ranking with, for each joint, the joints not told apart from it: those with at
    least TIE_RATIO of its score (so a joint named first by `_descend` lists the ancestors
    whose evidence is as large)."""
    out = []
    for e in ranked:
        close = tuple(o.joint for o in ranked if o is not e and o.score >= TIE_RATIO * e.score)
        out.append(JointEvidence(**{**e.__dict__, "ambiguous_with": close}))
    return out


def alarm_rows(label: np.ndarray, score: np.ndarray, anomalous: bool) -> np.ndarray:
    """(N,) the rows attribution reads: the anomalous samples of an anomalous run that has
    any, else every known sample (label: (N,) codes, 1 = anomalous; score: (N,), NaN unknown)."""
    if anomalous and (label == 1).any():
        return label == 1
    return np.isfinite(score)


def explain_joints(
    model: ScoringModel,
    excess: np.ndarray,
    channels: list[str],
    t: np.ndarray,
    y: np.ndarray,
    offset_s: float,
) -> list[JointEvidence] | None:
    """Joints ranked by the fault hypothesis that explains the run's deviation best at each
    (`hypotheses`, docs/method.md §7.2), most likely cause first; None where the model has no
    torque residual channel (then `rank_joints` ranks).

    model: the detector's scoring model; excess: (N, C) each channel's own score (NaN where
    unknown); channels: (C,) names; t: (N,) s; y: (N, C) the run's raw values; offset_s: its
    registration offset, seconds (the scorer's). The hypotheses
    are fitted on every known row (at most MAX_FIT_ROWS, evenly spaced), not only the alarm's:
    a fault present from the start acts on every row. A joint's score is its best hypothesis's
    explained sum of squares; hypotheses that explain nothing are left out.
    """
    from trajcheck.eval.detect.hypotheses import deviation, explain, signatures

    if not any(c.endswith(".residual") for c in channels):
        return None
    known = np.isfinite(excess).any(axis=1)
    idx = np.flatnonzero(known)
    if len(idx) > MAX_FIT_ROWS:  # evenly spaced rows: the regressor costs ~0.3 ms a row
        keep = np.zeros_like(known)
        keep[idx[np.linspace(0, len(idx) - 1, MAX_FIT_ROWS).round().astype(int)]] = True
        known = keep
    d, band = deviation(model, t, y, offset_s)
    specs = signatures(channels, t, y, d, known)
    found: dict[str, JointEvidence] = {}
    kinds = {j: {k: float(np.nansum(np.maximum(excess[known, c] - 1, 0))) for k, c in cols.items()}
             for j, cols in _by_joint(channels).items()}  # fmt: skip
    for e in explain(d, band, specs, known):
        if e.joint in found or e.explained <= 0:
            continue
        per_kind = (kinds.get(e.joint, {}).get(k, float("nan")) for k in KINDS)
        found[e.joint] = JointEvidence(e.joint, e.explained, *per_kind, float("nan"),
                                       cause=e.kind, amplitude=e.amplitude)  # fmt: skip
    return _ties(list(found.values()))


def top_joints(
    excess: np.ndarray,
    channels: list[str],
    rows: np.ndarray,
    t: np.ndarray,
    top: int,
    *,
    model: ScoringModel | None = None,
    y: np.ndarray | None = None,
    offset_s: float | None = None,
) -> tuple[list[str], list[float]]:
    """The first `top` joints and their scores (SCORES/runs.parquet's `top_joints`,
    `top_joint_scores`): by `explain_joints` where the model, the run's values y (N, C) and
    its registration offset (seconds) are given and the model has torque residuals, else by
    `rank_joints`."""
    ranked = None
    if model is not None and y is not None and offset_s is not None:
        ranked = explain_joints(model, excess, channels, t, y, offset_s)
    if ranked is None:
        ranked = rank_joints(excess, channels, rows, t)
    ranked = ranked[:top]
    return [e.joint for e in ranked], [e.score for e in ranked]
