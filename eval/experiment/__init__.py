"""The paper's experiment: recipe -> simulated runs -> lakes -> model -> SCORES -> report.

    recipe.py    recipes (groups of runs, the dose-response study) and the scenario of each
    plan.py      every run a recipe asks for: seed and file
    pipeline.py  simulate, ingest, fit or reuse, score, report (`run_experiment`)
    compare.py   trajcheck against the baselines on the same runs (`run_compare`)
    demo.py      `trajcheck demo`: the recipe end to end, and the model-only mode

Every name `trajcheck.eval.experiment` had when it was one module is importable from here.
"""

from __future__ import annotations

from trajcheck.eval.experiment.compare import (
    BASELINE_CODE,
    DOSE_RUNS_FILE,
    ComparisonResult,
    run_compare,
)
from trajcheck.eval.experiment.demo import (
    DemoResult,
    demo_tables,
    print_paper_demo,
    run_demo,
    run_paper_demo,
)
from trajcheck.eval.experiment.pipeline import (
    MODEL_CODE,
    ExperimentResult,
    ProgressStep,
    fit_or_reuse,
    ingest_runs,
    inputs_hash,
    json_digest,
    module_sources,
    progress_bars,
    run_experiment,
    run_ids_by_group,
    score_into,
    simulate_missing,
)
from trajcheck.eval.experiment.plan import PlannedRun, plan_dose_runs, plan_runs, run_file
from trajcheck.eval.experiment.recipe import (
    FORMATS,
    ROLES,
    DoseFault,
    DoseResponse,
    Group,
    Recipe,
    RecipeError,
    dose_scenario,
    group_scenario,
    load_recipe,
    parse_recipe,
    recipe_dir,
    scenario_toml,
)

__all__ = [
    "BASELINE_CODE",
    "DOSE_RUNS_FILE",
    "FORMATS",
    "MODEL_CODE",
    "ROLES",
    "ComparisonResult",
    "DemoResult",
    "DoseFault",
    "DoseResponse",
    "ExperimentResult",
    "Group",
    "PlannedRun",
    "ProgressStep",
    "Recipe",
    "RecipeError",
    "demo_tables",
    "dose_scenario",
    "fit_or_reuse",
    "group_scenario",
    "ingest_runs",
    "inputs_hash",
    "json_digest",
    "load_recipe",
    "module_sources",
    "parse_recipe",
    "plan_dose_runs",
    "plan_runs",
    "print_paper_demo",
    "progress_bars",
    "recipe_dir",
    "run_compare",
    "run_demo",
    "run_experiment",
    "run_file",
    "run_ids_by_group",
    "run_paper_demo",
    "scenario_toml",
    "score_into",
    "simulate_missing",
]
