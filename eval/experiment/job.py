"""The nightly job (`trajcheck run JOB.toml`): ingest the new files, fit the model when its
training selection changed, score the runs not yet scored, write the report, decide the exit.

A job file is TOML (read through `trajcheck.core.toml`; unknown keys are refused, naming the
file and the table). Relative paths in it are relative to the job's work folder (`work`: the
folder `trajcheck run` is started in, or `--work DIR`); `datasets/jobs/nightly.toml` is a
sample:

    lake = "lake"                       the lake (created on the first night)
    fail_on = ["anomalous"]             verdicts that fail the job (exit 3); [] never fails
    state = "lake.ingested.json"        optional: what was ingested (default: beside the lake)
    [ingest]  sources = [globs, files, folders], com = true, robot = "atlas_like"
    [model]   path, where = {column = value} (the training selection; absent: the file is
              used as it is), lake (default: the job's), false_alarm_rate, sample_alpha,
              window_s, device
    [score]   out (the SCORES folder), where, force
    [report]  out, figures, bootstrap, seed (no [report] table: no report)

Every stage does only the new work: ingest skips files whose size and modification time are
those recorded in `state` (and the lake skips content it already has), the model is refitted
only when the runs its selection matches, its parameters or the detector's code changed
(recorded in MODEL.inputs.json, as `experiment.pipeline` does for the demo), and the engines
skip runs already scored by the same model. `run_job` returns a `JobResult`: one summary line
per stage, a JSON-ready dict, and the exit status (0, 1 when a source failed to ingest, 3 when a
scored run has a verdict in `fail_on`).
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trajcheck.core.files import write_text_atomic
from trajcheck.core.jsonio import to_json
from trajcheck.core.toml import check_keys, parse_toml, read_named_toml
from trajcheck.core.version import tool_version
from trajcheck.eval.detect.labels import ANOMALOUS, UNKNOWN
from trajcheck.eval.errors import JobError
from trajcheck.eval.experiment.pipeline import ProgressStep, inputs_hash

if TYPE_CHECKING:
    import pandas as pd
    from rich.progress import Progress

    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.engines.scores import ScoreReport
    from trajcheck.ingest import IngestReport
    from trajcheck.ingest.sources import Source

__all__ = [
    "EXIT_FAILED",
    "EXIT_FLAGGED",
    "FAIL_ON_VERDICTS",
    "JOB_SCHEMA",
    "MODEL_PARAMS",
    "IngestSpec",
    "Job",
    "JobResult",
    "ModelSpec",
    "ReportSpec",
    "ScoreSpec",
    "StageResult",
    "failing_runs",
    "fit_if_changed",
    "ingest_new",
    "job_dir",
    "load_job",
    "parse_job",
    "record_scores",
    "run_job",
    "score_line",
    "scores_meta",
    "selected_runs",
    "shown",
]

JOB_SCHEMA = "trajcheck.job/1"
"""`schema` of the job's JSON summary (`JobResult.as_dict`)."""

#: Exit status of a job whose policy failed (a run with a verdict in `fail_on`).
EXIT_FLAGGED = 3
#: Exit status of a job in which a source failed to ingest (the other stages still ran).
EXIT_FAILED = 1

#: Verdicts `fail_on` may name.
FAIL_ON_VERDICTS = (ANOMALOUS, UNKNOWN)

#: Detector parameters a job's [model] table may set (those of `trajcheck fit`).
MODEL_PARAMS = ("false_alarm_rate", "sample_alpha", "window_s")

_TOP_KEYS = ("lake", "fail_on", "state", "ingest", "model", "score", "report")
_INGEST_KEYS = ("sources", "com", "robot")
_MODEL_KEYS = ("path", "where", "lake", "device", *MODEL_PARAMS)
_SCORE_KEYS = ("out", "where", "force", "jobs")
_REPORT_KEYS = ("out", "figures", "bootstrap", "seed")


