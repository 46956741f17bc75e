"""The walking robot under torque control: normal runs complete, faults show, trips fall.

Reduced walks (3 steps, short stands) keep the default run short; the full-length numbers
(6 steps, 10 seeds) are in the README and tests/benchmarks/test_bench_simulate.py.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from trajcheck.simulate import JOINT_NAMES, CenterOfMass, load_scenario, simulate_run
from trajcheck.simulate.controller import EFFORT_LIMITS
from trajcheck.simulate.gait_quality import gait_quality
from trajcheck.simulate.run import roll_pitch_yaw
from trajcheck.simulate.scenario import RecordingOptions

KNEE = JOINT_NAMES.index("l_leg_kny")
pytestmark = pytest.mark.slow


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_normal_runs_complete_the_walk(sim_run, seed):
    run = sim_run("normal", seed)
    planned = run.truth["planned_distance_m"]
    assert planned == pytest.approx(0.30)
    assert run.base_pos[:, 2].min() > 0.6
    advance = run.base_pos[-1, 0] - run.base_pos[0, 0]
    assert abs(advance - planned) < 0.05
    assert not run.fell
    assert run.truth["anomalous_intervals_s"] == []
    assert run.truth["fault_onset_s"] is None


def test_walks_in_3d_swaying_level_and_without_chatter(sim_run):
    """Issue 12's acceptance on one short run (the 20-run study at full length is in
    tests/benchmarks/test_bench_simulate.py)."""
    g = gait_quality(sim_run("normal", 1))
    assert g.sways_with_steps
    assert len(g.stance_sway) == 3
    assert np.abs(g.stance_sway[:, 1]).min() > 0.01
    assert g.sway_pp_m >= 0.02
    assert max(g.max_roll_rad, g.max_pitch_rad) < 0.1
    assert g.max_yaw_rad < 0.05  # the pelvis does not turn
    assert g.chatter.max() < RecordingOptions().position_noise
    assert abs(g.advance_error) < 0.05


def test_same_seed_same_run_bit_for_bit(sim_run, make_reduced):
    again = simulate_run(make_reduced("normal"), 0)
    first = sim_run("normal", 0)
    for name in ("q", "qd", "effort", "base_pos", "base_quat"):
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))


def test_seeds_vary_timing(sim_run):
    a, b = sim_run("normal", 0), sim_run("normal", 1)
    assert a.truth["start_delay_s"] != b.truth["start_delay_s"]
    assert len(a.t) != len(b.t)  # the tempo jitter changes the length of the walk
    m = min(len(a.t), len(b.t))
    assert np.abs(a.q[:m, KNEE] - b.q[:m, KNEE]).max() > 0.05


def test_efforts_are_clamped_to_the_limits(sim_run):
    run = sim_run("trip_fall", 0)  # a fall drives the controller hardest
    assert (np.abs(run.effort) <= EFFORT_LIMITS + 1e-9).all()
    assert np.isclose(np.abs(run.effort), EFFORT_LIMITS).any()


def test_heavy_shank_completes_and_shows_in_knee_effort(sim_run):
    run, normal = sim_run("mass_x3", 0), sim_run("normal", 0)
    assert not run.fell
    assert run.base_pos[:, 2].min() > 0.6
    m = min(len(run.t), len(normal.t))  # same seed: same timing, so samples line up
    # The 3D walker: 3.6 N m on this run, 4.4-4.5 at full length (docs/benchmarks.md); the
    # planar walker's 14-17 N m came with its larger tracking errors.
    assert _rms(run.effort[:m, KNEE] - normal.effort[:m, KNEE]) > 2.5
    assert np.abs(run.q[:m, KNEE] - normal.q[:m, KNEE]).max() > 0.005  # rad


def test_degraded_knee_completes_and_tracks_worse(sim_run):
    run, normal = sim_run("knee_degraded", 0), sim_run("normal", 0)
    assert not run.fell
    assert run.base_pos[:, 2].min() > 0.6
    worse = _rms(run.q[:, KNEE] - run.q_ref[:, KNEE])
    healthy = _rms(normal.q[:, KNEE] - normal.q_ref[:, KNEE])
    assert worse > 1.15 * healthy
    m = min(len(run.t), len(normal.t))
    assert np.abs(run.q[:m, KNEE] - normal.q[:m, KNEE]).max() > 0.005  # rad
    assert _rms(run.effort[:m, KNEE] - normal.effort[:m, KNEE]) > 5.0


@pytest.mark.parametrize("seed", [0, 1])
def test_trip_falls_and_com_drops_by_half_within_1_5_s(sim_run, seed):
    run = sim_run("trip_fall", seed)
    assert run.fell
    contact = run.truth["trip_contact_s"]
    assert contact is not None
    assert contact <= run.truth["fall_start_s"] < contact + 1.0
    assert run.truth["fault_onset_s"] == contact
    assert run.truth["anomalous_intervals_s"] == [[contact, run.t[-1]]]
    z = CenterOfMass().position(run.q, run.base_pos, run.base_quat).numpy()[:, 2]
    k = round(contact / 0.001)
    assert z[k : k + 1501].min() < 0.5 * z[k]


def test_a_fault_with_an_onset_changes_nothing_before_it(sim_run, make_reduced):
    extra = '[[faults]]\nkind = "push"\nvalue = 120.0\nonset_s = 2.0\nduration_s = 0.2\n'
    pushed = simulate_run(make_reduced("normal", extra), 0)
    normal = sim_run("normal", 0)
    before = round(2.0 / 0.001)
    np.testing.assert_array_equal(pushed.q[:before], normal.q[:before])
    after = slice(before, before + 400)
    assert np.abs(pushed.base_pos[after, 0] - normal.base_pos[after, 0]).max() > 0.005
    assert pushed.truth["fault_onset_s"] == 2.0


def _shipped_short(name: str):
    """The shipped scenario `name` at the reduced length (3 steps, 1.5 s stands)."""
    short = (("stand_start_s", 1.5), ("stand_end_s", 1.5))
    return replace(load_scenario(name), steps=3, gait=short)


def test_the_recovered_sideways_push_is_ridden_out(sim_run):
    run, normal = simulate_run(_shipped_short("push_sideways_recovered"), 0), sim_run("normal", 0)
    assert not run.fell
    assert run.truth["fault_onset_s"] == 2.3
    g = gait_quality(run)
    assert g.sways_with_steps
    assert abs(g.advance_error) < 0.05
    # The push shows: the pelvis rolls over twice as far as on a normal walk (0.020 against
    # 0.006 rad), and is carried to the left (+y) of the same seed's normal walk (13 mm)
    # within 0.5 s, then comes back; nothing differs before it.
    roll, roll_normal = (np.abs(roll_pitch_yaw(r.base_quat)[:, 0]) for r in (run, normal))
    assert 2 * roll_normal.max() < roll.max() < 0.1
    k = round(2.3 / 0.001)
    np.testing.assert_array_equal(run.q[:k], normal.q[:k])
    assert (run.base_pos[k : k + 500, 1] - normal.base_pos[k : k + 500, 1]).max() > 0.008
    assert abs(run.base_pos[-1, 1]) < 0.01


def test_the_hard_sideways_push_makes_the_robot_fall_to_its_left():
    run = simulate_run(_shipped_short("push_sideways_fall"), 0)
    assert run.fell
    assert 2.3 <= run.truth["fall_start_s"] < 2.3 + 1.0
    assert run.truth["fault_onset_s"] == 2.3
    rpy = roll_pitch_yaw(run.base_quat)
    down = np.flatnonzero(np.abs(rpy[:, :2]).max(axis=1) > 0.6)[0]
    assert abs(rpy[down, 0]) > abs(rpy[down, 1])  # it tips over sideways, not forward or back
    assert run.base_pos[-1, 1] > 0.5  # to its left (+y), well off the walking line
