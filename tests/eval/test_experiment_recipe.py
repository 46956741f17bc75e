"""Recipes: the shipped paper recipe, validation errors, the run plan and scenario overrides."""

from __future__ import annotations

from pathlib import Path

import pytest

from trajcheck.eval.experiment import (
    RecipeError,
    dose_scenario,
    load_recipe,
    parse_recipe,
    plan_runs,
)
from trajcheck.simulate import ScenarioError

MINIMAL = """
name = "tiny"
[[groups]]
name = "train"
role = "train"
scenario = "normal"
runs = 10
seed = 10
"""


def test_paper_recipe_is_the_papers_data_set(tmp_path: Path) -> None:
    recipe = load_recipe("paper")
    groups = {g.name: g for g in recipe.groups}
    assert groups["train"].runs == 10  # the paper trains on 10 normal walks
    assert groups["train"].role == "train"
    assert {"normal", "mass_x3", "knee_degraded", "trip_fall", "degraded"} <= set(groups)
    plan = plan_runs(recipe, tmp_path)
    assert len(plan) == sum(g.runs for g in recipe.groups)
    assert len({p.seed for p in plan}) == len(plan)  # no two runs share a seed
    degraded = next(p for p in plan if p.group == "degraded")
    rec = degraded.scenario.recording
    assert rec.rate_hz == 200.0
    assert rec.start_offset_max_s == 0.5
    # About 30 % of samples lost in bursts.
    assert rec.burst_prob * rec.burst_mean / (1 + rec.burst_prob * rec.burst_mean) == pytest.approx(
        0.3, abs=0.01
    )
    mass = next(p for p in plan if p.group == "mass_x3")
    assert mass.scenario.faults[0].link == "l_lleg"
    assert mass.scenario.faults[0].value == 3.0
    # The simulator's own naming, so `trajcheck simulate` reproduces a group's files.
    assert mass.path == tmp_path / "runs" / "mass_x3" / f"mass_x3_seed{mass.seed}.parquet"
    assert recipe.dose_response is not None
    assert recipe.dose_response.detect_share == 0.9


def test_dose_scenarios_put_one_fault_on_the_normal_walk() -> None:
    recipe = load_recipe("paper")
    assert recipe.dose_response is not None
    fault = recipe.dose_response.faults[1]
    scenario = dose_scenario(fault, 5.0)
    assert scenario.name == "joint_damping_5"
    assert [(f.kind, f.joint, f.value) for f in scenario.faults] == [
        ("joint_damping", "l_leg_kny", 5.0)
    ]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("name = [", "not valid TOML"),
        ('nam = "x"', r"^my.toml: unknown key 'nam' \(known: description, detector, "),
        ('name = "x"', "needs at least one"),
        (MINIMAL.replace("runs = 10", "runs = 2"), r"need at least \d+ runs in all .*got 2"),
        (
            MINIMAL.replace("runs = 10", "runs = 0"),
            r"'runs' must be an integer in \[1, 10000\], got 0$",
        ),
        (
            MINIMAL.replace("runs = 10", "runs = 1000000000"),
            r"groups\[0\]: field 'runs' must be an integer in \[1, 10000\], got 1000000000$",
        ),
        (
            MINIMAL.replace("seed = 10", "seed = -1"),
            r"groups\[0\]: field 'seed' must be an integer in \[0, 4294967295\], got -1$",
        ),
        (
            MINIMAL.replace("seed = 10", "seed = 9223372036854775807"),
            r"field 'seed' must be an integer in \[0, 4294967295\], got 9223372036854775807$",
        ),
        (
            MINIMAL.replace('name = "train"', 'name = "../escaped"'),
            r"groups\[0\]: field 'name' is '\.\./escaped': it must not hold '/'",
        ),
        (
            MINIMAL.replace('name = "train"', f'name = "{"g" * 65}"'),
            r"groups\[0\]: field 'name' is 'g{40}\.\.\.': it must be at most 64 bytes in UTF-8",
        ),
        (
            MINIMAL + '[[dose_response.faults]]\nkind = "../../x"\nlevels = [2.0]\n',
            r"dose_response.faults\[0\]: field 'kind' is '\.\./\.\./x'; expected one of "
            r"effort_gain, encoder_bias",
        ),
        (MINIMAL.replace('role = "train"', 'role = "dev"'), "'role' is 'dev'"),
        (MINIMAL.replace("seed = 10", ""), "field 'seed' is required"),
        (MINIMAL.replace('name = "train"', 'name = "a b"'), "simple name"),
        (
            MINIMAL + "colour = 1\n",
            r"^my.toml: groups\[0\]: unknown key 'colour' \(known: format, ",
        ),
        (
            MINIMAL + "[ingest]\ncom = false\nfk = 1\n",
            r"^my.toml: ingest: unknown key 'fk' \(known: com\)",
        ),
        (MINIMAL + "[ingest]\ncom = 1\n", "field 'ingest.com' must be true or false"),
        (MINIMAL + "[dose_response]\nrun = 3\n", r"^my.toml: dose_response: unknown key 'run'"),
        (
            MINIMAL + '[[dose_response.faults]]\nkind = "joint_damping"\nlevel = [2.0]\n',
            r"^my.toml: dose_response.faults\[0\]: unknown key 'level' \(known: joint, kind, ",
        ),
        (MINIMAL.replace('name = "tiny"', 'name = "tiny"\nformat = "csv"'), "'format' is 'csv'"),
        (MINIMAL + MINIMAL.split("\n", 2)[2], "repeated: train"),
        (MINIMAL + "[dose_response]\nfaults = []\n", "needs at least one table"),
        (
            MINIMAL + '[[dose_response.faults]]\nkind = "joint_damping"\nlevels = [5.0, 2.0]\n',
            "increasing order",
        ),
        (MINIMAL + "[dose_response]\ndetect_share = 2\n", "detect_share"),
        (MINIMAL.replace('name = "tiny"', 'name = "tiny"\ndetector = 3'), "'detector' must"),
    ],
)
def test_recipe_errors_name_the_source_and_field(text: str, match: str) -> None:
    with pytest.raises(RecipeError, match=match) as info:
        parse_recipe(text, "my.toml")
    assert str(info.value).startswith("my.toml")


