"""Scenario files: the four shipped ones, and bad files that must fail clearly."""

from __future__ import annotations

import re

import pytest

from trajcheck.simulate import JOINT_NAMES, ScenarioError, load_scenario, parse_scenario


def test_the_four_shipped_scenarios():
    normal = load_scenario("normal")
    assert (normal.name, normal.behavior, normal.steps, normal.faults) == ("normal", "walk", 6, ())
    mass = load_scenario("mass_x3")
    assert [(f.kind, f.link, f.value) for f in mass.faults] == [("link_mass_scale", "l_lleg", 3.0)]
    knee = load_scenario("knee_degraded")
    assert [(f.kind, f.joint, f.value) for f in knee.faults] == [
        ("joint_damping", "l_leg_kny", 20.0),
        ("joint_friction", "l_leg_kny", 20.0),
    ]
    trip = load_scenario("trip_fall")
    assert [(f.kind, f.step, f.height_m) for f in trip.faults] == [("trip", 4, 0.06)]


def test_the_shipped_sensor_and_onset_scenarios():
    bias = load_scenario("encoder_bias")
    assert [(f.kind, f.joint, f.value, f.onset_s) for f in bias.faults] == [
        ("encoder_bias", "l_leg_kny", 0.02, 0.0)
    ]
    gain = load_scenario("effort_gain")
    assert [(f.kind, f.joint, f.value) for f in gain.faults] == [("effort_gain", "r_leg_kny", 1.25)]
    late = load_scenario("knee_degraded_onset")
    knee = load_scenario("knee_degraded")
    assert [(f.kind, f.joint, f.value) for f in late.faults] == [
        (f.kind, f.joint, f.value) for f in knee.faults
    ]
    # Mid-walk: after the first stand and two steps, before the closing step.
    p = late.gait_params()
    assert {f.onset_s for f in late.faults} == {5.0}
    assert p.stand_start_s + 2 * (p.double_s + p.single_s) < 5.0 < p.duration_s - p.stand_end_s


