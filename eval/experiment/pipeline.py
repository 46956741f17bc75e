"""The paper's experiment as a pipeline: recipe -> simulated runs -> lake -> model -> SCORES ->
report. Every step reuses what is already there, so a second run costs seconds.

The recipe (`experiment.recipe`) names the groups of runs, the plan (`experiment.plan`) where
each run goes. The work folder holds

    WORK/runs/<group>/<scenario>_seed<S>.<ext>  simulated logs (+ .truth.json sidecars)
    WORK/lakes/train, WORK/lakes/test           the lakes (ingest is idempotent)
    WORK/model.trajcheck                        the detector, refitted only when its inputs change
    WORK/model.inputs.json                      what it was fitted on (sources and parameters)
    WORK/scores/                                SCORES of the test runs (kept per model hash)
    WORK/report/                                report.md, report.html
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from trajcheck.core.files import write_text_atomic
from trajcheck.core.jsonio import to_json
from trajcheck.eval.errors import EvalError
from trajcheck.eval.experiment.plan import PlannedRun, plan_runs
from trajcheck.eval.experiment.recipe import ROLES, Recipe

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

    from trajcheck.eval.detect.estimator import Detector

__all__ = [
    "MODEL_CODE",
    "ExperimentResult",
    "ProgressStep",
    "fit_or_reuse",
    "ingest_runs",
    "inputs_hash",
    "json_digest",
    "module_sources",
    "progress_bars",
    "run_experiment",
    "run_ids_by_group",
    "score_into",
    "simulate_missing",
]


@dataclass
class ExperimentResult:
    """Where everything went, and the report's summary.

    simulated / scored: runs simulated / scored by this call (0 when all was reused);
    reused_model: the model file was loaded, not fitted; groups: test run_id -> group name.
    """

    work: Path
    train_lake: Path
    test_lake: Path
    model: Path
    scores: Path
    report: Path
    summary: dict[str, Any]
    simulated: int
    reused_model: bool
    scored: int
    train_ids: list[str]
    test_ids: list[str]
    groups: dict[str, str]


# --- progress bars ----------------------------------------------------------------------------


@contextmanager
def progress_bars(console: Console | None, enabled: bool) -> Iterator[Progress | None]:
    """Rich progress bars on `console`, one per step; None (no bars) when not `enabled`."""
    if not enabled:
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description:<10}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
    ) as p:
        yield p


class ProgressStep:
    """The bar of one step on `progress` (or nothing at all when `progress` is None).

    total: the step's count of items (None: not known yet); completed: items already done.
    """

    def __init__(
        self, progress: Progress | None, label: str, total: int | None = None, completed: int = 0
    ) -> None:
        self.progress = progress
        self.task = None if progress is None else progress.add_task(label, total=total)
        if total is not None:
            self.update(completed, total)  # stops the bar's clock at once when all are done

    def update(self, completed: int, total: int | None) -> None:
        """Show `completed` of `total` items done."""
        if self.progress is not None and self.task is not None:
            self.progress.update(self.task, completed=completed, total=total)

    def advance(self) -> None:
        """One more item done."""
        if self.progress is not None and self.task is not None:
            self.progress.advance(self.task)


# --- simulate ---------------------------------------------------------------------------------


def _simulate_one(run: PlannedRun) -> None:
    """Simulate, record and write one planned run (the simulator writes atomically, with the
    truth sidecar)."""
    from trajcheck.simulate import simulate_one

    simulate_one(run.scenario, run.seed, run.format, run.path.parent)


def _warm_simulator(runs: Sequence[PlannedRun]) -> None:
    """Compute (or load) the nominal walk once here, so worker processes find it cached."""
    from trajcheck.simulate import GaitParams
    from trajcheck.simulate.feedforward import nominal

    for steps in sorted({r.scenario.steps for r in runs}):
        nominal(GaitParams(steps=steps))


def _exists(run: PlannedRun) -> bool:
    return run.path.exists() and Path(f"{run.path}.truth.json").exists()


def simulate_missing(
    runs: Sequence[PlannedRun],
    *,
    progress: Progress | None = None,
    jobs: int = 1,
    simulate: Callable[[PlannedRun], None] | None = None,
    label: str = "simulate",
) -> int:
    """Simulate the planned runs whose files are not there yet; returns how many it made.

    jobs > 1: that many worker processes ('spawn'); simulate: a stand-in for the simulator.
    """
    # Looked up at call time (not bound as a default), so a stand-in can replace it.
    simulate = simulate or _simulate_one
    todo = [r for r in runs if not _exists(r)]
    bar = ProgressStep(progress, label, total=len(runs), completed=len(runs) - len(todo))
    for r in todo:
        r.path.parent.mkdir(parents=True, exist_ok=True)
    if jobs > 1 and len(todo) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        if simulate is _simulate_one:
            _warm_simulator(todo)
        # 'spawn': never fork a process that may hold a PyBullet client.
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=ctx) as pool:
            for _ in pool.map(simulate, todo):
                bar.advance()
    else:
        for r in todo:
            simulate(r)
            bar.advance()
    return len(todo)


# --- ingest -----------------------------------------------------------------------------------


def ingest_runs(
    runs: Sequence[PlannedRun],
    lake_path: Path,
    *,
    progress: Progress | None = None,
    label: str = "ingest",
    com: bool = True,
) -> dict[str, PlannedRun]:
    """Ingest the planned runs' files into the lake (idempotent); run_id -> planned run.

    com: derive the centre-of-mass channels (forward kinematics). Raises EvalError when a file
    fails to ingest or a run is missing from the lake afterwards.
    """
    from trajcheck.ingest import Lake, ingest_paths

    bar = ProgressStep(progress, label)
    report = ingest_paths(
        [r.path for r in runs],
        lake_path,
        progress=None if progress is None else (lambda done, total, _path: bar.update(done, total)),
    )
    failed = [r for r in report.results if r.status == "failed"]
    if failed:
        raise EvalError(
            f"{failed[0].path}: ingest failed: {failed[0].error}"
            + (f" (and {len(failed) - 1} more)" if len(failed) > 1 else "")
        )
    matched = run_ids_by_group(Lake(lake_path).runs(), runs)
    if len(matched) < len(runs):
        raise EvalError(
            f"{lake_path}: {len(runs) - len(matched)} of {len(runs)} simulated runs are not "
            "in the lake after ingest"
        )
    return matched


def run_ids_by_group(lake_runs: pd.DataFrame, runs: Sequence[PlannedRun]) -> dict[str, PlannedRun]:
    """run_id -> planned run, matched by the source file each lake run came from."""
    by_path = {str(r.path.resolve()): r for r in runs}
    out = {}
    for run_id, src in zip(lake_runs["run_id"], lake_runs["source_path"], strict=True):
        key = str(Path(src).resolve())
        if key in by_path:
            out[str(run_id)] = by_path[key]
    return out


# --- fit, or reuse the model --------------------------------------------------------------------

#: Modules whose code decides the fitted model: a change in any of them means a refit.
MODEL_CODE = (
    "trajcheck.eval.detect.estimator",
    "trajcheck.eval.detect.model_file",
    "trajcheck.eval.detect.scoring",
    "trajcheck.eval.detect.calibration",
    "trajcheck.eval.detect.local_stats",
    "trajcheck.eval.detect.projection",
    "trajcheck.eval.detect.alignment",
    "trajcheck.eval.detect.curve",
    "trajcheck.eval.detect.groups",
    "trajcheck.model.registration",
    "trajcheck.model.spline",
    "trajcheck.model.solve",
    "trajcheck.model.binning",
    "trajcheck.model.gramian",
)


def module_sources(names: Sequence[str]) -> Iterator[tuple[str, bytes]]:
    """(name, source bytes) of each module of `names` that is a source file, in order.

    For cache keys: results that hash the code they came from are redone after an upgrade.
    """
    import importlib.util

    for name in names:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin and Path(spec.origin).is_file():
            yield name, Path(spec.origin).read_bytes()


def json_digest(doc: Any) -> str:
    """sha256 (hex) of `doc` as canonical JSON (sorted keys, `core.jsonio`'s encoding)."""
    return hashlib.sha256(to_json(doc, sort_keys=True).encode()).hexdigest()


def inputs_hash(lake_runs: pd.DataFrame, params: Mapping[str, Any]) -> str:
    """What a fitted model depends on, as a sha256 (hex): the training runs (run_id and source
    hash, in any order), the detector parameters, and the code of MODEL_CODE.

    lake_runs: the training lake's runs table (columns run_id, source_sha256).
    """
    code = hashlib.sha256()
    for name, source in module_sources(MODEL_CODE):
        code.update(name.encode() + b"\0" + source)
    return json_digest(
        {
            "sources": sorted(zip(lake_runs["run_id"], lake_runs["source_sha256"], strict=True)),
            "params": {k: params[k] for k in sorted(params)},
            "code": code.hexdigest(),
        }
    )


def _reusable(model_path: Path, record: Path, digest: str) -> Detector | None:
    """The saved model when its record says it was fitted on these inputs, else None."""
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.errors import DetectorFileError, IncompatibleModelError

    if not (model_path.is_file() and record.is_file()):
        return None
    try:
        if json.loads(record.read_text()).get("hash") != digest:
            return None
    except json.JSONDecodeError:
        return None
    try:
        return Detector.load(model_path)
    except (DetectorFileError, IncompatibleModelError):
        return None  # written by another trajcheck: fit again


def fit_or_reuse(
    train_lake: Path, model_path: Path, params: Mapping[str, Any], *, progress: Progress | None
) -> tuple[Detector, bool]:
    """The detector of the training lake, and whether it was reused: loaded from `model_path`
    when it was fitted on the same sources with the same parameters (recorded in
    WORK/model.inputs.json), else fitted, saved, and recorded."""
    from trajcheck.eval.engines.local import fit_lake
    from trajcheck.ingest import Lake

    digest = inputs_hash(Lake(train_lake).runs(), params)
    record = model_path.with_name(model_path.stem + ".inputs.json")
    detector = _reusable(model_path, record, digest)
    if detector is not None:
        return detector, True
    bar = ProgressStep(progress, "fit")
    detector = fit_lake(train_lake, out=model_path, **dict(params))
    write_text_atomic(record, to_json({"hash": digest, "train": detector.run_ids_}, indent=2))
    bar.update(1, 1)
    return detector, False


# --- score --------------------------------------------------------------------------------------


def score_into(
    detector: Detector,
    lake_path: Path,
    scores_path: Path,
    *,
    progress: Progress | None,
    label: str = "score",
    model_path: Path | None = None,
) -> int:
    """Score the lake into SCORES with the detector's engine (runs already scored by this model
    are skipped); records lake and model in SCORES/meta.json for `trajcheck report`. Returns
    how many runs it scored now."""
    from trajcheck.eval.engines.local import score_lake
    from trajcheck.eval.engines.scores import write_meta

    bar = ProgressStep(progress, label)
    report = score_lake(
        detector, lake_path, scores_path, progress=lambda _run, done, total: bar.update(done, total)
    )
    n = len(report.scored) + len(report.skipped)
    bar.update(n, n)
    meta = {"lake": str(lake_path), "model": None if model_path is None else str(model_path)}
    write_meta(scores_path, meta)
    return len(report.scored)


# --- the whole experiment -----------------------------------------------------------------------


def run_experiment(
    recipe: Recipe,
    work: str | Path,
    *,
    console: Console | None = None,
    show_progress: bool = True,
    jobs: int = 1,
    n_boot: int = 500,
    figures: bool = True,
    simulate: Callable[[PlannedRun], None] | None = None,
) -> ExperimentResult:
    """Simulate, ingest, fit, score and report `recipe` in the folder `work`, reusing results.

    Training and test runs go to two lakes (WORK/lakes/train, WORK/lakes/test), so the detector
    is fitted on exactly the training runs and SCORES holds exactly the test runs. jobs:
    simulation processes; n_boot: bootstrap replicates of the report's intervals; figures: draw
    the flagged runs in the report; simulate: a stand-in for the simulator (tests).
    """
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    planned = plan_runs(recipe, work)
    lakes = {role: work / "lakes" / role for role in ROLES}
    model_path, scores_path = work / "model.trajcheck", work / "scores"
    with progress_bars(console, show_progress) as progress:
        made = simulate_missing(planned, progress=progress, jobs=jobs, simulate=simulate)
        ingested = {
            role: ingest_runs(
                [p for p in planned if p.role == role],
                lake,
                progress=progress,
                com=recipe.com,
                label=f"ingest {role}",
            )
            for role, lake in lakes.items()
        }
        detector, reused = fit_or_reuse(
            lakes["train"], model_path, recipe.detector, progress=progress
        )
        scored = score_into(
            detector, lakes["test"], scores_path, progress=progress, model_path=model_path
        )
    groups = {r: p.group for r, p in ingested["test"].items()}
    summary, report = _report(
        detector, lakes, model_path, scores_path, work / "report", groups, n_boot, figures
    )
    return ExperimentResult(
        work=work,
        train_lake=lakes["train"],
        test_lake=lakes["test"],
        model=model_path,
        scores=scores_path,
        report=report,
        summary=summary,
        simulated=made,
        reused_model=reused,
        scored=scored,
        train_ids=sorted(ingested["train"]),
        test_ids=sorted(ingested["test"]),
        groups=groups,
    )


def _report(
    detector: Detector,
    lakes: Mapping[str, Path],
    model_path: Path,
    scores_path: Path,
    out: Path,
    groups: Mapping[str, str],
    n_boot: int,
    figures: bool,
) -> tuple[dict[str, Any], Path]:
    """The test runs' summary, and the report written to `out` (its HTML page's path)."""
    from trajcheck.eval.report import (
        DetectorFigures,
        flagged_figures,
        nominal_rates,
        read_scores,
        summarize,
        truth_from_lake,
        write_report,
    )
    from trajcheck.eval.report.about import about, model_summary
    from trajcheck.eval.report.render import run_names

    truth, _ = truth_from_lake(lakes["test"])
    scores = read_scores(scores_path)
    names = run_names(lakes["test"])
    summary = summarize(
        scores, truth, groups, names=names, n_boot=n_boot, **nominal_rates(detector)
    )
    summary["lake"], summary["model"] = str(lakes["test"]), str(model_path)
    summary["about"] = about(model_summary(detector, model_path))
    source = DetectorFigures(detector, lakes["test"], train_lake=lakes["train"])
    drawn = flagged_figures(summary, scores, truth, source) if figures else []
    return summary, write_report(summary, out, drawn).html