def job_dir() -> Path:
    """datasets/jobs: the sample job files (`trajcheck run nightly` finds `nightly.toml`)."""
    from trajcheck.core.datasets import datasets_dir

    return datasets_dir("jobs")


# --- the job file -------------------------------------------------------------------------------


@dataclass(frozen=True)
class IngestSpec:
    """[ingest]: sources (paths, folders, globs; relative ones against the work folder), com
    (derive the centre-of-mass channels), robot (a profile name; None: detected)."""

    sources: tuple[str, ...] = ()
    com: bool = True
    robot: str | None = None


@dataclass(frozen=True)
class ModelSpec:
    """[model]: the model file, the training selection `where` (None: use the file as it is,
    never fit), the training lake (None: the job's), detector parameters, torch device."""

    path: Path
    where: dict[str, str] | None = None
    lake: Path | None = None
    params: dict[str, float] = field(default_factory=dict)
    device: str | None = None


@dataclass(frozen=True)
class ScoreSpec:
    """[score]: the SCORES folder, the runs to score (`where`; {} = all), force (rescore runs
    already scored), jobs (runs scored at once in threads; None = the CPUs this process may
    use, 1 on a GPU). The model's device scores too."""

    out: Path
    where: dict[str, str] = field(default_factory=dict)
    force: bool = False
    jobs: int | None = None


@dataclass(frozen=True)
class ReportSpec:
    """[report]: the report folder, figures, bootstrap replicates and their seed."""

    out: Path
    figures: bool = True
    bootstrap: int = 200
    seed: int = 0


@dataclass(frozen=True)
class Job:
    """A parsed job file: where it came from, the work folder, and each stage's table."""

    path: Path
    work: Path
    lake: Path
    state: Path
    ingest: IngestSpec
    model: ModelSpec
    score: ScoreSpec
    report: ReportSpec | None
    fail_on: tuple[str, ...] = (ANOMALOUS,)


def load_job(name_or_path: str | Path, *, work: str | Path | None = None) -> Job:
    """Read a job file given as a path, or by the name of one in datasets/jobs (`job_dir`).

    work: the folder relative paths resolve against (default: the current folder). Raises
    JobError naming the file (and the table) for anything wrong.
    """
    path, text = read_named_toml(name_or_path, job_dir(), "job", JobError)
    return parse_job(text, str(path), work=Path.cwd() if work is None else Path(work))


def parse_job(text: str, source: str, *, work: Path) -> Job:
    """Parse job TOML `text` (`source` names it in errors); relative paths against `work`."""
    doc = parse_toml(text, source, JobError)
    check_keys(doc, _TOP_KEYS, source, JobError)
    for name in ("ingest", "model", "score", "report"):
        if name in doc and not isinstance(doc[name], dict):
            raise JobError(f"{source}: [{name}] must be a table")
    for name in ("model", "score"):
        if name not in doc:
            raise JobError(f"{source}: the [{name}] table is missing")
    lake = _path(doc, "lake", source, work, required=True)
    state = _path(doc, "state", source, work) or lake.with_name(lake.name + ".ingested.json")
    return Job(
        path=Path(source),
        work=work,
        lake=lake,
        state=state,
        ingest=_ingest_spec(doc.get("ingest", {}), source),
        model=_model_spec(doc["model"], f"{source} [model]", work),
        score=_score_spec(doc["score"], f"{source} [score]", work),
        report=_report_spec(doc["report"], f"{source} [report]", work) if "report" in doc else None,
        fail_on=_fail_on(doc.get("fail_on", [ANOMALOUS]), source),
    )


def _ingest_spec(table: Mapping[str, Any], source: str) -> IngestSpec:
    where = f"{source} [ingest]"
    check_keys(table, _INGEST_KEYS, where, JobError)
    sources = table.get("sources", [])
    if not isinstance(sources, list) or not all(isinstance(s, str) and s for s in sources):
        raise JobError(f"{where}: sources must be a list of paths or glob patterns")
    robot = table.get("robot")
    if robot is not None and not isinstance(robot, str):
        raise JobError(f"{where}: robot must be a profile name (a string)")
    return IngestSpec(tuple(sources), _bool(table, "com", True, where), robot)