def test_a_path_works_like_a_name(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\nsteps = 2\n[recording]\nrate_hz = 200\n', encoding="utf-8")
    sc = load_scenario(path)
    assert (sc.name, sc.steps, sc.recording.rate_hz, sc.source) == ("mine", 2, 200.0, str(path))


def test_every_fault_kind_parses():
    text = """
name = "all"
steps = 6
[[faults]]
kind = "link_mass_scale"
link = "r_foot"
value = 1.5
onset_s = 2.0
[[faults]]
kind = "encoder_bias"
joint = "r_leg_hpy"
value = -0.02
[[faults]]
kind = "encoder_noise"
joint = "back_bky"
value = 0.01
[[faults]]
kind = "effort_gain"
joint = "l_leg_aky"
value = 0.5
[[faults]]
kind = "push"
value = -150.0
onset_s = 4.0
duration_s = 0.2
direction_deg = 90.0
"""
    sc = parse_scenario(text)
    assert [f.kind for f in sc.faults] == [
        "link_mass_scale", "encoder_bias", "encoder_noise", "effort_gain", "push"
    ]  # fmt: skip
    assert sc.faults[0].onset_s == 2.0
    assert sc.faults[4].duration_s == 0.2
    assert sc.faults[4].as_table() == {
        "kind": "push", "value": -150.0, "duration_s": 0.2, "direction_deg": 90.0, "onset_s": 4.0
    }  # fmt: skip


BAD = [
    ('name = "x"\n[[faults]]\nkind = "melt"\n', r"faults\[0\]: field 'kind' is 'melt'"),
    (
        'name = "x"\n[[faults]]\nkind = "joint_damping"\njoint = "l_leg_knee"\nvalue = 2.0\n',
        r"faults\[0\]: field 'joint' is 'l_leg_knee', not a joint of the robot",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "link_mass_scale"\nlink = "l_shin"\nvalue = 2.0\n',
        r"field 'link' is 'l_shin', not a link of the robot",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "link_mass_scale"\nlink = "l_lleg"\nvalue = -3.0\n',
        r"faults\[0\]: value -3 out of range \[0\.3, 20\] for link_mass_scale \(scale\)$",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "joint_friction"\njoint = "l_leg_kny"\nvalue = -1\n',
        r"faults\[0\]: value -1 out of range \[0, 400\] for joint_friction \(N m\)$",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "joint_damping"\njoint = "l_leg_kny"\n',
        "needs field 'value'",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "encoder_bias"\njoint = "l_leg_kny"\nvalue = "big"\n',
        r"field 'value' must be a finite number, got 'big'",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "trip"\nlink = "l_foot"\n',
        r"faults\[0\] \(kind 'trip'\): unknown key 'link' \(known: height_m, kind,",
    ),
    (
        'name = "x"\nsteps = 3\n[[faults]]\nkind = "trip"\nstep = 5\n',
        r"faults\[0\]: value 5 out of range \[1, 3\] for step \(the walk has 3 steps\)$",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "trip"\n[[faults]]\nkind = "trip"\n',
        "at most one 'trip'",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "trip"\nheight_m = 0\n',
        r"value 0 out of range \[0\.005, 0\.3\] for height_m \(m\)$",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "push"\nvalue = 10.0\nduration_s = -1\n',
        r"value -1 out of range \[0\.001, 5\] for duration_s \(s\)$",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "push"\nvalue = 10.0\ndirection_deg = 200\n',
        r"value 200 out of range \[-180, 180\] for direction_deg \(degrees\)$",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "push"\nvalue = 10.0\nonset_s = -1\n',
        r"value -1 out of range \[0, 10\] for onset_s \(s; the walk lasts 10 s\)$",
    ),
    ('name = "x"\nfaults = 3\n', "field 'faults' must be an array of tables"),
    ('name = "x"\nfaults = [3]\n', r"faults\[0\]: must be a table"),
    ('name = "x"\nsteps = 0\n', r"value 0 out of range \[1, 50\] for steps \(steps\)$"),
    ('name = "x"\nsteps = 2.5\n', "field 'steps' must be an integer"),
    ('name = "x"\nbehavior = "dance"\n', "field 'behavior' is 'dance'; expected 'walk'"),
    ("steps = 2\n", "field 'name' must be a non-empty string"),
    ('name = "x"\ncolour = "red"\n', r"unknown key 'colour' \(known: behavior,"),
    (
        'name = "x"\n[recording]\nrate = 200\n',
        r"\[recording\]: unknown key 'rate' \(known: base_noise,",
    ),
    (
        'name = "x"\n[recording]\nrate_hz = 5000\n',
        r"\[recording\]: value 5000 out of range \[1, 1000\] for rate_hz \(Hz\)$",
    ),
    (
        'name = "x"\n[recording]\ndrop_prob = 1.0\n',
        r"\[recording\]: value 1 out of range \[0, 0\.9\] for drop_prob$",
    ),
    (
        'name = "x"\n[recording]\njitter_s = -1.0\n',
        r"\[recording\]: value -1 out of range \[0, 0\.1\] for jitter_s \(s\)$",
    ),
    (
        'name = "x"\n[recording]\npermute_names = 1\n',
        r"\[recording\]: field 'permute_names' must be true or false$",
    ),
    ('name = "x"\nrecording = 3\n', r"\[recording\] must be a table"),
    ('name = "x"\n[gait]\npace = 2\n', r"\[gait\]: unknown key 'pace' \(known: double_s,"),
    (
        'name = "x"\n[gait]\nsingle_s = 0.0\n',
        r"\[gait\]: value 0 out of range \[0\.2, 5\] for single_s \(s\)$",
    ),
    ('name = "x"\ngait = 1\n', r"\[gait\] must be a table"),
    ('name = "x"\n[[faults]\nkind = "trip"\n', "not valid TOML"),
]


def test_unknown_scenario_name_lists_the_shipped_ones():
    with pytest.raises(
        ScenarioError,
        match=r"no shipped scenario.*knee_degraded, knee_degraded_onset, mass_x3, normal",
    ):
        load_scenario("nope")


def test_unreadable_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "\xe9"\n')
    with pytest.raises(ScenarioError, match=r"latin1\.toml: cannot read the scenario file"):
        load_scenario(path)


# --- names that become file names (issue 11, item 8) ---------------------------------------

BAD_NAMES = [
    ("../escaped/x", "'/'"),
    ("a/b", "'/'"),
    ("a\\\\b", r"'\\\\'"),
    ("..", "'..'"),
    ("x..y", "'..'"),
    (".hidden", "start with '.'"),
    ("x" * 65, "at most 64 bytes"),
    ("é" * 33, "at most 64 bytes"),
    ("tab\\there", "printable"),
    ("nul\\u0000", "printable"),
]


@pytest.mark.parametrize(("name", "problem"), BAD_NAMES)
def test_a_name_that_is_not_a_plain_file_name_is_refused(tmp_path, name, problem):
    path = tmp_path / "bad.toml"
    path.write_text(f'name = "{name}"\n', encoding="utf-8")
    with pytest.raises(ScenarioError, match=rf"bad\.toml: field 'name' .*{problem}"):
        load_scenario(path)


def test_a_traversing_name_writes_nothing_anywhere(tmp_path):
    """`trajcheck simulate` with name = "../escaped/x": one error line, no file outside --out."""
    from typer.testing import CliRunner

    from trajcheck.eval.cli import app

    path = tmp_path / "evil.toml"
    path.write_text('name = "../escaped/x"\nsteps = 1\n', encoding="utf-8")
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["simulate", "--scenario", str(path), "--out", str(out)])
    assert result.exit_code == 1
    assert result.output.startswith(f"Error: {path}: field 'name' is '../escaped/x'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evil.toml"]


