"""Scoring engines: the SCORES contract once, and the local and Ray engines on top of it."""

from __future__ import annotations

from typing import TYPE_CHECKING

from trajcheck.core.lazy import lazy_exports

if TYPE_CHECKING:
    from trajcheck.eval.engines.local import (
        RUNS_FILE,
        RUNS_SCHEMA,
        SAMPLES_DIR,
        ScoreReport,
        commit_runs,
        fit_lake,
        plan_scoring,
        read_scores,
        score_lake,
        write_atomic,
    )
    from trajcheck.eval.engines.ray import (
        INSTALL_HINT,
        ActorPlan,
        RayConnectError,
        RayEngineError,
        RayNotInstalledError,
        RayTimeoutError,
        ScoreRuns,
        import_ray,
        plan_actors,
        ray_session,
        score_lake_ray,
    )

# torch and friends load on first use, so that `trajcheck --help` starts fast.
_LAZY = {
    "ActorPlan": "ray",
    "INSTALL_HINT": "ray",
    "RUNS_FILE": "local",
    "RUNS_SCHEMA": "local",
    "RayConnectError": "ray",
    "RayEngineError": "ray",
    "RayNotInstalledError": "ray",
    "RayTimeoutError": "ray",
    "SAMPLES_DIR": "local",
    "ScoreReport": "local",
    "ScoreRuns": "ray",
    "commit_runs": "local",
    "fit_lake": "local",
    "import_ray": "ray",
    "plan_actors": "ray",
    "plan_scoring": "local",
    "ray_session": "ray",
    "read_scores": "local",
    "score_lake": "local",
    "score_lake_ray": "ray",
    "write_atomic": "local",
}
__getattr__ = lazy_exports(__name__, _LAZY)

__all__ = [
    "INSTALL_HINT",
    "RUNS_FILE",
    "RUNS_SCHEMA",
    "SAMPLES_DIR",
    "ActorPlan",
    "RayConnectError",
    "RayEngineError",
    "RayNotInstalledError",
    "RayTimeoutError",
    "ScoreReport",
    "ScoreRuns",
    "commit_runs",
    "fit_lake",
    "import_ray",
    "plan_actors",
    "plan_scoring",
    "ray_session",
    "read_scores",
    "score_lake",
    "score_lake_ray",
    "write_atomic",
]
