"""Joint attribution (docs/method.md §7): the ranking reads causes, not consequences."""

from __future__ import annotations

import numpy as np

from trajcheck.eval.detect.attribution import alarm_rows, rank_joints, top_joints

JOINTS = ("l_leg_hpy", "l_leg_kny", "l_leg_aky", "back_bkz")
KINDS = ("position", "velocity", "effort", "residual")
CHANNELS = [f"{j}.{k}" for j in JOINTS for k in KINDS] + ["com.x"]


def _excess(n: int = 200) -> np.ndarray:
    """(n, C) excess of a run at its band's edge (0.5) everywhere."""
    return np.full((n, len(CHANNELS)), 0.5)


def test_a_residual_outranks_larger_consequences() -> None:
    ex = _excess()
    t = np.arange(len(ex)) * 0.01
    col = CHANNELS.index
    ex[50:, col("l_leg_kny.residual")] = 3.0  # the cause: 2 over its band per row
    # Consequences, larger and later: the CoM, joints the controller moves (position and
    # velocity together) and pushes harder (effort), none in a residual.
    for ch in ("com.x", "back_bkz.position", "back_bkz.velocity", "l_leg_hpy.effort",
               "l_leg_aky.position", "l_leg_aky.velocity"):  # fmt: skip
        ex[60:, col(ch)] = 8.0
    rows = np.ones(len(ex), bool)
    ranked = rank_joints(ex, CHANNELS, rows, t)
    assert ranked[0].joint == "l_leg_kny"
    assert ranked[0].residual == 150 * 2.0
    assert ranked[0].onset_s == 0.5
    names, scores = top_joints(ex, CHANNELS, rows, t, 3)
    assert names[0] == "l_leg_kny"
    assert scores[0] == 300.0


def test_an_encoder_bias_is_its_position() -> None:
    ex = _excess()
    ex[:, CHANNELS.index("l_leg_hpy.position")] = 5.0
    ranked = rank_joints(ex, CHANNELS, np.ones(len(ex), bool), np.arange(len(ex)) * 0.01)
    assert [e.joint for e in ranked] == ["l_leg_hpy"]
    assert ranked[0].position == 200 * 4.0


def test_near_ties_are_reported_and_quiet_runs_name_nothing() -> None:
    ex = _excess()
    ex[:, CHANNELS.index("l_leg_kny.residual")] = 3.0
    ex[:, CHANNELS.index("l_leg_hpy.residual")] = 2.9  # 0.95 of the knee's evidence
    ranked = rank_joints(ex, CHANNELS, np.ones(len(ex), bool), np.arange(len(ex)) * 0.01)
    assert ranked[0].ambiguous_with == ("l_leg_hpy",)
    assert rank_joints(_excess(), CHANNELS, np.ones(200, bool), np.arange(200) * 0.01) == []


def test_a_heavier_link_is_named_by_its_parent_joint() -> None:
    """The hip carries the shank's extra weight too, with more evidence; the knee below it
    with 0.75 of it is the joint that explains both (docs/method.md §7.2)."""
    ex = _excess()
    ex[:, CHANNELS.index("l_leg_hpy.residual")] = 5.0
    ex[:, CHANNELS.index("l_leg_kny.residual")] = 4.0  # 3 of the hip's 4 over the band
    ex[:, CHANNELS.index("l_leg_aky.residual")] = 2.0  # 1 of the knee's 3: not explaining it
    ranked = rank_joints(ex, CHANNELS, np.ones(len(ex), bool), np.arange(len(ex)) * 0.01)
    assert [e.joint for e in ranked] == ["l_leg_kny", "l_leg_hpy", "l_leg_aky"]
    assert ranked[0].ambiguous_with == ("l_leg_hpy",)
    ex[:, CHANNELS.index("l_leg_kny.residual")] = 3.0  # 2 of 4: the hip's own
    assert rank_joints(ex, CHANNELS, np.ones(200, bool), np.arange(200) * 0.01)[0].joint == (
        "l_leg_hpy"
    )


def test_alarm_rows() -> None:
    label = np.array([0, 1, 1, 2, 0])
    score = np.array([0.5, 1.5, 2.0, np.nan, 0.1])
    assert alarm_rows(label, score, True).tolist() == [False, True, True, False, False]
    assert alarm_rows(label, score, False).tolist() == [True, True, True, False, True]
