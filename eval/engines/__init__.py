"""Scoring engines: the SCORES contract once, and the local and Ray engines on top of it.

scores   the SCORES folder: file names, schema, atomic writes, the scoring plan, commit, read
         (its helpers: lake selection, compatibility and column checks, samples_file)
local    fit a detector from a lake; score a lake run by run on this machine
ray      score a lake on Ray (the optional extra `trajcheck[ray]`), the same files
"""

from __future__ import annotations

from trajcheck.eval.engines.local import fit_lake, read_scores, score_lake
from trajcheck.eval.engines.ray import (
    INSTALL_HINT,
    RAY_REQUIREMENT,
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
from trajcheck.eval.engines.scores import (
    META_FILE,
    RUN_COLUMNS,
    RUNS_FILE,
    RUNS_SCHEMA,
    SAMPLE_COLUMNS,
    SAMPLES_DIR,
    ScoreReport,
    Scores,
    ScoringPlan,
    commit_runs,
    plan_scoring,
    prepare_scoring,
    read_meta,
    read_runs,
    read_scores_folder,
    write_atomic,
    write_meta,
    write_samples,
)

__all__ = [
    "INSTALL_HINT",
    "META_FILE",
    "RAY_REQUIREMENT",
    "RUNS_FILE",
    "RUNS_SCHEMA",
    "RUN_COLUMNS",
    "SAMPLES_DIR",
    "SAMPLE_COLUMNS",
    "ActorPlan",
    "RayConnectError",
    "RayEngineError",
    "RayNotInstalledError",
    "RayTimeoutError",
    "ScoreReport",
    "ScoreRuns",
    "Scores",
    "ScoringPlan",
    "commit_runs",
    "fit_lake",
    "import_ray",
    "plan_actors",
    "plan_scoring",
    "prepare_scoring",
    "ray_session",
    "read_meta",
    "read_runs",
    "read_scores",
    "read_scores_folder",
    "score_lake",
    "score_lake_ray",
    "write_atomic",
    "write_meta",
    "write_samples",
]
