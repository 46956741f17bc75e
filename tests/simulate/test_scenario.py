"""Scenario files: the four shipped ones, and bad files that must fail clearly."""

from __future__ import annotations

import pytest

from trajcheck.simulate import ScenarioError, load_scenario, parse_scenario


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
"""
    sc = parse_scenario(text)
    assert [f.kind for f in sc.faults] == [
        "link_mass_scale", "encoder_bias", "encoder_noise", "effort_gain", "push"
    ]  # fmt: skip
    assert sc.faults[0].onset_s == 2.0
    assert sc.faults[4].duration_s == 0.2
    assert sc.faults[4].as_table() == {
        "kind": "push", "value": -150.0, "duration_s": 0.2, "onset_s": 4.0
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
        r"field 'value' \(mass scale\) must be > 0, got -3.0",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "joint_friction"\njoint = "l_leg_kny"\nvalue = -1\n',
        r"field 'value' must be >= 0 for 'joint_friction'",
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
    ('name = "x"\nsteps = 3\n[[faults]]\nkind = "trip"\nstep = 5\n', r"'step' must be in 1\.\.3"),
    (
        'name = "x"\n[[faults]]\nkind = "trip"\n[[faults]]\nkind = "trip"\n',
        "at most one 'trip'",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "trip"\nheight_m = 0\n',
        "field 'height_m' must be > 0",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "push"\nvalue = 10.0\nduration_s = -1\n',
        "field 'duration_s' must be > 0",
    ),
    (
        'name = "x"\n[[faults]]\nkind = "push"\nvalue = 10.0\nonset_s = -1\n',
        "field 'onset_s' must be >= 0",
    ),
    ('name = "x"\nfaults = 3\n', "field 'faults' must be an array of tables"),
    ('name = "x"\nfaults = [3]\n', r"faults\[0\]: must be a table"),
    ('name = "x"\nsteps = 0\n', r"field 'steps' must be in 1\.\.50"),
    ('name = "x"\nsteps = 2.5\n', "field 'steps' must be an integer"),
    ('name = "x"\nbehavior = "dance"\n', "field 'behavior' is 'dance'; expected 'walk'"),
    ("steps = 2\n", "field 'name' must be a non-empty string"),
    ('name = "x"\ncolour = "red"\n', r"unknown key 'colour' \(known: behavior,"),
    (
        'name = "x"\n[recording]\nrate = 200\n',
        r"\[recording\]: unknown key 'rate' \(known: base_noise,",
    ),
    ('name = "x"\n[recording]\nrate_hz = 5000\n', r"'recording.rate_hz' must be in 1\.\.1000"),
    ('name = "x"\n[recording]\ndrop_prob = 1.0\n', "'recording.drop_prob' must be < 1"),
    ('name = "x"\n[recording]\njitter_s = -1.0\n', "'recording.jitter_s' must be >= 0"),
    ('name = "x"\n[recording]\npermute_names = 1\n', "'recording.permute_names' must be true"),
    ('name = "x"\nrecording = 3\n', r"\[recording\] must be a table"),
    ('name = "x"\n[gait]\npace = 2\n', r"\[gait\]: unknown key 'pace' \(known: double_s,"),
    ('name = "x"\n[gait]\nsingle_s = 0.0\n', r"'gait.single_s' must be in 0.1\.\.5"),
    ('name = "x"\ngait = 1\n', r"\[gait\] must be a table"),
    ('name = "x"\n[[faults]\nkind = "trip"\n', "not valid TOML"),
]


@pytest.mark.parametrize(("text", "message"), BAD)
def test_bad_scenarios_name_the_file_and_field(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError, match=rf"bad\.toml: .*{message}"):
        load_scenario(path)


def test_unknown_scenario_name_lists_the_shipped_ones():
    with pytest.raises(ScenarioError, match=r"no shipped scenario.*knee_degraded, mass_x3, normal"):
        load_scenario("nope")


def test_unreadable_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "\xe9"\n')
    with pytest.raises(ScenarioError, match=r"latin1\.toml: cannot read the scenario file"):
        load_scenario(path)