def _model_spec(table: Mapping[str, Any], where: str, work: Path) -> ModelSpec:
    check_keys(table, _MODEL_KEYS, where, JobError)
    params = {}
    for key in MODEL_PARAMS:
        if key in table:
            value = table[key]
            if isinstance(value, bool) or not isinstance(value, int | float) or value <= 0:
                raise JobError(f"{where}: {key} must be a positive number, got {value!r}")
            params[key] = float(value)
    return ModelSpec(
        path=_path(table, "path", where, work, required=True),
        where=_selection(table, where) if "where" in table else None,
        lake=_path(table, "lake", where, work),
        params=params,
        device=_device(table, where),
    )


def _score_spec(table: Mapping[str, Any], where: str, work: Path) -> ScoreSpec:
    check_keys(table, _SCORE_KEYS, where, JobError)
    return ScoreSpec(
        out=_path(table, "out", where, work, required=True),
        where=_selection(table, where),
        force=_bool(table, "force", False, where),
        jobs=_jobs(table, where),
    )


def _jobs(table: Mapping[str, Any], where: str) -> int | None:
    """[score] jobs: a whole number >= 1, or absent (None: the CPUs this process may use)."""
    value = table.get("jobs")
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise JobError(f"{where}: jobs must be a whole number >= 1, got {value!r}")
    return value


def _report_spec(table: Mapping[str, Any], where: str, work: Path) -> ReportSpec:
    check_keys(table, _REPORT_KEYS, where, JobError)
    ints = {}
    for key, default in (("bootstrap", 200), ("seed", 0)):
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise JobError(f"{where}: {key} must be a whole number >= 0, got {value!r}")
        ints[key] = value
    return ReportSpec(
        out=_path(table, "out", where, work, required=True),
        figures=_bool(table, "figures", True, where),
        **ints,
    )


def _path(
    table: Mapping[str, Any], key: str, where: str, work: Path, *, required: bool = False
) -> Path | None:
    """`table[key]` as a path (relative ones against `work`, `~` expanded), None if absent."""
    value = table.get(key)
    if value is None:
        if required:
            raise JobError(f"{where}: {key} is missing (a path)")
        return None
    if not isinstance(value, str) or not value:
        raise JobError(f"{where}: {key} must be a path (a string), got {value!r}")
    path = Path(value).expanduser()
    return path if path.is_absolute() else work / path


def _selection(table: Mapping[str, Any], where: str) -> dict[str, str]:
    """`where = {column = value, ...}` as {column: value as text}; values are strings or whole
    numbers (a seed), compared with the runs table's values as text."""
    sel = table.get("where", {})
    if not isinstance(sel, dict):
        raise JobError(f"{where}: where must be a table of column = value")
    out = {}
    for key, value in sel.items():
        if isinstance(value, bool) or not isinstance(value, str | int):
            raise JobError(f"{where}: where.{key} must be a string or a whole number")
        out[str(key)] = str(value)
    return out


def _bool(table: Mapping[str, Any], key: str, default: bool, where: str) -> bool:
    value = table.get(key, default)
    if not isinstance(value, bool):
        raise JobError(f"{where}: {key} must be true or false, got {value!r}")
    return value


def _device(table: Mapping[str, Any], where: str) -> str | None:
    value = table.get("device")
    if value is not None and not isinstance(value, str):
        raise JobError(f"{where}: device must be a torch device name such as 'cpu' or 'cuda'")
    return value


def _fail_on(value: Any, source: str) -> tuple[str, ...]:
    if not isinstance(value, list) or any(v not in FAIL_ON_VERDICTS for v in value):
        raise JobError(
            f"{source}: fail_on must be a list of verdicts among {', '.join(FAIL_ON_VERDICTS)} "
            f'(e.g. ["anomalous"]), got {value!r}'
        )
    return tuple(dict.fromkeys(value))


