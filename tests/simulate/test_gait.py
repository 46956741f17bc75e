"""The offline plan: leg IK against forward kinematics, the ZMP plan, the footholds."""

from __future__ import annotations

import numpy as np
import pytest
import pytorch_kinematics as pk
import torch

from trajcheck.simulate import JOINT_NAMES, robot_urdf_path
from trajcheck.simulate.feedforward import nominal
from trajcheck.simulate.gait import (
    ANKLE_HEIGHT,
    FOOT_Y,
    GRAVITY,
    HIP_PITCH,
    LANDING_HOVER_M,
    LANDING_S,
    SOLE_CENTRE_X,
    ZMP_INSET_Y,
    footholds,
    leg_ik,
    leg_ik_one,
)


def test_leg_ik_reaches_its_targets_by_forward_kinematics(rng):
    targets = np.stack([rng.uniform(-0.2, 0.2, 20), rng.uniform(-0.78, -0.6, 20)], axis=1)
    angles = leg_ik(targets)
    q = np.zeros((20, len(JOINT_NAMES)))
    for k, part in enumerate(("hpy", "kny", "aky")):
        q[:, JOINT_NAMES.index(f"l_leg_{part}")] = angles[:, k]
    chain = pk.build_chain_from_urdf(robot_urdf_path().read_text()).to(dtype=torch.float64)
    names = chain.get_joint_parameter_names()
    th = torch.tensor(q[:, [JOINT_NAMES.index(n) for n in names]])
    foot = chain.forward_kinematics(th)["l_foot"].get_matrix().numpy()
    ankle = foot[:, [0, 2], 3] - HIP_PITCH  # from the hip pitch axis, x and z
    # pytorch-kinematics parses origins in float32: agreement to ~1e-8 m is exact here.
    np.testing.assert_allclose(ankle, targets, atol=1e-7)
    # The foot stays flat: its frame is not rotated about y.
    np.testing.assert_allclose(foot[:, 0, 0], 1.0, atol=1e-7)
    assert (angles[:, 1] > 0).all()  # knees bend forward, within the joint's limits


def test_scalar_ik_equals_the_batched_one(rng):
    targets = np.stack([rng.uniform(-0.2, 0.2, 5), rng.uniform(-0.78, -0.6, 5)], axis=1)
    np.testing.assert_allclose(
        [leg_ik_one(x, z) for x, z in targets], leg_ik(targets), rtol=0, atol=1e-12
    )


def test_plan_follows_its_zmp_and_lands_on_its_footholds(make_reduced):
    plan = nominal(make_reduced("normal").gait_params()).plan
    p = plan.params
    com_x, zc = plan.com[:, 0], plan.com[:, 2]
    # The cart-table ZMP of the planned CoM stays near the reference; the second, multi-body
    # pass moves the CoM away from the pure cart-table solution by the legs' share.
    acc = np.gradient(np.gradient(com_x, p.dt), p.dt)
    cart_zmp = com_x - zc / GRAVITY * acc
    assert np.abs(cart_zmp - plan.zmp)[50:-50].max() < 0.05
    # In single support the ZMP reference sits under the stance sole's centre.
    single = plan.stance > 0
    stance_foot = np.where(plan.stance == 1, 0, 1)
    ankle_x = plan.feet[np.arange(len(plan.t)), stance_foot, 0]
    np.testing.assert_allclose(plan.zmp[single], ankle_x[single] + SOLE_CENTRE_X, atol=1e-12)
    swing, targets = footholds(p)
    for i, (f, target) in enumerate(zip(swing, targets, strict=True)):
        end = np.flatnonzero(plan.swing == i + 1)[-1] + 1
        assert plan.feet[end, f, 0] == pytest.approx(target)
        # The swing ends LANDING_HOVER_M above the ground, set down within LANDING_S.
        assert plan.feet[end, f, 1] == pytest.approx(ANKLE_HEIGHT + LANDING_HOVER_M, abs=1e-6)
        down = end + round(LANDING_S / p.dt)
        assert plan.feet[down, f, 1] == pytest.approx(ANKLE_HEIGHT)
    assert plan.feet[:, :, 1].max() == pytest.approx(ANKLE_HEIGHT + p.swing_height, abs=1e-4)
    assert plan.base[-1, 0] - plan.base[0, 0] == pytest.approx(p.distance_m, abs=0.01)


def test_plan_sways_over_the_stance_foot(make_reduced):
    plan = nominal(make_reduced("normal").gait_params()).plan
    side = FOOT_Y - ZMP_INSET_Y
    np.testing.assert_allclose(plan.zmp_y[plan.stance == 1], side)
    np.testing.assert_allclose(plan.zmp_y[plan.stance == 2], -side)
    assert plan.zmp_y[0] == 0.0
    assert plan.zmp_y[-1] == 0.0
    # The CoM follows the lateral ZMP: toward the stance foot in every single support, by
    # a few cm (the cart-table's CoM swings less far than its ZMP), and back to the centre.
    for stance, sign in ((1, 1.0), (2, -1.0)):
        assert (sign * plan.com[plan.stance == stance, 1]).min() > 0.01
    assert abs(plan.com[-1, 1]) < 1e-3
    # The feet stay flat: hip roll and ankle roll cancel.
    for side_ in "lr":
        hpx, akx = (JOINT_NAMES.index(f"{side_}_leg_{j}") for j in ("hpx", "akx"))
        np.testing.assert_allclose(plan.q[:, hpx], -plan.q[:, akx])


def test_the_nominal_pass_is_read_back_from_its_disk_cache(make_reduced, monkeypatch):
    from trajcheck.simulate import feedforward

    params = make_reduced("normal").gait_params()
    first = nominal(params)
    files = sorted(p.name for p in feedforward.cache_dir().iterdir())
    assert any(n.startswith("nominal-") and n.endswith(".npz") for n in files)
    assert not [n for n in files if n.endswith(".tmp")]  # written atomically, nothing left
    nominal.cache_clear()

    def no_pass(*args, **kwargs):
        raise AssertionError("the cached pass was recomputed")

    monkeypatch.setattr(feedforward, "nominal_pass", no_pass)
    again = nominal(params)
    np.testing.assert_array_equal(again.tau_ff, first.tau_ff)
    np.testing.assert_array_equal(again.plan.q, first.plan.q)
    nominal.cache_clear()
