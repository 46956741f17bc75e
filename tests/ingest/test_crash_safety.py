"""Crash safety: ingest and score killed at their commit points and at random moments, then run
again, leave the lake and SCORES byte for byte as a clean run does.

Each kill is a child process: `os._exit` (no cleanup, no `finally`, as abrupt as kill -9) at the
k-th commit-hook stage of ingest or the k-th rename of either command (every file both commands
publish is renamed into place), or a real SIGKILL at a seeded random moment. The kill points
are counted on a clean run in this process, so they follow the code as it is. The count is
bounded (KILLS_*: 9 ingest and 4 score children today) and the draws seeded (SEED): the same
kills every run.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from ingest_inputs import make_recording, write_wide_parquet

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.engines.local import fit_lake, score_lake
from trajcheck.ingest import ingest_paths

SEED = 20131221
N_RUNS = 8
#: Ingest: pieces of 128 rows, so a run is several files and a kill can land inside one.
INGEST = {"com": False, "rows_per_piece": 128}
#: Score: runs.parquet rewritten every 2 runs, so it has several commit points too.
BATCH_RUNS = 2
#: How many kills at random commit points (besides the chosen ones) and at random moments, per
#: command (a score child imports torch: seconds each).
KILLS_AT_RANDOM_POINTS = {"ingest": 1, "score": 0}
KILLS_AT_RANDOM_MOMENTS = {"ingest": 2, "score": 1}

#: The child: arguments JOB (ingest | score), KILL (hook:K | rename:K | signal:T) and the job's
#: paths. `signal:T` waits for a line on stdin, then works until the parent kills it (T s later).
CHILD = r"""
import os, sys
job, kill, *paths = sys.argv[1:]
kind, _, k = kill.partition(":")
calls = {"hook": 0, "rename": 0}
def count(what):
    calls[what] += 1
    if kind == what and calls[what] == int(k):
        os._exit(9)
def counted(real):
    def call(*args, **kwargs):
        count("rename")
        return real(*args, **kwargs)
    return call
os.rename, os.replace = counted(os.rename), counted(os.replace)
if job == "ingest":
    from trajcheck.ingest import ingest_paths
    work = lambda: ingest_paths(
        [paths[0]], paths[1], commit_hook=lambda stage: count("hook"), **OPTIONS
    )
else:
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.engines.local import score_lake
    detector = Detector.load(paths[0])
    work = lambda: score_lake(detector, paths[1], paths[2], batch_runs=BATCH_RUNS)
print("ready", flush=True)
if kind == "signal":
    sys.stdin.readline()
work()
"""


def _hash(path: Path) -> str:
    return "dir" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()


def _digest(root: Path) -> dict[str, str]:
    """Every entry under `root`: relative path -> sha256 of a file's bytes, or "dir"."""
    return {str(p.relative_to(root)): _hash(p) for p in sorted(root.rglob("*"))}


@contextmanager
def _counting_renames() -> Iterator[list[int]]:
    """Count os.rename and os.replace calls in this process (the child's rename points)."""
    counter = [0]
    with pytest.MonkeyPatch.context() as mp:
        for name in ("rename", "replace"):
            real = getattr(os, name)

            def call(*args: object, _real: Callable[..., object] = real, **kw: object) -> object:
                counter[0] += 1
                return _real(*args, **kw)

            mp.setattr(os, name, call)
        yield counter


def _child(args: list[str]) -> int:
    """Run CHILD with `args` (JOB, KILL, paths); for KILL = signal:T, SIGKILL it T s after it
    starts work. Returns its exit status (9: it killed itself; -9: the parent killed it)."""
    code = f"OPTIONS = {INGEST!r}\nBATCH_RUNS = {BATCH_RUNS}\n{CHILD}"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    assert proc.stdin is not None
    assert proc.stdout.readline() == "ready\n", proc.communicate()[1]
    if args[1].startswith("signal:"):
        proc.stdin.write("go\n")
        proc.stdin.flush()
        time.sleep(float(args[1].split(":")[1]))
        proc.kill()
    _, err = proc.communicate()
    assert proc.returncode in (0, 9, -9), err
    return proc.returncode


def _kill_points(job: str, n: int, rng: np.random.Generator, fixed: tuple[int, ...]) -> list[int]:
    """`fixed` commit points (1-based, negative from the end) of n, and the job's number of
    random ones (KILLS_AT_RANDOM_POINTS)."""
    chosen = {k if k > 0 else n + 1 + k for k in fixed}
    rest = sorted(set(range(1, n + 1)) - chosen)
    size = min(KILLS_AT_RANDOM_POINTS[job], len(rest))
    return sorted(chosen | {int(k) for k in rng.choice(rest, size=size, replace=False)})


def _moments(job: str, rng: np.random.Generator, seconds: float) -> list[str]:
    """The job's kills by SIGKILL (KILLS_AT_RANDOM_MOMENTS) within the `seconds` it works."""
    times = rng.uniform(0, seconds, KILLS_AT_RANDOM_MOMENTS[job])
    return [f"signal:{t:.3f}" for t in times]


