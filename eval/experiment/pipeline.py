"""The paper's experiment as a pipeline: recipe -> simulated runs -> lake -> model -> SCORES ->
report. Every step reuses what is already there, so a second run costs seconds.

A recipe (datasets/recipes/paper.toml) names groups of runs: a scenario from
datasets/scenarios/, how many runs, their seeds, optional recording overrides, and the group's
role (training or test). The work folder holds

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
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from trajcheck.core.datasets import datasets_dir
from trajcheck.core.toml import read_named_toml
from trajcheck.eval.errors import EvalError, RecipeError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, packaged as tomli
    import tomli as tomllib

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

    from trajcheck.simulate.scenario import Scenario

__all__ = [
    "ComparisonResult",
    "DoseFault",
    "DoseResponse",
    "ExperimentResult",
    "Group",
    "PlannedRun",
    "Recipe",
    "RecipeError",
    "fit_or_reuse",
    "ingest_runs",
    "load_recipe",
    "parse_recipe",
    "plan_dose_runs",
    "plan_runs",
    "recipe_dir",
    "run_compare",
    "run_experiment",
    "score_into",
    "simulate_missing",
]

#: What the simulator writes (trajcheck.simulate.FORMATS): Parquet, ROS1 .bag, ROS2 mcap / db3.
FORMATS = ("parquet", "bag", "mcap", "db3")
ROLES = ("train", "test")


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


def _check(cond: bool, where: str, message: str) -> None:
    if not cond:
        raise RecipeError(f"{where}: {message}")


def _int(where: str, key: str, value: Any, *, low: int = 0) -> int:
    _check(
        isinstance(value, int) and not isinstance(value, bool) and value >= low,
        where,
        f"field '{key}' must be an integer >= {low}, got {value!r}",
    )
    return int(value)


def _parse_group(where: str, t: Any, default_format: str) -> Group:
    _check(isinstance(t, dict), where, "must be a table ([[groups]])")
    allowed = {"name", "scenario", "runs", "seed", "role", "recording", "format"}
    for key in t:
        _check(
            key in allowed, where, f"field '{key}' is unknown (known: {', '.join(sorted(allowed))})"
        )
    for key in ("name", "scenario", "runs", "seed"):
        _check(key in t, where, f"field '{key}' is required")
    name = t["name"]
    _check(
        isinstance(name, str) and name.isidentifier(),
        where,
        f"field 'name' must be a simple name (letters, digits, _), got {name!r}",
    )
    _check(
        isinstance(t["scenario"], str) and bool(t["scenario"]),
        where,
        "field 'scenario' must name a scenario file",
    )
    role = t.get("role", "test")
    _check(role in ROLES, where, f"field 'role' is {role!r}; expected one of {', '.join(ROLES)}")
    fmt = t.get("format", default_format)
    _check(
        fmt in FORMATS, where, f"field 'format' is {fmt!r}; expected one of {', '.join(FORMATS)}"
    )
    recording = t.get("recording", {})
    _check(isinstance(recording, dict), where, "field 'recording' must be a table")
    return Group(
        name=name,
        scenario=t["scenario"],
        runs=_int(where, "runs", t["runs"], low=1),
        seed=_int(where, "seed", t["seed"]),
        role=role,
        recording=dict(recording),
        format=fmt,
    )


def _parse_dose(where: str, t: Any) -> DoseResponse:
    _check(isinstance(t, dict), where, "must be a table")
    allowed = {"runs", "seed", "detect_share", "faults"}
    for key in t:
        _check(
            key in allowed, where, f"field '{key}' is unknown (known: {', '.join(sorted(allowed))})"
        )
    share = t.get("detect_share", 0.9)
    _check(
        isinstance(share, int | float) and 0 < share <= 1,
        where,
        f"field 'detect_share' must be in (0, 1], got {share!r}",
    )
    faults = []
    raw = t.get("faults", [])
    _check(isinstance(raw, list) and bool(raw), where, "field 'faults' needs at least one table")
    for i, f in enumerate(raw):
        w = f"{where}.faults[{i}]"
        _check(isinstance(f, dict), w, "must be a table")
        for key in f:
            _check(key in {"kind", "levels", "joint", "link"}, w, f"field '{key}' is unknown")
        levels = f.get("levels")
        _check(
            isinstance(levels, list)
            and bool(levels)
            and all(isinstance(x, int | float) and math.isfinite(x) for x in levels)
            and list(levels) == sorted(levels),
            w,
            "field 'levels' must be a non-empty list of numbers in increasing order",
        )
        _check(isinstance(f.get("kind"), str), w, "field 'kind' is required")
        faults.append(
            DoseFault(
                kind=f["kind"],
                levels=tuple(float(x) for x in levels),
                joint=f.get("joint"),
                link=f.get("link"),
            )
        )
    return DoseResponse(
        faults=tuple(faults),
        runs=_int(where, "runs", t.get("runs", 10), low=1),
        seed=_int(where, "seed", t.get("seed", 9000)),
        detect_share=float(share),
    )


def parse_recipe(text: str, source: str = "<string>") -> Recipe:
    """Parse and validate recipe TOML `text`; `source` names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise RecipeError(f"{source}: not valid TOML: {err}") from err
    allowed = {"name", "description", "format", "detector", "groups", "dose_response", "ingest"}
    for key in data:
        _check(
            key in allowed,
            source,
            f"field '{key}' is unknown (known: {', '.join(sorted(allowed))})",
        )
    name = data.get("name")
    _check(isinstance(name, str) and bool(name), source, "field 'name' must be a non-empty string")
    fmt = data.get("format", "parquet")
    _check(
        fmt in FORMATS, source, f"field 'format' is {fmt!r}; expected one of {', '.join(FORMATS)}"
    )
    raw = data.get("groups")
    _check(
        isinstance(raw, list) and bool(raw), source, "field 'groups' needs at least one [[groups]]"
    )
    groups = tuple(_parse_group(f"{source}: groups[{i}]", g, fmt) for i, g in enumerate(raw))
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
    detector = data.get("detector", {})
    _check(isinstance(detector, dict), source, "field 'detector' must be a table")
    dose = data.get("dose_response")
    ingest = data.get("ingest", {})
    _check(
        isinstance(ingest, dict) and set(ingest) <= {"com"},
        source,
        "field 'ingest' must be a table with at most the key 'com'",
    )
    com = ingest.get("com", True)
    _check(isinstance(com, bool), source, "field 'ingest.com' must be true or false")
    return Recipe(
        name=name,
        groups=groups,
        format=fmt,
        description=str(data.get("description", "")),
        detector=dict(detector),
        dose_response=None if dose is None else _parse_dose(f"{source}: dose_response", dose),
        source=source,
        com=com,
    )