def test_a_scenario_built_in_code_gets_the_same_name_check():
    """Scenario(...) checks its name itself, so no caller (simulate, simulate_one, the
    experiment's plan) can write a run under a name that leaves its folder."""
    from dataclasses import replace

    from trajcheck.simulate import Scenario

    message = r"^scenario name is '\.\./escaped/x': it must not hold '/' \(the name becomes part"
    with pytest.raises(ScenarioError, match=message):
        Scenario(name="../escaped/x", steps=1)
    with pytest.raises(ScenarioError, match=message):
        replace(load_scenario("normal"), name="../escaped/x")


# --- numbers in their physical ranges (issue 11, item 9) -----------------------------------

MASS = 'name = "x"\n[[faults]]\nkind = "link_mass_scale"\nlink = "l_lleg"\n'
FAULT = 'name = "x"\n[[faults]]\n'
JOINT = 'name = "x"\n[[faults]]\njoint = "l_leg_kny"\n'
REC = 'name = "x"\n[recording]\n'
GAIT = 'name = "x"\n[gait]\n'
OUT_OF_RANGE = [
    # The cases: each used to run (or crash after the whole simulation).
    (MASS + "value = 1e300\n",
     r"faults\[0\]: value 1e\+300 out of range \[0\.3, 20\] for link_mass_scale \(scale\)$"),
    (REC + "jitter_s = 1e300\n",
     r"\[recording\]: value 1e\+300 out of range \[0, 0\.1\] for jitter_s \(s\)$"),
    (MASS + "value = 2.0\nonset_s = 1e300\n",
     r"faults\[0\]: value 1e\+300 out of range \[0, 10\] for onset_s \(s; the walk lasts 10 s\)$"),
    (REC + "epoch_ns = 9223372036854775807\n",
     r"\[recording\]: value 9223372036854775807 out of range \[0, 4102444800000000000\] for "
     r"epoch_ns \(ns\)$"),
    # Bounds that follow from the scenario: 3 steps and short stands last 6.3 s; at 200 Hz
    # the jitter stays below a tenth of the 5 ms sample interval.
    ('name = "x"\nsteps = 3\n[gait]\nstand_start_s = 1.5\nstand_end_s = 1.5\n'
     '[[faults]]\nkind = "push"\nvalue = 100.0\nonset_s = 7.0\n',
     r"value 7 out of range \[0, 6\.3\] for onset_s \(s; the walk lasts 6\.3 s\)$"),
    (REC + "jitter_s = 0.001\nrate_hz = 200.0\n",
     r"\[recording\]: value 0\.001 out of range \[0, 0\.0005\] for jitter_s "
     r"\(s; a tenth of the 0\.005 s sample interval\)$"),
    (REC + "start_offset_max_s = 6.0\ntruncate_max_s = 5.0\n",
     r"\[recording\]: start_offset_max_s \+ truncate_max_s = 11 s must be below the walk's "
     r"length, 10 s$"),
    (JOINT + 'kind = "joint_damping"\nvalue = 1e4\n',
     r"value 10000 out of range \[0, 193\.6\] for joint_damping "
     r"\(N m s/rad; 0\.3 x 0\.6454 kg m\^2 / 0\.001 s on l_leg_kny\)$"),
    # A light joint diverges at a smaller damping than the knee (DAMPING_STEP_RATIO).
    ('name = "x"\n[[faults]]\njoint = "l_leg_aky"\nkind = "joint_damping"\nvalue = 20.0\n',
     r"value 20 out of range \[0, 4\.659\] for joint_damping \(N m s/rad; 0\.3 x 0\.01553 "),
    (JOINT + 'kind = "encoder_bias"\nvalue = -4.0\n',
     r"value -4 out of range \[-3\.14159, 3\.14159\] for encoder_bias \(rad\)$"),
    (JOINT + 'kind = "encoder_noise"\nvalue = 2.0\n',
     r"value 2 out of range \[0, 1\] for encoder_noise \(rad\)$"),
    (JOINT + 'kind = "effort_gain"\nvalue = 1e3\n',
     r"value 1000 out of range \[0, 100\] for effort_gain \(factor\)$"),
    (FAULT + 'kind = "push"\nvalue = -1e5\n', r"value -100000 out of range \[-2000, 2000\] for "),
    (FAULT + 'kind = "push"\nvalue = 10.0\nduration_s = 60.0\n',
     r"value 60 out of range \[0\.001, 5\] for duration_s \(s\)$"),
    (FAULT + 'kind = "trip"\nwidth_m = 5.0\n', r"value 5 out of range \[0\.005, 2\] for width_m"),
    (FAULT + 'kind = "trip"\nlength_m = 1e-9\n', r"value 1e-09 out of range \[0\.005, 1\] for "),
    (REC + "burst_mean = 0.5\n", r"value 0\.5 out of range \[1, 10000\] for burst_mean \(samples"),
    (REC + "burst_prob = 0.9\n", r"value 0\.9 out of range \[0, 0\.5\] for burst_prob$"),
    (REC + "log_delay_s = 100.0\n", r"value 100 out of range \[0, 1\] for log_delay_s \(s\)$"),
    (REC + "log_delay_jitter_s = 1.0\n", r"\[0, 0\.1\] for log_delay_jitter_s \(s\)$"),
    (REC + "position_noise = 1.0\n", r"\[0, 0\.1\] for position_noise \(rad\)$"),
    (REC + "velocity_noise = 1e9\n", r"\[0, 10\] for velocity_noise \(rad/s\)$"),
    (REC + "effort_noise = 1e9\n", r"\[0, 100\] for effort_noise \(N m\)$"),
    (REC + "base_noise = 1.0\n", r"\[0, 0\.1\] for base_noise \(m\)$"),
    (REC + "epoch_ns = -1\n", r"value -1 out of range \[0, 4102444800000000000\] for epoch_ns"),
    (REC + "epoch_ns = 1.7e18\n", "field 'epoch_ns' must be an integer, got 1.7e"),
    (GAIT + "step_length = 2.0\n", r"\[gait\]: value 2 out of range \[0, 0\.25\] for step_length"),
    (GAIT + "swing_height = 1.0\n", r"\[gait\]: value 1 out of range \[0, 0\.3\] for swing_"),
    (GAIT + "stand_end_s = 1e300\n", r"value 1e\+300 out of range \[0\.1, 10\] for stand_end_s"),
    ('name = "x"\nsteps = 9223372036854775807\n', r"9223372036854775807 out of range \[1, 50\]"),
    (MASS + "value = inf\n", "field 'value' must be a finite number, got inf$"),
    (MASS + "value = 2.0\nonset_s = nan\n", "field 'onset_s' must be a finite number, got nan$"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "message"), BAD + OUT_OF_RANGE)
