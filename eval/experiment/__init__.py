"""The paper's experiment: recipe -> simulated runs -> lakes -> model -> SCORES -> report."""

from __future__ import annotations

from trajcheck.eval.experiment.demo import (
    DemoResult,
    demo_tables,
    print_paper_demo,
    run_demo,
    run_paper_demo,
)
from trajcheck.eval.experiment.pipeline import (
    ComparisonResult,
    DoseFault,
    DoseResponse,
    ExperimentResult,
    Group,
    PlannedRun,
    Recipe,
    RecipeError,
    fit_or_reuse,
    ingest_runs,
    load_recipe,
    parse_recipe,
    plan_dose_runs,
    plan_runs,
    recipe_dir,
    run_compare,
    run_experiment,
    score_into,
    simulate_missing,
)

__all__ = [
    "ComparisonResult",
    "DemoResult",
    "DoseFault",
    "DoseResponse",
    "ExperimentResult",
    "Group",
    "PlannedRun",
    "Recipe",
    "RecipeError",
    "demo_tables",
    "fit_or_reuse",
    "ingest_runs",
    "load_recipe",
    "parse_recipe",
    "plan_dose_runs",
    "plan_runs",
    "print_paper_demo",
    "recipe_dir",
    "run_compare",
    "run_demo",
    "run_experiment",
    "run_paper_demo",
    "score_into",
    "simulate_missing",
]
