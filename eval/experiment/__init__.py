"""The paper's experiment: recipe -> simulated runs -> lakes -> model -> SCORES -> report."""

from __future__ import annotations

from typing import TYPE_CHECKING

from trajcheck.core.lazy import lazy_exports

if TYPE_CHECKING:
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

# torch and friends load on first use, so that `trajcheck --help` starts fast.
_LAZY = {
    "ComparisonResult": "pipeline",
    "DemoResult": "demo",
    "DoseFault": "pipeline",
    "DoseResponse": "pipeline",
    "ExperimentResult": "pipeline",
    "Group": "pipeline",
    "PlannedRun": "pipeline",
    "Recipe": "pipeline",
    "RecipeError": "pipeline",
    "demo_tables": "demo",
    "fit_or_reuse": "pipeline",
    "ingest_runs": "pipeline",
    "load_recipe": "pipeline",
    "parse_recipe": "pipeline",
    "plan_dose_runs": "pipeline",
    "plan_runs": "pipeline",
    "print_paper_demo": "demo",
    "recipe_dir": "pipeline",
    "run_compare": "pipeline",
    "run_demo": "demo",
    "run_experiment": "pipeline",
    "run_paper_demo": "demo",
    "score_into": "pipeline",
    "simulate_missing": "pipeline",
}
__getattr__ = lazy_exports(__name__, _LAZY)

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