def test_bad_scenarios_name_the_file_table_and_field(tmp_path, text, message):
    path = tmp_path / "my.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}: .*{message}"):
        load_scenario(path)


def test_every_number_of_a_scenario_has_a_range():
    from dataclasses import fields

    from trajcheck.simulate.scenario import FAULT_KINDS, GAIT_KEYS, RANGES, Fault, RecordingOptions

    numeric = {
        f.name for f in fields(RecordingOptions) if f.type in ("float", "int")
    }  # fmt: skip
    assert set(RANGES["recording"]) == numeric
    assert set(RANGES["gait"]) == set(GAIT_KEYS)
    assert set(RANGES["value"]) == {k for k, (need, _) in FAULT_KINDS.items() if "value" in need}
    fault_numbers = {f.name for f in fields(Fault) if f.type in ("float", "int")} - {"value"}
    assert set(RANGES["faults"]) == fault_numbers
    for table in RANGES.values():
        assert all(r.low < r.high and r.why for r in table.values())


def _edges():
    """(table text, field) at both ends of every range, on a walk of 17.8 s at 1 kHz."""
    from trajcheck.simulate.scenario import FAULT_KINDS, RANGES

    # The hip pitch: its inertia allows the whole damping range (JOINT_INERTIA).
    targets = {"joint": 'joint = "l_leg_hpy"\n', "link": 'link = "l_lleg"\n'}
    for kind, r in RANGES["value"].items():
        need = FAULT_KINDS[kind][0]
        extra = "".join(targets[k] for k in need if k in targets)
        for x in (r.low, r.high):
            yield f'[[faults]]\nkind = "{kind}"\n{extra}value = {x!r}\n', kind
    for key, r in RANGES["faults"].items():
        kind = "push" if key in ("duration_s", "direction_deg") else "trip"
        high = {"onset_s": 17.8, "step": 6}.get(key, r.high)
        for x in (r.low, high):
            yield (
                f'[[faults]]\nkind = "{kind}"\n{key} = {x!r}\n'
                + ("value = 1.0\n" if kind == "push" else ""),
                key,
            )
    for table in ("recording", "gait"):
        for key, r in RANGES[table].items():
            high = 1e-4 if key == "jitter_s" else r.high  # a tenth of 1 ms
            for x in (r.low, high):
                yield f"[{table}]\n{key} = {x!r}\n", key


