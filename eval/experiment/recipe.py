"""Recipes: which runs the experiment simulates, and the scenario each run follows.

A recipe (datasets/recipes/paper.toml) names groups of runs: a scenario from
datasets/scenarios/, how many runs, their seeds, optional recording overrides, and the group's
role (training or test); optionally a dose-response study (one fault kind at increasing levels
on the normal walk). Recipes are read with the one TOML reader (`trajcheck.core.toml`): every
table refuses keys nobody reads, and every error names the file and the table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trajcheck.core.datasets import datasets_dir
from trajcheck.core.toml import check_keys, parse_toml, read_named_toml, toml_value
from trajcheck.eval.errors import RecipeError

if TYPE_CHECKING:
    from trajcheck.simulate.scenario import Scenario

__all__ = [
    "FORMATS",
    "ROLES",
    "DoseFault",
    "DoseResponse",
    "Group",
    "Recipe",
    "RecipeError",
    "dose_scenario",
    "group_scenario",
    "load_recipe",
    "parse_recipe",
    "recipe_dir",
    "scenario_toml",
]

#: What the simulator writes (trajcheck.simulate.FORMATS): Parquet, ROS1 .bag, ROS2 mcap / db3.
FORMATS = ("parquet", "bag", "mcap", "db3")
ROLES = ("train", "test")

#: The keys each recipe table may hold.
_RECIPE_KEYS = ("name", "description", "format", "detector", "groups", "dose_response", "ingest")
_GROUP_KEYS = ("name", "scenario", "runs", "seed", "role", "recording", "format")
_DOSE_KEYS = ("runs", "seed", "detect_share", "faults")
_DOSE_FAULT_KEYS = ("kind", "levels", "joint", "link")
_INGEST_KEYS = ("com",)


@dataclass(frozen=True)
class Group:
    """Runs of one scenario: `runs` of them, seeds seed, seed + 1, ...; role train or test."""

    name: str
    scenario: str
    runs: int
    seed: int
    role: str = "test"
    recording: Mapping[str, Any] = field(default_factory=dict)
    format: str | None = None


@dataclass(frozen=True)
class DoseFault:
    """One fault kind of the dose-response study, at increasing levels."""

    kind: str
    levels: tuple[float, ...]
    joint: str | None = None
    link: str | None = None


@dataclass(frozen=True)
class DoseResponse:
    """How many runs per level, from which seed, and the share that counts as detected."""

    faults: tuple[DoseFault, ...]
    runs: int = 10
    seed: int = 9000
    detect_share: float = 0.9


@dataclass(frozen=True)
class Recipe:
    """A parsed, validated recipe."""

    name: str
    groups: tuple[Group, ...]
    format: str = "parquet"
    description: str = ""
    detector: Mapping[str, Any] = field(default_factory=dict)
    dose_response: DoseResponse | None = None
    source: str = "<string>"
    #: Derived centre-of-mass channels at ingest (the fall's signal; costs forward kinematics).
    com: bool = True


def recipe_dir() -> Path:
    """The shipped recipes, `datasets/recipes/`."""
    return datasets_dir("recipes")


def load_recipe(name_or_path: str | Path) -> Recipe:
    """Read a recipe: a path to a .toml file, or the name of one in `recipe_dir()`."""
    path, text = read_named_toml(name_or_path, recipe_dir(), "recipe", RecipeError)
    return parse_recipe(text, str(path))


def parse_recipe(text: str, source: str = "<string>") -> Recipe:
    """Parse and validate recipe TOML `text`; `source` names it in errors (RecipeError)."""
    data = parse_toml(text, source, RecipeError)
    check_keys(data, _RECIPE_KEYS, source, RecipeError)
    name = data.get("name")
    _check(isinstance(name, str) and bool(name), source, "field 'name' must be a non-empty string")
    fmt = _choice(source, "format", data.get("format", "parquet"), FORMATS)
    groups = _parse_groups(source, data.get("groups"), fmt)
    detector = data.get("detector", {})
    _check(isinstance(detector, dict), source, "field 'detector' must be a table")
    dose = data.get("dose_response")
    return Recipe(
        name=name,
        groups=groups,
        format=fmt,
        description=str(data.get("description", "")),
        detector=dict(detector),
        dose_response=None if dose is None else _parse_dose(f"{source}: dose_response", dose),
        source=source,
        com=_parse_ingest(source, data.get("ingest", {})),
    )


# --- the tables of a recipe -----------------------------------------------------------------


def _check(cond: bool, where: str, message: str) -> None:
    if not cond:
        raise RecipeError(f"{where}: {message}")


def _table(where: str, t: Any, allowed: Sequence[str], what: str = "a table") -> dict[str, Any]:
    """`t` as a table holding only `allowed` keys (else a RecipeError naming `where`)."""
    _check(isinstance(t, dict), where, f"must be {what}")
    check_keys(t, allowed, where, RecipeError)
    return t


#: Bounds of a recipe's integers: runs per group (or per dose level), and base seeds (the
#: simulator derives 32-bit run seeds from them, `trajcheck.simulate.run_seed`).
MAX_RUNS = 10_000
MAX_SEED = 2**32 - 1


def _int(where: str, key: str, value: Any, low: int, high: int) -> int:
    _check(
        isinstance(value, int) and not isinstance(value, bool) and low <= value <= high,
        where,
        f"field '{key}' must be an integer in [{low}, {high}], got {value!r}",
    )
    return int(value)


def _file_name(where: str, key: str, value: Any) -> str:
    """`value` checked to be a plain file name (it names a folder of the experiment)."""
    from trajcheck.simulate.scenario import check_file_name

    return check_file_name(value, f"{where}: field '{key}'", RecipeError)


def _choice(where: str, key: str, value: Any, options: Sequence[str]) -> str:
    _check(
        value in options, where, f"field '{key}' is {value!r}; expected one of {', '.join(options)}"
    )
    return str(value)


def _parse_groups(source: str, raw: Any, default_format: str) -> tuple[Group, ...]:
    """The [[groups]]: unique names, and enough training runs for the detector."""
    _check(
        isinstance(raw, list) and bool(raw), source, "field 'groups' needs at least one [[groups]]"
    )
    groups = tuple(
        _parse_group(f"{source}: groups[{i}]", g, default_format) for i, g in enumerate(raw)
    )
    names = [g.name for g in groups]
    dup = sorted({n for n in names if names.count(n) > 1})
    _check(not dup, source, f"group names must be unique; repeated: {', '.join(dup)}")
    from trajcheck.eval.detect.estimator import MIN_TRAINING_RUNS

    n_train = sum(g.runs for g in groups if g.role == "train")
    _check(
        n_train >= MIN_TRAINING_RUNS,
        source,
        f'the groups with role = "train" need at least {MIN_TRAINING_RUNS} runs in all '
        f"(the detector's leave-one-run-out calibration), got {n_train}",
    )
    return groups


def _parse_group(where: str, t: Any, default_format: str) -> Group:
    t = _table(where, t, _GROUP_KEYS, "a table ([[groups]])")
    for key in ("name", "scenario", "runs", "seed"):
        _check(key in t, where, f"field '{key}' is required")
    name = _file_name(where, "name", t["name"])  # WORK/runs/<name>/
    _check(
        name.isidentifier(),
        where,
        f"field 'name' must be a simple name (letters, digits, _), got {name!r}",
    )
    _check(
        isinstance(t["scenario"], str) and bool(t["scenario"]),
        where,
        "field 'scenario' must name a scenario file",
    )
    recording = t.get("recording", {})
    _check(isinstance(recording, dict), where, "field 'recording' must be a table")
    return Group(
        name=name,
        scenario=t["scenario"],
        runs=_int(where, "runs", t["runs"], 1, MAX_RUNS),
        seed=_int(where, "seed", t["seed"], 0, MAX_SEED),
        role=_choice(where, "role", t.get("role", "test"), ROLES),
        recording=dict(recording),
        format=_choice(where, "format", t.get("format", default_format), FORMATS),
    )


def _parse_dose(where: str, t: Any) -> DoseResponse:
    t = _table(where, t, _DOSE_KEYS)
    share = t.get("detect_share", 0.9)
    _check(
        isinstance(share, int | float) and 0 < share <= 1,
        where,
        f"field 'detect_share' must be in (0, 1], got {share!r}",
    )
    raw = t.get("faults", [])
    _check(isinstance(raw, list) and bool(raw), where, "field 'faults' needs at least one table")
    return DoseResponse(
        faults=tuple(_parse_dose_fault(f"{where}.faults[{i}]", f) for i, f in enumerate(raw)),
        runs=_int(where, "runs", t.get("runs", 10), 1, MAX_RUNS),
        seed=_int(where, "seed", t.get("seed", 9000), 0, MAX_SEED),
        detect_share=float(share),
    )


def _parse_dose_fault(where: str, t: Any) -> DoseFault:
    t = _table(where, t, _DOSE_FAULT_KEYS)
    levels = t.get("levels")
    _check(
        isinstance(levels, list)
        and bool(levels)
        and all(isinstance(x, int | float) and math.isfinite(x) for x in levels)
        and list(levels) == sorted(levels),
        where,
        "field 'levels' must be a non-empty list of numbers in increasing order",
    )
    from trajcheck.simulate.scenario import FAULT_KINDS

    # The kind names the level's folder (WORK/runs/dose/dose_<kind>_<level>/): a fault kind.
    _choice(where, "kind", t.get("kind"), sorted(FAULT_KINDS))
    return DoseFault(
        kind=t["kind"],
        levels=tuple(float(x) for x in levels),
        joint=t.get("joint"),
        link=t.get("link"),
    )


def _parse_ingest(source: str, t: Any) -> bool:
    """The [ingest] table: whether ingest derives the centre-of-mass channels."""
    t = _table(f"{source}: ingest", t, _INGEST_KEYS)
    com = t.get("com", True)
    _check(isinstance(com, bool), source, "field 'ingest.com' must be true or false")
    return com


# --- scenarios ------------------------------------------------------------------------------


def scenario_toml(
    name: str, steps: int, faults: Sequence[Mapping[str, Any]], recording: Mapping[str, Any]
) -> str:
    """A scenario file's text, so that the simulator's own parser validates what we build.

    faults: one table per fault (None values left out); recording: the [recording] overrides.
    """
    lines = [f"name = {toml_value(name)}", 'behavior = "walk"', f"steps = {steps}"]
    for f in faults:
        lines.append("[[faults]]")
        lines += [f"{k} = {toml_value(v)}" for k, v in f.items() if v is not None]
    if recording:
        lines.append("[recording]")
        lines += [f"{k} = {toml_value(v)}" for k, v in recording.items()]
    return "\n".join(lines) + "\n"


def group_scenario(group: Group, where: str = "<recipe>") -> Scenario:
    """The group's scenario file with the group's recording overrides applied (validated by
    the simulator's scenario parser, which names the field that is wrong)."""
    from trajcheck.simulate.scenario import load_scenario, parse_scenario

    base = load_scenario(group.scenario)
    if not group.recording:
        return base
    recording = {
        k: v for k, v in base.recording.as_dict().items() if v != getattr(type(base.recording)(), k)
    }
    recording.update(group.recording)
    text = scenario_toml(base.name, base.steps, [f.as_table() for f in base.faults], recording)
    return parse_scenario(text, f"{where}: group {group.name} (scenario {group.scenario})")


def dose_scenario(fault: DoseFault, level: float) -> Scenario:
    """The normal walk with one fault of `fault.kind` at `level` (the fault's own unit)."""
    from trajcheck.simulate.scenario import load_scenario, parse_scenario

    base = load_scenario("normal")
    table = {"kind": fault.kind, "joint": fault.joint, "link": fault.link, "value": level}
    name = f"{fault.kind}_{level:g}"
    return parse_scenario(scenario_toml(name, base.steps, [table], {}), f"dose-response {name}")
