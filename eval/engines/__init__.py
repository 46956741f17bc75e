"""Scoring engines: the SCORES contract once, and the local and Ray engines on top of it."""

from __future__ import annotations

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