@pytest.mark.parametrize(("table", "key"), list(_edges()))
def test_both_ends_of_every_range_are_accepted(table, key):
    gait = "" if table.startswith("[gait]") else "[gait]\nstand_end_s = 10.0\n"  # 17.8 s walk
    sc = parse_scenario(f'name = "edge"\n{table}{gait}')
    assert sc.name == "edge"


def test_the_largest_clock_values_record_without_overflow(make_synthetic):
    """epoch_ns, jitter and log delay at their largest: stamps stay int64, in order."""
    import numpy as np

    from trajcheck.simulate import record

    sc = parse_scenario(
        'name = "late"\n[recording]\nepoch_ns = 4102444800000000000\njitter_s = 0.0001\n'
        "log_delay_s = 1.0\nlog_delay_jitter_s = 0.1\n"
    )
    rec = record(make_synthetic(sc), None, np.random.default_rng(3))
    assert rec.stamp_ns.dtype == np.int64
    assert np.all(np.diff(rec.stamp_ns) > 0)
    assert rec.stamp_ns[0] >= 4_102_444_800_000_000_000
    assert rec.stamp_ns[-1] < 4_102_444_800_000_000_000 + 1_003 * 10**9  # offset <= 1000 s


def test_joint_inertia_is_the_robots_mass_matrix_diagonal():
    """JOINT_INERTIA (which bounds a damping fault) matches PyBullet's mass matrix at rest."""
    import numpy as np
    import pybullet

    from trajcheck.simulate.gait import REST_POSE
    from trajcheck.simulate.scenario import JOINT_INERTIA
    from trajcheck.simulate.world import World

    world = World(0.88)
    try:
        c = world.client
        movable = [
            i
            for i in range(c.getNumJoints(world.robot))
            if c.getJointInfo(world.robot, i)[2] != pybullet.JOINT_FIXED
        ]
        q = [0.0] * len(movable)
        for name, value in REST_POSE.items():
            q[movable.index(world.joint_index[JOINT_NAMES.index(name)])] = value
        # The free base's 6 coordinates come first; the joint block is the fixed-base one.
        diagonal = np.diag(np.array(c.calculateMassMatrix(world.robot, q)))[-len(movable) :]
    finally:
        world.close()
    got = [diagonal[movable.index(world.joint_index[k])] for k in range(len(JOINT_NAMES))]
    np.testing.assert_allclose(got, [JOINT_INERTIA[n] for n in JOINT_NAMES], rtol=1e-3)


@pytest.mark.slow
def test_the_largest_damping_allowed_on_the_lightest_joint_still_walks(make_reduced):
    """The wrist (0.003 kg m^2) at its bound, 0.9 N m s/rad: no divergence, no fall (at 3 N m
    s/rad its velocity reached 81 rad/s; at 200 an ankle diverges within 23 ms)."""
    import numpy as np

    from trajcheck.simulate import simulate_run

    sc = make_reduced(
        "normal", '[[faults]]\nkind = "joint_damping"\njoint = "l_arm_wry"\nvalue = 0.9\n'
    )
    run = simulate_run(sc, 1)
    assert run.truth["fall_start_s"] is None
    assert np.abs(run.qd).max() < 50.0  # rad/s; a normal walk peaks near 36
