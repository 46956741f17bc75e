"""Fault hypotheses (docs/method.md §7.2): the link torques are the robot's dynamics split by
link, and the least-squares fit names the hypothesis that made the deviation."""

from __future__ import annotations

import numpy as np
import pytest

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.eval.detect.hypotheses import explain, link_torques, signatures

pin = pytest.importorskip("pinocchio", reason="the physics extra (pin) is not installed")

LEG = ("l_leg_hpz", "l_leg_hpx", "l_leg_hpy", "l_leg_kny", "l_leg_aky", "l_leg_akx")
KINDS = ("position", "velocity", "effort", "residual")
CHANNELS = [f"{j}.{k}" for j in LEG for k in KINDS]


def _swing(n: int = 400, rate: float = 200.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t (n,) s and a leg swing q, qd (n, 6): hip pitch and knee move, the rest hold still."""
    t = np.arange(n) / rate
    q = np.zeros((n, len(LEG)))
    qd = np.zeros_like(q)
    w = 2 * np.pi * 0.8
    q[:, 2], qd[:, 2] = -0.3 + 0.4 * np.sin(w * t), 0.4 * w * np.cos(w * t)
    q[:, 3], qd[:, 3] = 0.6 + 0.5 * np.sin(w * t + 1), 0.5 * w * np.cos(w * t + 1)
    return t, q, qd


def test_link_torques_split_the_inverse_dynamics_by_link() -> None:
    """Summed over the links, each joint's torque is pinocchio's RNEA of the pelvis-fixed robot;
    the shank's own torque sits at the knee and the joints above it, none at the ankle."""
    t, q, qd = _swing()
    tau = link_torques(t, q, qd, LEG)
    assert tau is not None
    assert tau.shape == (len(t), 6, 6)
    from trajcheck.core.robot import urdf_text

    model = pin.buildModelFromXML(urdf_text())
    data = model.createData()
    k = 200
    qf, vf, af = (np.zeros(model.nv) for _ in range(3))
    assert set(LEG) <= set(JOINT_NAMES)  # the leg is in the shipped description
    names = list(model.names[1:])
    at = [names.index(j) for j in LEG]
    qf[at], vf[at] = q[k], qd[k]
    af[at] = (qd[k + 1] - qd[k - 1]) / (t[k + 1] - t[k - 1])  # the smoothed rate, nearly
    rnea = pin.rnea(model, data, qf, vf, af)[at]
    np.testing.assert_allclose(tau[k].sum(axis=1), rnea, rtol=0.02, atol=0.05)
    knee = LEG.index("l_leg_kny")
    shank = tau[:, :, knee]  # the knee's child link, the shank
    assert np.abs(shank[:, LEG.index("l_leg_aky")]).max() == 0.0
    assert np.abs(shank[:, knee]).mean() > 1.0  # N m: its weight about the knee
    assert np.abs(shank[:, LEG.index("l_leg_hpy")]).mean() > np.abs(shank[:, knee]).mean()


def _run(effect: str, amount: float, rng: np.random.Generator):
    """y (n, C) of a swing, the deviation d (n, C) one fault makes in normal-band units plus
    unit noise, and the band (n, C)."""
    t, q, qd = _swing()
    n = len(t)
    y = np.zeros((n, len(CHANNELS)))
    for i, j in enumerate(LEG):
        y[:, CHANNELS.index(f"{j}.position")] = q[:, i]
        y[:, CHANNELS.index(f"{j}.velocity")] = qd[:, i]
        y[:, CHANNELS.index(f"{j}.effort")] = 20 * np.sin(3 * t + i)
    band = np.ones_like(y)
    band[:, [CHANNELS.index(f"{j}.residual") for j in LEG]] = 2.0  # N m
    band[:, [CHANNELS.index(f"{j}.position") for j in LEG]] = 0.002  # rad
    d = rng.normal(size=y.shape)
    dev = np.zeros_like(y)
    tau = link_torques(t, q, qd, LEG)
    knee = LEG.index("l_leg_kny")
    if effect == "shank_mass":
        for a, j in enumerate(LEG):
            dev[:, CHANNELS.index(f"{j}.residual")] = amount * tau[:, a, knee]
    elif effect == "knee_damping":
        dev[:, CHANNELS.index("l_leg_kny.residual")] = amount * qd[:, knee]
    elif effect == "hip_bias":
        dev[:, CHANNELS.index("l_leg_hpy.position")] = amount
    return t, y, d + dev / band, band


@pytest.mark.parametrize(
    ("effect", "amount", "kind", "joint"),
    [
        ("shank_mass", 0.5, "link_mass", "l_leg_kny"),
        ("knee_damping", 20.0, "damping", "l_leg_kny"),
        ("hip_bias", 0.01, "encoder_bias", "l_leg_hpy"),
    ],
)
def test_the_hypothesis_that_made_the_deviation_explains_it_best(
    effect: str, amount: float, kind: str, joint: str
) -> None:
    t, y, d, band = _run(effect, amount, np.random.default_rng(3))
    found = explain(d, band, signatures(CHANNELS, t, y, d), np.ones(len(t), bool))
    best = found[0]
    assert (best.kind, best.joint) == (kind, joint), found[:3]
    assert best.amplitude == pytest.approx(amount, rel=0.1)
    others = [e for e in found if e.joint != joint]
    if effect == "shank_mass":
        # A heavier shank loads the hip more than the knee, yet the thigh's hypothesis (the
        # hips only) explains less: the knee's share decides. The links below the ankle
        # pitch load the same joints plus the ankle, at a lever the ankle barely sees: they
        # come close (docs/method.md §7.4, not told apart).
        thigh = next(e for e in found if e.kind == "link_mass" and e.joint == "l_leg_hpy")
        assert thigh.explained < 0.8 * best.explained
        others = [e for e in others if e.joint not in ("l_leg_aky", "l_leg_akx")]
    assert best.explained > 2 * others[0].explained, found[:4]