# --- one stage's outcome ---------------------------------------------------------------------


@dataclass
class StageResult:
    """What one stage did: its name, its one summary line, and its JSON-ready details."""

    name: str
    line: str
    data: dict[str, Any]


@dataclass
class JobResult:
    """What `run_job` did: the stages in order, the runs failing the policy, the sources that
    failed to ingest (one line each), and the exit status."""

    job: Job
    stages: list[StageResult]
    failing: list[dict[str, Any]]
    errors: list[str]
    exit_status: int

    def as_dict(self) -> dict[str, Any]:
        """The machine-readable summary (`trajcheck run --json`), schema JOB_SCHEMA."""
        return {
            "schema": JOB_SCHEMA,
            "job": str(self.job.path),
            "work": str(self.job.work),
            "trajcheck": tool_version(),
            "stages": {s.name: s.data for s in self.stages},
            "fail_on": list(self.job.fail_on),
            "failing": self.failing,
            "errors": self.errors,
            "exit_status": self.exit_status,
        }


OnStage = Callable[[StageResult], None]


# --- ingest: only the new files --------------------------------------------------------------


def ingest_new(job: Job, *, progress: Progress | None = None) -> tuple[StageResult, list[str]]:
    """Ingest the job's sources that are new or changed since the last night into the lake.

    A source whose files have the size and modification time recorded in `job.state`, and
    whose runs are still in the lake, is not read again; the rest go to `ingest_paths`
    (which skips content the lake already has). Returns the stage's result and one error line
    per source that failed (a glob that matches nothing is not a failure).
    """
    from trajcheck.ingest import Lake, ingest_paths
    from trajcheck.ingest.sources import discover

    found = discover([_against(job.work, p) for p in job.ingest.sources])
    sources = found.sources
    state = _read_state(job.state)
    in_lake = set(Lake(job.lake).run_ids()) if job.lake.is_dir() else set()
    todo = [s for s in sources if not _unchanged(s, state, in_lake)]
    empty = [str(path) for path, err in found.problems if _empty_glob(path, err)]
    errors = [str(err) for path, err in found.problems if not _empty_glob(path, err)]
    bar = ProgressStep(progress, "ingest")
    report = ingest_paths(
        [s.path for s in todo],
        job.lake,
        robot=job.ingest.robot,
        com=job.ingest.com,
        progress=None if progress is None else (lambda done, total, _p: bar.update(done, total)),
    )
    _remember(job.state, state, todo, report)
    errors += [r.error or f"{r.path}: failed" for r in report.failed]
    data = {
        "lake": str(job.lake),
        "sources": len(sources),
        "unchanged": len(sources) - len(todo),
        "added": [rid for r in report.added for rid in r.run_ids],
        "skipped": len(report.skipped),
        "failed": len(errors),
        "empty_patterns": empty,
    }
    line = (
        f"ingest  {len(data['added'])} run(s) added from {len(todo)} new or changed source(s); "
        f"{data['unchanged']} unchanged, {data['skipped']} already in the lake, "
        f"{len(errors)} failed; lake {shown(job.lake, job.work)}"
    )
    return StageResult("ingest", line, data), errors


def _against(work: Path, pattern: str) -> str:
    """A source pattern from the job file, `~` expanded, relative ones under `work`."""
    path = Path(pattern).expanduser()
    return str(path if path.is_absolute() else work / path)


def shown(path: Path, work: Path | None) -> str:
    """`path` as a stage's line shows it: relative to the work folder when it is inside it."""
    if work is not None and path.is_relative_to(work):
        return str(path.relative_to(work)) or "."
    return str(path)


def _empty_glob(path: Path, err: Exception) -> bool:
    """Whether a discovery problem is only a glob pattern that matches no file tonight."""
    import glob

    from trajcheck.ingest.errors import MissingSourceError

    return isinstance(err, MissingSourceError) and glob.has_magic(str(path))


