"""Torque residuals (docs/method.md §7.1): what the nominal robot cannot explain, per joint."""

from __future__ import annotations

import numpy as np
import pytest

from trajcheck.core.robot import JOINT_NAMES
from trajcheck.ingest import dynamics

pin = pytest.importorskip("pinocchio", reason="the physics extra (pin) is not installed")

RATE_HZ = 500.0
KNEE = "l_leg_kny"


def _motion(seconds: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """t (K,), q, qd, qdd (K, J) in JOINT_NAMES order: smooth swings of every joint."""
    t = np.arange(0.0, seconds, 1.0 / RATE_HZ)
    J = len(JOINT_NAMES)
    amp = np.linspace(0.05, 0.2, J)
    w = 2 * np.pi * np.linspace(0.6, 1.4, J)
    q = amp * np.sin(w * t[:, None])
    q[:, JOINT_NAMES.index(KNEE)] += 0.4  # knees bent, inside their limits
    return t, q, amp * w * np.cos(w * t[:, None]), -amp * w * w * np.sin(w * t[:, None])


def _efforts(t, q, qd, qdd, base, wrench):  # type: ignore[no-untyped-def]
    """The torques a robot of the nominal description needs, with the given foot wrenches
    (K, 2, 6) and a resting base: pinocchio's RNEA, independent of the module's loop."""
    from trajcheck.core.robot import urdf_text

    model = pin.buildModelFromXML(urdf_text(), pin.JointModelFreeFlyer())
    data = model.createData()
    order = [JOINT_NAMES.index(n) for n in model.names[2:]]
    feet = [model.getFrameId(f) for f in ("l_foot", "r_foot")]
    effort = np.empty_like(q)
    for k in range(len(t)):
        qf = np.concatenate([base[k, :7], q[k, order]])
        v = np.concatenate([np.zeros(6), qd[k, order]])
        a = np.concatenate([np.zeros(6), qdd[k, order]])
        tau = pin.rnea(model, data, qf, v, a)
        pin.computeJointJacobians(model, data, qf)
        pin.updateFramePlacements(model, data)
        for i, f in enumerate(feet):
            tau -= pin.getFrameJacobian(model, data, f, pin.LOCAL).T @ wrench[k, i]
        tau[6:] += model.damping[6:] * qd[k, order]  # the URDF's joint damping
        effort[k, order] = tau[6:]
    return effort


def test_a_damped_knee_is_a_residual_at_the_knee_only() -> None:
    t, q, qd, qdd = _motion()
    K = len(t)
    base = np.zeros((K, 13))
    base[:, 2], base[:, 6] = 1.5, 1.0  # in the air, level, at rest
    wrench = np.zeros((K, 2, 6))
    wrench[:, 0, 2], wrench[:, 1, 2] = 300.0, 150.0  # measured foot forces (N)
    effort = _efforts(t, q, qd, qdd, base, wrench)
    k = JOINT_NAMES.index(KNEE)
    effort[:, k] += 60.0 * qd[:, k]  # a knee damping fault of 60 N m s/rad
    # The module gets noisy readings in a shuffled joint order.
    rng = np.random.default_rng(3)
    perm = rng.permutation(len(JOINT_NAMES))
    names = tuple(JOINT_NAMES[i] for i in perm)
    q_read = q[:, perm] + rng.normal(0.0, 1e-4, q.shape)
    e_read = effort[:, perm] + rng.normal(0.0, 0.3, q.shape)
    res = dynamics.torque_residuals(
        t, q_read, e_read, base, names, twist_in_child=True, wrenches=wrench
    )
    res = res[:, np.argsort(perm)]  # back to JOINT_NAMES order
    inner = slice(25, K - 25)  # away from the spline's ends
    fault = 60.0 * qd[inner, k]
    knee_err = np.abs(res[inner, k] - fault)
    assert np.percentile(knee_err, 95) < 0.1 * np.abs(fault).max()  # the damping torque
    others = np.delete(res[inner], k, axis=1)
    assert np.percentile(np.abs(others), 95) < 0.1 * np.abs(fault).max()  # nothing else


def test_without_foot_wrenches_one_foot_down_balances_the_base() -> None:
    """Single support: the stance foot's wrench follows from the base rows, so the joints'
    residuals are those of the fault alone (an effort gain of 0.8 on the knee here)."""
    t, q, qd, qdd = _motion(1.0)
    K = len(t)
    q[:, JOINT_NAMES.index("r_leg_kny")] += 1.0  # the right foot lifted
    q[:, JOINT_NAMES.index("r_leg_hpy")] -= 0.5
    from trajcheck.core.robot import urdf_text

    model = pin.buildModelFromXML(urdf_text(), pin.JointModelFreeFlyer())
    data = model.createData()
    order = [JOINT_NAMES.index(n) for n in model.names[2:]]
    l_foot, r_foot = (model.getFrameId(f) for f in ("l_foot", "r_foot"))
    base = np.zeros((K, 13))
    base[:, 6] = 1.0
    wrench = np.zeros((K, 2, 6))
    for k in range(K):  # base height: the left ankle 0.085 m above the ground
        qf = np.concatenate([[0, 0, 0, 0, 0, 0, 1], q[k, order]])
        pin.framesForwardKinematics(model, data, qf)
        base[k, 2] = 0.085 - data.oMf[l_foot].translation[2]
        qf[2] = base[k, 2]
        pin.framesForwardKinematics(model, data, qf)
        assert data.oMf[r_foot].translation[2] > dynamics.CONTACT_ANKLE_HEIGHT_M + 0.01
        tau = pin.rnea(model, data, qf, np.r_[np.zeros(6), qd[k, order]],
                       np.r_[np.zeros(6), qdd[k, order]])  # fmt: skip
        pin.computeJointJacobians(model, data, qf)
        jb = pin.getFrameJacobian(model, data, l_foot, pin.LOCAL)[:, :6]
        wrench[k, 0] = np.linalg.solve(jb.T, tau[:6])
    # The base moves: its height follows the stance foot. Give the module that motion.
    base[:, 9] = np.gradient(base[:, 2], t)
    effort = _efforts(t, q, qd, qdd, base, wrench)
    k = JOINT_NAMES.index(KNEE)
    effort[:, k] *= 0.8
    res = dynamics.torque_residuals(t, q, effort, base, JOINT_NAMES, twist_in_child=True)
    inner = slice(25, K - 25)
    lost = 0.2 / 0.8 * effort[inner, k]  # what the weak sensor misses
    scale = np.abs(lost).max()
    assert np.percentile(np.abs(res[inner, k] + lost), 90) < 0.25 * scale
    legs = [i for i, n in enumerate(JOINT_NAMES) if "_leg_" in n and i != k]
    assert np.percentile(np.abs(res[inner][:, legs]), 90) < 0.25 * scale


def test_missing_inputs_give_missing_residuals() -> None:
    t, q, _, _ = _motion(0.5)
    base = np.zeros((len(t), 13))
    base[:, 2], base[:, 6] = 1.5, 1.0
    effort = np.zeros_like(q)
    q[10, 3] = np.nan
    res = dynamics.torque_residuals(t, q, effort, base, JOINT_NAMES, twist_in_child=True)
    assert np.isnan(res[10]).all()
    assert np.isfinite(res[11]).all()
    # A robot without every joint of the description: no residual at all.
    part = dynamics.torque_residuals(t, q[:, :5], effort[:, :5], base, JOINT_NAMES[:5],
                                     twist_in_child=True)  # fmt: skip
    assert np.isnan(part).all()


def test_foot_sensors_are_zeroed_while_their_foot_is_in_the_air() -> None:
    """A sensor's offset is what it reads unloaded; the loaded samples keep their true value
    (docs/method.md §7.1)."""
    rng = np.random.default_rng(7)
    K = 400
    true = np.zeros((K, 2, 6))
    true[:, 0, 2] = np.where(np.arange(K) < 100, 0.0, 800.0)  # left: 100 samples in swing
    true[:, 1, 2] = 850.0  # right: always loaded, no swing to learn its offset from
    offset = np.array([[3.0, -2.0, 4.0, 0.3, -0.5, 0.2], [1.0, 1.0, -5.0, 0.1, 0.1, 0.1]])
    read = true + offset + rng.normal(scale=0.01, size=true.shape)
    got = dynamics.tare(read)
    np.testing.assert_allclose(got[:, 0], true[:, 0], atol=0.05)
    np.testing.assert_allclose(got[:, 1], read[:, 1])  # left as read
