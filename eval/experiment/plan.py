"""The run plan: every run a recipe asks for, with its seed and the file it goes to.

    WORK/runs/<group>/<scenario>_seed<S>.<ext>         the recipe's groups
    WORK/runs/dose/dose_<kind>_<level>/...              the dose-response study's runs

Seeds and file names are the simulator's own (`trajcheck.simulate.run_seed`, its writers'
naming), so `trajcheck simulate SCENARIO --runs N --seed S` reproduces a group's files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from trajcheck.eval.experiment.recipe import Recipe, dose_scenario, group_scenario

if TYPE_CHECKING:
    from trajcheck.simulate.scenario import Scenario

__all__ = ["PlannedRun", "plan_dose_runs", "plan_runs", "run_file"]


@dataclass(frozen=True)
class PlannedRun:
    """One run to simulate: its group, index in the group, seed, and the file it goes to.

    role: "train" or "test" (a recipe group's role), or "dose" (the dose-response study).
    """

    group: str
    index: int
    seed: int
    role: str
    scenario: Scenario
    path: Path
    format: str


def run_file(group_dir: Path, scenario: Scenario, seed: int, fmt: str) -> Path:
    """Where the simulator writes run `seed` of `scenario` in `group_dir` (its naming)."""
    from trajcheck.simulate.writers import run_path

    return run_path(group_dir, f"{scenario.name}_seed{seed}", fmt)


def plan_runs(recipe: Recipe, work: Path) -> list[PlannedRun]:
    """Every run of the recipe, in order, with its output path under WORK/runs/<group>/.

    Run k of a group has the simulator's seed `run_seed(group.seed, k)`, so
    `trajcheck simulate SCENARIO --runs N --seed S` reproduces a group's files.
    """
    from trajcheck.simulate import run_seed

    out = []
    for g in recipe.groups:
        scenario = group_scenario(g, recipe.source)
        fmt = g.format or recipe.format
        for k in range(g.runs):
            seed = run_seed(g.seed, k)
            path = run_file(work / "runs" / g.name, scenario, seed, fmt)
            out.append(PlannedRun(g.name, k, seed, g.role, scenario, path, fmt))
    return out


def _dose_group_name(kind: str, level: float) -> str:
    return f"dose_{kind}_{level:g}".replace(".", "p").replace("-", "m")


def plan_dose_runs(
    recipe: Recipe, work: Path
) -> tuple[list[PlannedRun], dict[str, tuple[str, float]]]:
    """The dose-response runs (WORK/runs/dose/*, role "dose") and each group's (kind, level);
    ([], {}) when the recipe has no [dose_response]."""
    from trajcheck.simulate import run_seed

    dose = recipe.dose_response
    if dose is None:
        return [], {}
    out: list[PlannedRun] = []
    level_of: dict[str, tuple[str, float]] = {}
    for f in dose.faults:
        for li, level in enumerate(f.levels):
            name = _dose_group_name(f.kind, level)
            scenario = dose_scenario(f, level)
            for k in range(dose.runs):
                # Seeds: one block per level, so adding a level leaves the others' runs alone.
                seed = run_seed(dose.seed + 1000 * li, k)
                path = run_file(work / "runs" / "dose" / name, scenario, seed, recipe.format)
                out.append(PlannedRun(name, k, seed, "dose", scenario, path, recipe.format))
            level_of[name] = (f.kind, level)
    return out, level_of