def _signature(source: Source) -> list[list[Any]]:
    """(file, size in bytes, modification time in ns) of each file a source's bytes come from."""
    out = []
    for f in source.content:
        st = f.stat()
        out.append([str(f.absolute()), st.st_size, st.st_mtime_ns])
    return out


def _read_state(path: Path) -> dict[str, Any]:
    """The job's ingest record: source path -> {"files": signature, "run_ids": [...]}."""
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return {}  # an unreadable record only costs a re-read of every source
    return dict(doc.get("sources", {})) if isinstance(doc, dict) else {}


def _unchanged(source: Source, state: Mapping[str, Any], in_lake: set[str]) -> bool:
    entry = state.get(str(source.path.absolute()))
    if not isinstance(entry, dict):
        return False
    try:
        same = entry.get("files") == _signature(source)
    except OSError:
        return False
    return same and bool(entry.get("run_ids")) and set(entry["run_ids"]) <= in_lake


def _remember(
    path: Path, state: dict[str, Any], todo: Sequence[Source], report: IngestReport
) -> None:
    """Record the sources of `todo` that are now in the lake (added or already there)."""
    by_path = {str(s.path.absolute()): s for s in todo}
    for r in [*report.added, *report.skipped]:
        source = by_path.get(str(Path(r.path).absolute()))
        if source is not None and r.run_ids:
            state[str(source.path.absolute())] = {
                "files": _signature(source),
                "run_ids": list(r.run_ids),
            }
    if todo or not path.exists():
        doc = {"schema": "trajcheck.ingested/1", "sources": dict(sorted(state.items()))}
        write_text_atomic(path, to_json(doc, indent=1))


# --- model: fit when the training selection changed -------------------------------------------


def _record_path(model: Path) -> Path:
    """MODEL.inputs.json beside MODEL: what it was fitted on (`experiment.pipeline` names it so)."""
    return model.with_name(model.stem + ".inputs.json")


def fit_if_changed(
    spec: ModelSpec, lake: Path, *, progress: Progress | None = None, work: Path | None = None
) -> tuple[Detector, StageResult]:
    """The job's detector: loaded as it is (no `where`), reused when MODEL.inputs.json says it
    was fitted on the runs `where` selects now with these parameters and this code, else
    fitted (`engines.local.fit_lake`), saved and recorded. lake: the job's lake; work: paths
    under it are shown relative to it in the stage's line."""
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.errors import DetectorFileError, IncompatibleModelError

    if spec.where is None:
        if not spec.path.is_file():
            raise JobError(
                f"{spec.path}: no such model file; give [model] where = {{...}} (the training "
                "selection) to fit one"
            )
        det = Detector.load(spec.path, device=spec.device)
        return det, _model_result(det, spec, "given", fitted=False, work=work)
    from trajcheck.eval.engines.scores import as_lake, select_runs

    train = as_lake(spec.lake or lake)
    runs = select_runs(train, spec.where)
    digest = inputs_hash(runs, {**spec.params, "where": spec.where})
    reason = _refit_reason(spec.path, _read_record(_record_path(spec.path)), digest, runs)
    if reason is None:
        try:
            det = Detector.load(spec.path, device=spec.device)
        except (DetectorFileError, IncompatibleModelError) as err:
            reason = f"the model file cannot be used ({err})"  # another trajcheck wrote it
        else:
            return det, _model_result(det, spec, "unchanged", fitted=False, work=work)
    det = _fit(spec, train.path, digest, progress)
    return det, _model_result(det, spec, reason, fitted=True, work=work)