def load_recipe(name_or_path: str | Path) -> Recipe:
    """Read a recipe: a path to a .toml file, or the name of one in `recipe_dir()`."""
    path, text = read_named_toml(name_or_path, recipe_dir(), "recipe", RecipeError)
    return parse_recipe(text, str(path))


# --- scenarios and the run plan ------------------------------------------------------------


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is a JSON string
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def scenario_toml(
    name: str, steps: int, faults: Sequence[Mapping[str, Any]], recording: Mapping[str, Any]
) -> str:
    """A scenario file's text, so that the simulator's own parser validates what we build."""
    lines = [f"name = {_toml_value(name)}", 'behavior = "walk"', f"steps = {steps}"]
    for f in faults:
        lines.append("[[faults]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in f.items() if v is not None]
    if recording:
        lines.append("[recording]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in recording.items()]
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
    """The normal walk with one fault of `fault.kind` at `level`."""
    from trajcheck.simulate.scenario import load_scenario, parse_scenario

    base = load_scenario("normal")
    table = {"kind": fault.kind, "joint": fault.joint, "link": fault.link, "value": level}
    name = f"{fault.kind}_{level:g}"
    return parse_scenario(scenario_toml(name, base.steps, [table], {}), f"dose-response {name}")


@dataclass(frozen=True)
class PlannedRun:
    """One run to simulate: its group, index in the group, seed, and the file it goes to."""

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


# --- the pipeline --------------------------------------------------------------------------


@dataclass
class ExperimentResult:
    """Where everything went, and the report's summary."""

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


@contextmanager
def _progress(console: Console | None, enabled: bool) -> Iterator[Progress | None]:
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


def simulate_missing(
    runs: Sequence[PlannedRun],
    *,
    progress: Progress | None = None,
    jobs: int = 1,
    simulate: Callable[[PlannedRun], None] | None = None,
    label: str = "simulate",
) -> int:
    """Simulate the planned runs whose files are not there yet; returns how many it made."""
    # Looked up at call time (not bound as a default), so a stand-in can replace it.
    simulate = simulate or _simulate_one
    todo = [r for r in runs if not _exists(r)]
    task = None
    if progress is not None:
        task = progress.add_task(label, total=len(runs), completed=len(runs) - len(todo))
        progress.update(task, completed=len(runs) - len(todo))  # stops the clock if all done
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
                if progress is not None and task is not None:
                    progress.advance(task)
    else:
        for r in todo:
            simulate(r)
            if progress is not None and task is not None:
                progress.advance(task)
    return len(todo)


def _ingest_progress(
    progress: Progress | None, label: str
) -> Callable[[int, int, Path], None] | None:
    if progress is None:
        return None
    task = progress.add_task(label, total=None)

    def update(done: int, total: int, path: Path) -> None:
        progress.update(task, completed=done, total=total)

    return update


def ingest_runs(
    runs: Sequence[PlannedRun],
    lake_path: Path,
    *,
    progress: Progress | None = None,
    label: str = "ingest",
    com: bool = True,
) -> dict[str, PlannedRun]:
    """Ingest the planned runs' files into the lake (idempotent); run_id -> planned run."""
    from trajcheck.ingest import Lake, ingest_paths

    report = ingest_paths(
        [r.path for r in runs], lake_path, progress=_ingest_progress(progress, label)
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


#: Modules whose code decides the fitted model: a change in any of them means a refit.
_MODEL_CODE = (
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


def _code_digest() -> str:
    """sha256 over the source of the modules that make the model (an upgrade refits)."""
    import importlib.util

    h = hashlib.sha256()
    for name in _MODEL_CODE:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin and Path(spec.origin).is_file():
            h.update(name.encode() + b"\0" + Path(spec.origin).read_bytes())
    return h.hexdigest()


def _inputs_hash(lake_runs: pd.DataFrame, params: Mapping[str, Any]) -> str:
    doc = {
        "sources": sorted(zip(lake_runs["run_id"], lake_runs["source_sha256"], strict=True)),
        "params": {k: params[k] for k in sorted(params)},
        "code": _code_digest(),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def run_ids_by_group(lake_runs: pd.DataFrame, runs: Sequence[PlannedRun]) -> dict[str, PlannedRun]:
    """run_id -> planned run, matched by the source file each lake run came from."""
    by_path = {str(r.path.resolve()): r for r in runs}
    out = {}
    for run_id, src in zip(lake_runs["run_id"], lake_runs["source_path"], strict=True):
        key = str(Path(src).resolve())
        if key in by_path:
            out[str(run_id)] = by_path[key]
    return out


def fit_or_reuse(
    train_lake: Path, model_path: Path, params: Mapping[str, Any], *, progress: Progress | None
) -> tuple[Any, bool]:
    """The detector of the training lake: loaded from `model_path` when it was fitted on the
    same sources with the same parameters (WORK/model.inputs.json), else fitted and saved."""
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.engines.local import fit_lake
    from trajcheck.ingest import Lake

    digest = _inputs_hash(Lake(train_lake).runs(), params)
    record = model_path.with_name(model_path.stem + ".inputs.json")
    if model_path.is_file() and record.is_file():
        try:
            same = json.loads(record.read_text()).get("hash") == digest
        except json.JSONDecodeError:
            same = False
        if same:
            from trajcheck.eval.errors import DetectorFileError, IncompatibleModelError

            try:
                return Detector.load(model_path), True
            except (DetectorFileError, IncompatibleModelError):
                pass  # written by another trajcheck: fit again
    task = progress.add_task("fit", total=None) if progress is not None else None
    detector = fit_lake(train_lake, out=model_path, **dict(params))
    record.write_text(json.dumps({"hash": digest, "train": detector.run_ids_}, indent=2))
    if progress is not None and task is not None:
        progress.update(task, total=1, completed=1)
    return detector, False


def score_into(
    detector: Any,
    lake_path: Path,
    scores_path: Path,
    *,
    progress: Progress | None,
    label: str = "score",
    model_path: Path | None = None,
) -> int:
    """Score the lake into SCORES with the detector's engine (runs already scored by this model
    are skipped); records lake and model in SCORES/meta.json for `trajcheck report`."""
    from trajcheck.eval.engines.local import score_lake

    task = progress.add_task(label, total=None) if progress is not None else None

    def update(run_id: str, done: int, total: int) -> None:
        if progress is not None and task is not None:
            progress.update(task, completed=done, total=total)

    report = score_lake(detector, lake_path, scores_path, progress=update)
    if progress is not None and task is not None:
        n = len(report.scored) + len(report.skipped)
        progress.update(task, completed=n, total=n)
    meta = {"lake": str(lake_path), "model": None if model_path is None else str(model_path)}
    (scores_path / "meta.json").write_text(json.dumps(meta, indent=2))
    return len(report.scored)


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
    is fitted on exactly the training runs and SCORES holds exactly the test runs.
    """
    from trajcheck.eval.report.render import (
        DetectorFigures,
        flagged_figures,
        nominal_rates,
        read_scores,
        summarize,
        truth_from_lake,
        write_report,
    )

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    planned = plan_runs(recipe, work)
    train_lake, test_lake = work / "lakes" / "train", work / "lakes" / "test"
    model_path, scores_path = work / "model.trajcheck", work / "scores"
    with _progress(console, show_progress) as progress:
        made = simulate_missing(planned, progress=progress, jobs=jobs, simulate=simulate)
        train = ingest_runs(
            [p for p in planned if p.role == "train"],
            train_lake,
            progress=progress,
            com=recipe.com,
            label="ingest train",
        )
        test = ingest_runs(
            [p for p in planned if p.role == "test"],
            test_lake,
            progress=progress,
            com=recipe.com,
            label="ingest test",
        )
        detector, reused = fit_or_reuse(train_lake, model_path, recipe.detector, progress=progress)
        scored = score_into(
            detector, test_lake, scores_path, progress=progress, model_path=model_path
        )
    groups = {r: p.group for r, p in test.items()}
    truth, _ = truth_from_lake(test_lake)
    scores = read_scores(scores_path)
    summary = summarize(scores, truth, groups, n_boot=n_boot, **nominal_rates(detector))
    summary["lake"], summary["model"] = str(test_lake), str(model_path)
    source = DetectorFigures(detector, test_lake, train_lake=train_lake)
    drawn = flagged_figures(summary, scores, truth, source) if figures else []
    report = write_report(summary, work / "report", drawn)
    return ExperimentResult(
        work=work,
        train_lake=train_lake,
        test_lake=test_lake,
        model=model_path,
        scores=scores_path,
        report=report.html,
        summary=summary,
        simulated=made,
        reused_model=reused,
        scored=scored,
        train_ids=sorted(train),
        test_ids=sorted(test),
        groups=groups,
    )


# --- trajcheck against the baselines -------------------------------------------------------


def _dose_group_name(kind: str, level: float) -> str:
    return f"dose_{kind}_{level:g}".replace(".", "p").replace("-", "m")


def plan_dose_runs(
    recipe: Recipe, work: Path
) -> tuple[list[PlannedRun], dict[str, tuple[str, float]]]:
    """The dose-response runs (WORK/runs/dose_*) and each group's (kind, level)."""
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


@dataclass
class ComparisonResult:
    """The comparison's summaries per method, the dose-response table, and the files."""

    summaries: dict[str, dict[str, Any]]
    dose: pd.DataFrame
    markdown: Path
    json: Path
    experiment: ExperimentResult


def run_compare(
    recipe: Recipe,
    work: str | Path,
    *,
    methods: Sequence[str] = ("stumpy-mp", "dtw-nn", "pyod-lof"),
    dose: bool = True,
    console: Console | None = None,
    show_progress: bool = True,
    jobs: int = 1,
    n_boot: int = 200,
    rate_hz: float = 25.0,
    simulate: Callable[[PlannedRun], None] | None = None,
) -> ComparisonResult:
    """The experiment, then the baselines on exactly its train / test runs (and, with `dose`,
    the dose-response runs, WORK/lakes/dose), all judged by the report's metrics and decided
    at the same false-alarm rate. Writes WORK/compare/comparison.md and .json, and each
    method's SCORES under WORK/compare/<method>/.
    """
    from trajcheck.eval.baselines.compare import (
        CALIBRATION_PARAMS,
        compare_scores,
        comparison_markdown,
        dose_response,
        dose_response_markdown,
        run_baseline,
        write_scores,
    )
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.report.render import Scores, read_scores, truth_from_lake
    from trajcheck.ingest import Lake

    work = Path(work)
    exp = run_experiment(
        recipe,
        work,
        console=console,
        show_progress=show_progress,
        jobs=jobs,
        n_boot=n_boot,
        figures=False,
        simulate=simulate,
    )
    detector = Detector.load(exp.model)
    dose_runs, level_of = plan_dose_runs(recipe, work) if dose else ([], {})
    dose_lake = work / "lakes" / "dose"
    dose_ids: dict[str, tuple[str, float]] = {}
    out_dir = work / "compare"
    train_lake, test_lake = Lake(exp.train_lake), Lake(exp.test_lake)
    with _progress(console, show_progress) as progress:
        results: dict[str, Scores] = {"trajcheck": read_scores(exp.scores)}
        verdicts: dict[str, pd.DataFrame] = {}
        if dose_runs:
            simulate_missing(
                dose_runs, progress=progress, jobs=jobs, simulate=simulate, label="simulate dose"
            )
            matched = ingest_runs(
                dose_runs, dose_lake, progress=progress, label="ingest dose", com=recipe.com
            )
            dose_ids = {r: level_of[p.group] for r, p in matched.items()}
            score_into(
                detector,
                dose_lake,
                out_dir / "trajcheck-dose",
                progress=progress,
                label="score dose",
                model_path=exp.model,
            )
            verdicts["trajcheck"] = read_scores(out_dir / "trajcheck-dose").runs
        task = progress.add_task("baselines", total=len(methods)) if progress else None
        calib = {k: v for k, v in detector.get_params().items() if k in CALIBRATION_PARAMS}
        for name in methods:
            key = _baseline_key(
                name, rate_hz, calib, train_lake, exp.test_ids, sorted(dose_ids), detector.channels_
            )
            cached = _cached_baseline(out_dir / name, key, bool(dose_ids))
            if cached is None:
                base, samples, runs = run_baseline(
                    name,
                    train_lake,
                    exp.train_ids,
                    test_lake,
                    exp.test_ids,
                    detector.channels_,
                    detector_params=detector.get_params(),
                    rate_hz=rate_hz,
                )
                dose_runs_frame = (
                    _score_more(base, Lake(dose_lake), sorted(dose_ids), detector.channels_)
                    if dose_ids
                    else pd.DataFrame()
                )
                write_scores(
                    out_dir / name, samples, runs, lake=str(exp.test_lake), method=name, inputs=key
                )
                if dose_ids:
                    dose_runs_frame.to_parquet(out_dir / name / "dose_runs.parquet", index=False)
            else:
                dose_runs_frame = cached
            results[name] = read_scores(out_dir / name)
            if dose_ids:
                verdicts[name] = dose_runs_frame
            if progress is not None and task is not None:
                progress.advance(task)
    truth, _ = truth_from_lake(test_lake)
    summaries = compare_scores(results, truth, exp.groups, n_boot=n_boot)
    levels: dict[str, dict[str, float]] = {}
    for run_id, (kind, level) in dose_ids.items():
        levels.setdefault(kind, {})[run_id] = level
    share = recipe.dose_response.detect_share if recipe.dose_response else 0.9
    table = dose_response(verdicts, levels, detect_share=share) if dose_ids else pd.DataFrame()
    text = [
        f"# trajcheck compare: {recipe.name}",
        "",
        f"{len(exp.train_ids)} training runs, {len(exp.test_ids)} test runs. Every method's run "
        "threshold is set by leave-one-run-out on the same training runs at a "
        f"{detector.false_alarm_rate:.0%} false-alarm rate; baselines see the runs resampled "
        f"to {rate_hz:g} Hz, their scores read back at the raw timestamps. Values with 95 % "
        "bootstrap intervals over runs.",
        "",
        comparison_markdown(summaries),
    ]
    if dose_ids:
        text += ["## Dose-response", "", dose_response_markdown(table, share)]
    out_dir.mkdir(parents=True, exist_ok=True)
    md = out_dir / "comparison.md"
    md.write_text("\n".join(text) + "\n", encoding="utf-8")
    js = out_dir / "comparison.json"
    doc = {"summaries": summaries, "dose_response": table.to_dict("records")}
    js.write_text(json.dumps(doc, indent=2, default=_json_default), encoding="utf-8")
    return ComparisonResult(summaries, table, md, js, exp)


def _baseline_key(
    method: str,
    rate_hz: float,
    calib: Mapping[str, Any],
    train_lake: Any,
    test_ids: Sequence[str],
    dose_ids: Sequence[str],
    channels: Sequence[str],
) -> str:
    """What a baseline's results depend on: a rerun with the same key reuses them."""
    import importlib.util

    code = hashlib.sha256()
    for mod in ("methods", "calibrated", "resample"):
        spec = importlib.util.find_spec(f"trajcheck.eval.baselines.{mod}")
        if spec is not None and spec.origin:
            code.update(Path(spec.origin).read_bytes())
    runs = train_lake.runs()
    doc = {
        "method": method,
        "rate_hz": rate_hz,
        "calibration": {k: calib[k] for k in sorted(calib)},
        "train": sorted(runs["source_sha256"]),
        "test": sorted(test_ids),
        "dose": sorted(dose_ids),
        "channels": list(channels),
        "code": code.hexdigest(),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _cached_baseline(path: Path, key: str, dose: bool) -> pd.DataFrame | None:
    """The dose verdicts of a baseline already run with these inputs (empty frame without
    dose runs), or None when it must run again."""
    try:
        meta = json.loads((path / "meta.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if meta.get("inputs") != key or not (path / "runs.parquet").is_file():
        return None
    if not dose:
        return pd.DataFrame()
    dose_file = path / "dose_runs.parquet"
    return pd.read_parquet(dose_file) if dose_file.is_file() else None


def _score_more(
    base: Any, lake: Any, run_ids: Sequence[str], channels: Sequence[str]
) -> pd.DataFrame:
    from trajcheck.eval.baselines.calibrated import run_arrays

    _, runs = base.score(run_arrays(lake.iter_runs(list(run_ids), columns=channels), channels))
    return runs


def _json_default(x: object) -> object:
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    return str(x)