def test_missing_recipe_lists_the_shipped_ones(tmp_path: Path) -> None:
    with pytest.raises(RecipeError, match=r"no shipped recipe of that name \(shipped: .*paper"):
        load_recipe("nope")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(RecipeError, match="cannot read the recipe file"):
        load_recipe(bad)


def test_bad_recording_override_is_caught_by_the_scenario_parser(tmp_path: Path) -> None:
    text = MINIMAL + "[groups.recording]\nrate_hz = 5000.0\n"
    recipe = parse_recipe(text, "r.toml")
    with pytest.raises(ScenarioError, match=r"r.toml: group train .*rate_hz"):
        plan_runs(recipe, tmp_path)


#: Every public name of `trajcheck.eval.experiment` when it was one module.
OLD_NAMES = (
    "FORMATS",
    "ROLES",
    "RecipeError",
    "Group",
    "DoseFault",
    "DoseResponse",
    "Recipe",
    "recipe_dir",
    "parse_recipe",
    "load_recipe",
    "scenario_toml",
    "group_scenario",
    "dose_scenario",
    "PlannedRun",
    "run_file",
    "plan_runs",
    "ExperimentResult",
    "simulate_missing",
    "ingest_runs",
    "run_ids_by_group",
    "fit_or_reuse",
    "score_into",
    "run_experiment",
    "plan_dose_runs",
    "ComparisonResult",
    "run_compare",
)


def test_the_names_of_the_one_module_still_import() -> None:
    import trajcheck.eval.experiment as experiment

    missing = [n for n in OLD_NAMES if n not in experiment.__all__ or not hasattr(experiment, n)]
    assert missing == []


def test_a_dose_level_out_of_range_is_caught_before_anything_runs(tmp_path: Path) -> None:
    from trajcheck.eval.experiment import plan_dose_runs

    text = MINIMAL + (
        '[[dose_response.faults]]\nkind = "link_mass_scale"\nlink = "l_lleg"\n'
        "levels = [2.0, 1e300]\n"
    )
    with pytest.raises(
        ScenarioError,
        match=r"faults\[0\]: value 1e\+300 out of range \[0\.3, 20\] for link_mass_scale",
    ):
        plan_dose_runs(parse_recipe(text, "r.toml"), tmp_path)
    assert list(tmp_path.iterdir()) == []
