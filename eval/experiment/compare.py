"""trajcheck against the baselines on exactly the experiment's runs (`trajcheck compare`).

The experiment runs first (`pipeline.run_experiment`); then each baseline is fitted on its
training runs and scores its test runs (and, with the dose-response study, the dose runs), all
judged by the report's metrics and decided at the same false-alarm rate. The work folder gains

    WORK/runs/dose/..., WORK/lakes/dose     the dose-response runs and their lake
    WORK/compare/trajcheck-dose/            trajcheck's SCORES of the dose runs
    WORK/compare/<method>/                  each baseline's SCORES (+ dose_runs.parquet),
                                            reused while its inputs are unchanged
    WORK/compare/comparison.md, .json       the comparison
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from trajcheck.core.files import write_text_atomic
from trajcheck.core.jsonio import to_json
from trajcheck.eval.engines.scores import META_FILE, RUNS_FILE
from trajcheck.eval.experiment.pipeline import (
    ExperimentResult,
    ProgressStep,
    ingest_runs,
    json_digest,
    module_sources,
    progress_bars,
    run_experiment,
    score_into,
    simulate_missing,
)
from trajcheck.eval.experiment.plan import PlannedRun, plan_dose_runs
from trajcheck.eval.experiment.recipe import Recipe

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.report import Scores
    from trajcheck.ingest import Lake

__all__ = ["BASELINE_CODE", "DOSE_RUNS_FILE", "ComparisonResult", "run_compare"]

#: Modules whose code decides a baseline's results: a change in any of them means a rerun.
BASELINE_CODE = tuple(
    f"trajcheck.eval.baselines.{m}" for m in ("methods", "calibrated", "resample")
)

#: A baseline's runs frame of the dose runs, beside its SCORES files in WORK/compare/<method>/.
DOSE_RUNS_FILE = "dose_runs.parquet"

#: A dose-response run's (fault kind, level), by run_id.
DoseLevels = dict[str, tuple[str, float]]


@dataclass
class ComparisonResult:
    """The comparison's summaries per method, the dose-response table, and the files.

    summaries: method -> the report's summary of its test runs; dose: one row per (method,
    fault kind, level) (`baselines.compare.dose_response`; empty without dose runs).
    """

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

    rate_hz: the rate the baselines see the runs resampled to; n_boot: bootstrap replicates.
    """
    from trajcheck.eval.baselines.compare import compare_scores
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.report import read_scores, truth_from_lake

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
    out_dir = work / "compare"
    with progress_bars(console, show_progress) as progress:
        dose_ids, verdicts = (
            _score_dose(recipe, exp, detector, progress=progress, jobs=jobs, simulate=simulate)
            if dose
            else ({}, {})
        )
        results: dict[str, Scores] = {"trajcheck": read_scores(exp.scores)}
        bar = ProgressStep(progress, "baselines", total=len(methods))
        for name in methods:
            results[name], dose_verdicts = _baseline(
                name, exp, detector, sorted(dose_ids), out_dir / name, rate_hz
            )
            if dose_ids:
                verdicts[name] = dose_verdicts
            bar.advance()
    truth, _ = truth_from_lake(exp.test_lake)
    summaries = compare_scores(results, truth, exp.groups, n_boot=n_boot)
    share = recipe.dose_response.detect_share if recipe.dose_response else 0.9
    table = _dose_table(verdicts, dose_ids, share)
    text = _comparison_text(
        recipe, exp, detector, rate_hz, summaries, table if dose_ids else None, share
    )
    md, js = _write_comparison(out_dir, text, summaries, table)
    return ComparisonResult(summaries, table, md, js, exp)


# --- the steps ----------------------------------------------------------------------------------


def _score_dose(
    recipe: Recipe,
    exp: ExperimentResult,
    detector: Detector,
    *,
    progress: Progress | None,
    jobs: int,
    simulate: Callable[[PlannedRun], None] | None,
) -> tuple[DoseLevels, dict[str, pd.DataFrame]]:
    """Simulate, ingest (WORK/lakes/dose) and score with trajcheck (WORK/compare/
    trajcheck-dose) the recipe's dose-response runs: (run_id -> (kind, level), {"trajcheck":
    its runs frame}); ({}, {}) when the recipe has none."""
    from trajcheck.eval.report import read_scores

    dose_runs, level_of = plan_dose_runs(recipe, exp.work)
    if not dose_runs:
        return {}, {}
    dose_lake = exp.work / "lakes" / "dose"
    simulate_missing(
        dose_runs, progress=progress, jobs=jobs, simulate=simulate, label="simulate dose"
    )
    matched = ingest_runs(
        dose_runs, dose_lake, progress=progress, label="ingest dose", com=recipe.com
    )
    scores = exp.work / "compare" / "trajcheck-dose"
    score_into(
        detector, dose_lake, scores, progress=progress, label="score dose", model_path=exp.model
    )
    dose_ids = {r: level_of[p.group] for r, p in matched.items()}
    return dose_ids, {"trajcheck": read_scores(scores).runs}