@dataclass
class Clean:
    """A clean run of one command: its output, its commit points and how long it worked."""

    out: Path
    digest: dict[str, str]
    renames: int
    seconds: float
    stages: list[str]  # ingest's commit-hook stages, in order (score has none)


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """N_RUNS short wide-Parquet runs of two knees (400 samples at 200 Hz each)."""
    src = tmp_path_factory.mktemp("src")
    for i in range(N_RUNS):
        rec = make_recording(400, 200.0, seed=i, base=False, names=("l_leg_kny", "r_leg_kny"))
        write_wide_parquet(src / f"run{i}.parquet", rec)
    return src


@pytest.fixture(scope="module")
def clean_lake(sources: Path, tmp_path_factory: pytest.TempPathFactory) -> Clean:
    """The sources ingested, commit points counted."""
    lake = tmp_path_factory.mktemp("clean") / "lake"
    stages: list[str] = []
    with _counting_renames() as renames:
        start = time.perf_counter()
        report = ingest_paths([sources], lake, commit_hook=stages.append, **INGEST)
        seconds = time.perf_counter() - start
    assert len(report.added) == N_RUNS
    return Clean(lake, _digest(lake), renames[0], seconds, stages)


@pytest.fixture(scope="module")
def model(clean_lake: Clean) -> Path:
    """A detector fitted on the clean lake's runs, saved."""
    path = clean_lake.out.parent / "model.safetensors"
    fit_lake(clean_lake.out, out=path, device="cpu")
    return path


@pytest.fixture(scope="module")
def clean_scores(clean_lake: Clean, model: Path) -> Clean:
    """The clean lake scored by `model` (read back from its file, as the child does)."""
    out = clean_lake.out.parent / "SCORES"
    with _counting_renames() as renames:
        start = time.perf_counter()
        score_lake(Detector.load(model), clean_lake.out, out, batch_runs=BATCH_RUNS)
        seconds = time.perf_counter() - start
    return Clean(out, _digest(out), renames[0], seconds, [])


def test_a_killed_ingest_reruns_to_a_clean_lake_byte_for_byte(
    sources: Path, clean_lake: Clean, tmp_path: Path
) -> None:
    rng = np.random.default_rng(SEED)
    # Each run passes the same commit stages: kill at each (in a random run), at the first and
    # the last of all, at a random one and at a random rename.
    per_run = len(set(clean_lake.stages))
    assert clean_lake.stages == clean_lake.stages[:per_run] * N_RUNS
    each = [int(rng.integers(N_RUNS)) * per_run + s + 1 for s in range(per_run)]
    points = _kill_points("ingest", len(clean_lake.stages), rng, (1, *each, -1))
    kills = [f"hook:{k}" for k in points]
    kills.append(f"rename:{rng.integers(clean_lake.renames) + 1}")
    statuses = []
    for i, kill in enumerate([*kills, *_moments("ingest", rng, clean_lake.seconds)]):
        lake = tmp_path / f"lake{i}"
        statuses.append(_child(["ingest", kill, str(sources), str(lake)]))
        assert ingest_paths([sources], lake, **INGEST).ok
        assert _digest(lake) == clean_lake.digest, kill
    # Every kill at a commit point killed it there (9); random moments may come after the end.
    assert statuses[: len(kills)] == [9] * len(kills)


@dataclass
class Killed:
    """One killed run and its rerun: the kill, the child's exit status, what the rerun left."""

    kill: str
    status: int
    digest: dict[str, str]


#: What a kill inside `core.files.atomic_write` leaves: a hidden `.NAME.<random>.tmp`.
TEMPORARY = re.compile(r"(^|/)\.[^/]+\.[^/.]+\.tmp$")


@pytest.fixture(scope="module")
def killed_scores(
    clean_lake: Clean, model: Path, clean_scores: Clean, tmp_path_factory: pytest.TempPathFactory
) -> list[Killed]:
    """Score killed at its commit points and at random moments, each time run again."""
    rng = np.random.default_rng(SEED + 1)
    # Renames: a samples file per run, runs.parquet after every BATCH_RUNS runs.
    assert clean_scores.renames == N_RUNS + N_RUNS // BATCH_RUNS
    # The first samples file, the first runs.parquet, the last runs.parquet.
    points = _kill_points("score", clean_scores.renames, rng, (1, BATCH_RUNS + 1, -1))
    detector = Detector.load(model)
    root = tmp_path_factory.mktemp("killed")
    out = []
    kills = [*(f"rename:{k}" for k in points), *_moments("score", rng, clean_scores.seconds)]
    for i, kill in enumerate(kills):
        scores = root / f"SCORES{i}"
        status = _child(["score", kill, str(model), str(clean_lake.out), str(scores)])
        score_lake(detector, clean_lake.out, scores, batch_runs=BATCH_RUNS)
        out.append(Killed(kill, status, _digest(scores)))
    return out


def test_a_killed_score_reruns_to_clean_scores_byte_for_byte(
    clean_scores: Clean, killed_scores: list[Killed]
) -> None:
    for run in killed_scores:
        # Byte for byte, so also no atomic-write temporary left (the rerun sweeps them).
        left = [k for k in run.digest if TEMPORARY.search(k)]
        assert left == [], run.kill
        assert run.digest == clean_scores.digest, run.kill
        if not run.kill.startswith("signal"):
            assert run.status == 9, run.kill  # killed at that commit point