def _read_record(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return {}
    return doc if isinstance(doc, dict) else {}


def _refit_reason(
    model: Path, record: Mapping[str, Any], digest: str, runs: pd.DataFrame
) -> str | None:
    """Why the model must be fitted (None: it need not be). record: MODEL.inputs.json's
    content ({} when there is none); runs: the training runs the selection matches now."""
    if not model.is_file():
        return "no model file yet"
    if record.get("hash") == digest:
        return None
    if not record:
        return "no record of what it was fitted on"
    before, now = set(record.get("train") or []), set(runs["run_id"])
    added, removed = len(now - before), len(before - now)
    if added or removed:
        return f"the training selection changed (+{added} run(s), -{removed})"
    return "the detector's parameters or code changed"


def _fit(spec: ModelSpec, lake: Path, digest: str, progress: Progress | None) -> Detector:
    """Fit on the runs `spec.where` selects in `lake`, save the model, then record what it was
    fitted on (digest: `inputs_hash` of those runs and the parameters) in MODEL.inputs.json."""
    from trajcheck.eval.engines.local import fit_lake

    bar = ProgressStep(progress, "fit")
    det = fit_lake(lake, where=spec.where, out=spec.path, device=spec.device, **spec.params)
    record = {
        "hash": digest,
        "train": list(det.run_ids_),
        "lake": str(lake),
        "where": spec.where,
        "params": spec.params,
        "model_hash": det.hash_,
        "trajcheck": tool_version(),
        "fitted_at": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    }
    write_text_atomic(_record_path(spec.path), to_json(record, indent=2))
    bar.update(1, 1)
    return det


def _model_result(
    det: Detector, spec: ModelSpec, reason: str, *, fitted: bool, work: Path | None
) -> StageResult:
    where = dict(sorted((det.fitted_on_.get("where") or {}).items()))
    sel = " ".join(f"{k}={v}" for k, v in where.items()) or "all runs"
    verb = f"fitted ({reason})" if fitted else ("given" if reason == "given" else "reused")
    line = f"model   {verb}: {shown(spec.path, work)}, on {det.n_runs_} runs ({sel})"
    data = {
        "path": str(spec.path),
        "fitted": fitted,
        "reason": reason,
        "n_runs": det.n_runs_,
        "where": where,
        "hash": det.hash_,
    }
    return StageResult("model", line, data)


# --- score: the runs not scored yet, and the record `trajcheck report` reads --------------------


def scores_meta(
    det: Detector, lake: str | Path, model: str | Path, where: Mapping[str, str] | None
) -> dict[str, Any]:
    """SCORES/meta.json's fields: lake and model (absolute paths), the selection, the model's
    hash and rates, and the versions (trajcheck, detector file format, lake schema)."""
    from trajcheck.eval.detect.model_file import FORMAT_VERSION
    from trajcheck.ingest import LAKE_SCHEMA_VERSION

    return {
        "lake": str(Path(lake).absolute()),
        "model": str(Path(model).absolute()),
        "where": dict(where or {}),
        "model_hash": det.hash_,
        "false_alarm_rate": float(det.false_alarm_rate),
        "sample_alpha": float(det.sample_alpha),
        "versions": {
            "trajcheck": tool_version(),
            "detector_format": FORMAT_VERSION,
            "lake_schema": LAKE_SCHEMA_VERSION,
        },
    }


def record_scores(
    out: str | Path,
    det: Detector,
    lake: str | Path,
    model: str | Path,
    where: Mapping[str, str] | None,
) -> Path:
    """Write SCORES/meta.json (`scores_meta`), so `trajcheck report SCORES` needs nothing else."""
    from trajcheck.eval.engines.scores import write_meta

    return write_meta(out, scores_meta(det, lake, model, where))


def score_line(report: ScoreReport, out: Path | str) -> str:
    """One line: runs scored and skipped, their verdict counts (alphabetical), the folder.

    The counts are over the runs this call scored or skipped.
    """
    counts = selected_runs(report)["verdict"].value_counts().to_dict()
    summary = ", ".join(f"{counts[k]} {k}" for k in sorted(counts))
    return (
        f"scored {len(report.scored)} runs, skipped {len(report.skipped)} already scored; "
        f"{summary or 'no runs'}; wrote {out}"
    )


def selected_runs(report: ScoreReport) -> pd.DataFrame:
    """The rows of `report.runs` of the runs the scoring call selected (scored or skipped)."""
    return report.runs[report.runs["run_id"].isin(report.scored + report.skipped)]


def failing_runs(
    rows: Iterable[Mapping[str, Any]], verdicts: Iterable[str], names: Mapping[str, str]
) -> list[dict[str, Any]]:
    """The rows whose verdict is one of `verdicts`, as {run_id, name, verdict, statistic,
    threshold}, sorted by name. names: run_id -> the run's source file (`report.run_names`)."""
    bad = set(verdicts)
    out = [
        {
            "run_id": str(r["run_id"]),
            "name": names.get(str(r["run_id"]), str(r["run_id"])),
            "verdict": str(r["verdict"]),
            "statistic": _finite(r.get("statistic")),
            "threshold": _finite(r.get("threshold")),
        }
        for r in rows
        if str(r["verdict"]) in bad
    ]
    return sorted(out, key=lambda r: (r["name"], r["run_id"]))


def _finite(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if v == v and abs(v) != float("inf") else None


def _score(job: Job, det: Detector, progress: Progress | None) -> tuple[StageResult, ScoreReport]:
    from trajcheck.eval.engines.local import score_lake

    spec = job.score
    bar = ProgressStep(progress, "score")
    report = score_lake(
        det,
        job.lake,
        spec.out,
        where=spec.where,
        force=spec.force,
        jobs=spec.jobs,
        progress=lambda _run, done, total: bar.update(done, total),
    )
    record_scores(spec.out, det, job.lake, job.model.path, spec.where)
    counts = selected_runs(report)["verdict"].value_counts().to_dict()
    data = {
        "out": str(spec.out),
        "scored": list(report.scored),
        "skipped": len(report.skipped),
        "verdicts": {k: int(counts[k]) for k in sorted(counts)},
    }
    line = f"score   {score_line(report, shown(spec.out, job.work))}"
    return StageResult("score", line, data), report


# --- report ------------------------------------------------------------------------------------


def _report(job: Job, spec: ReportSpec) -> StageResult:
    from trajcheck.eval.report.render import report_from_paths

    done = report_from_paths(
        job.score.out, spec.out, figures=spec.figures, n_boot=spec.bootstrap, seed=spec.seed
    )
    s = done.summary
    n_unknown = sum(r["verdict"] == UNKNOWN for r in s["runs"])
    line = (
        f"report  {s['n_anomalous']} of {s['n_runs']} runs anomalous, {n_unknown} unknown; "
        f"wrote {shown(done.html, job.work)}"
    )
    data = {
        "html": str(done.html),
        "markdown": str(done.markdown),
        "n_runs": s["n_runs"],
        "n_anomalous": s["n_anomalous"],
        "n_unknown": n_unknown,
    }
    return StageResult("report", line, data)


# --- the whole job -----------------------------------------------------------------------------


def run_job(
    job: Job, *, progress: Progress | None = None, on_stage: OnStage | None = None
) -> JobResult:
    """Run the job's stages in order: ingest, model, score, report (when it has [report]).

    on_stage: called with each stage's result as soon as it is done (the CLI prints its line).
    A failing source does not stop the job (its line is in `errors`, the exit status is 1); any
    other error (no runs to fit on, a model that does not fit the lake) is raised.
    """
    from trajcheck.eval.report.render import run_names

    stages: list[StageResult] = []

    def done(stage: StageResult) -> None:
        stages.append(stage)
        if on_stage is not None:
            on_stage(stage)

    ingest, errors = ingest_new(job, progress=progress)
    done(ingest)
    det, model = fit_if_changed(job.model, job.lake, progress=progress, work=job.work)
    done(model)
    score, report = _score(job, det, progress)
    done(score)
    if job.report is not None:
        done(_report(job, job.report))
    names = run_names(job.lake)
    failing = failing_runs(selected_runs(report).to_dict("records"), job.fail_on, names)
    status = EXIT_FAILED if errors else (EXIT_FLAGGED if failing else 0)
    return JobResult(job, stages, failing, errors, status)