def _baseline(
    method: str,
    exp: ExperimentResult,
    detector: Detector,
    dose_ids: Sequence[str],
    out: Path,
    rate_hz: float,
) -> tuple[Scores, pd.DataFrame]:
    """One baseline's SCORES in `out` (run now, or reused when its inputs are unchanged) and
    its runs frame of the dose runs `dose_ids` (empty without them)."""
    from trajcheck.eval.baselines.compare import (
        CALIBRATION_PARAMS,
        run_baseline,
        write_frame,
        write_scores,
    )
    from trajcheck.eval.report import read_scores
    from trajcheck.ingest import Lake

    params = detector.get_params()
    calib = {k: v for k, v in params.items() if k in CALIBRATION_PARAMS}
    train_lake = Lake(exp.train_lake)
    key = _baseline_key(
        method, rate_hz, calib, train_lake, exp.test_ids, dose_ids, detector.channels_
    )
    dose_verdicts = _cached_baseline(out, key, bool(dose_ids))
    if dose_verdicts is None:
        (out / META_FILE).unlink(missing_ok=True)  # the record goes last: a crash redoes it
        base, samples, runs = run_baseline(
            method,
            train_lake,
            exp.train_ids,
            Lake(exp.test_lake),
            exp.test_ids,
            detector.channels_,
            detector_params=params,
            rate_hz=rate_hz,
        )
        dose_verdicts = pd.DataFrame()
        if dose_ids:
            dose_lake = Lake(exp.work / "lakes" / "dose")
            dose_verdicts = _score_more(base, dose_lake, dose_ids, detector.channels_)
            write_frame(dose_verdicts, out / DOSE_RUNS_FILE)
        write_scores(out, samples, runs, lake=str(exp.test_lake), method=method, inputs=key)
    return read_scores(out), dose_verdicts


def _baseline_key(
    method: str,
    rate_hz: float,
    calib: Mapping[str, Any],
    train_lake: Lake,
    test_ids: Sequence[str],
    dose_ids: Sequence[str],
    channels: Sequence[str],
) -> str:
    """What a baseline's results depend on: a rerun with the same key reuses them."""
    import hashlib

    code = hashlib.sha256()
    for _, source in module_sources(BASELINE_CODE):
        code.update(source)
    runs = train_lake.runs()
    return json_digest(
        {
            "method": method,
            "rate_hz": rate_hz,
            "calibration": {k: calib[k] for k in sorted(calib)},
            "train": sorted(runs["source_sha256"]),
            "test": sorted(test_ids),
            "dose": sorted(dose_ids),
            "channels": list(channels),
            "code": code.hexdigest(),
        }
    )


def _cached_baseline(path: Path, key: str, dose: bool) -> pd.DataFrame | None:
    """The dose verdicts of a baseline already run with these inputs (empty frame without
    dose runs), or None when it must run again."""
    try:
        meta = json.loads((path / META_FILE).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(meta, dict) or meta.get("inputs") != key:
        return None
    if not (path / RUNS_FILE).is_file():
        return None
    if not dose:
        return pd.DataFrame()
    dose_file = path / DOSE_RUNS_FILE
    return pd.read_parquet(dose_file) if dose_file.is_file() else None


def _score_more(
    base: Any, lake: Lake, run_ids: Sequence[str], channels: Sequence[str]
) -> pd.DataFrame:
    """The runs frame of a fitted baseline `base` scoring more runs of `lake`."""
    from trajcheck.eval.baselines.calibrated import run_arrays

    _, runs = base.score(run_arrays(lake.iter_runs(list(run_ids), columns=channels), channels))
    return runs


def _dose_table(
    verdicts: Mapping[str, pd.DataFrame], dose_ids: DoseLevels, share: float
) -> pd.DataFrame:
    """The dose-response table of every method's dose verdicts (empty without dose runs)."""
    from trajcheck.eval.baselines.compare import dose_response

    if not dose_ids:
        return pd.DataFrame()
    levels: dict[str, dict[str, float]] = {}
    for run_id, (kind, level) in dose_ids.items():
        levels.setdefault(kind, {})[run_id] = level
    return dose_response(verdicts, levels, detect_share=share)


def _comparison_text(
    recipe: Recipe,
    exp: ExperimentResult,
    detector: Detector,
    rate_hz: float,
    summaries: Mapping[str, Mapping[str, Any]],
    dose_table: pd.DataFrame | None,
    share: float,
) -> str:
    """comparison.md: how the methods were run, their table, and (with a dose-response
    table, None without dose runs) the smallest fault level each detects in `share` of runs."""
    from trajcheck.eval.baselines.compare import comparison_markdown, dose_response_markdown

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
    if dose_table is not None:
        text += ["## Dose-response", "", dose_response_markdown(dose_table, share)]
    return "\n".join(text) + "\n"


def _write_comparison(
    out_dir: Path, text: str, summaries: Mapping[str, Any], table: pd.DataFrame
) -> tuple[Path, Path]:
    """Write WORK/compare/comparison.md (`text`) and comparison.json; their paths."""
    md = write_text_atomic(out_dir / "comparison.md", text)
    doc = {"summaries": summaries, "dose_response": table.to_dict("records")}
    js = write_text_atomic(out_dir / "comparison.json", to_json(doc, indent=2))
    return md, js
