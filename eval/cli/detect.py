"""`trajcheck fit` and `trajcheck score`: the detector over the lake.

A thin layer over `trajcheck.eval.engines.local`: parse options, call the API, print.
"""

from __future__ import annotations

import enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from trajcheck.eval.cli.support import EXIT_FLAGGED, FailOnOption, echo_failing, user_errors

if TYPE_CHECKING:
    from trajcheck.eval.detect.calibration import RunCalibration
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.engines import ScoreReport

__all__ = [
    "DeviceOption",
    "Engine",
    "WhereOption",
    "fit",
    "fit_summary",
    "parse_where",
    "register",
    "run_rule_summary",
    "score",
    "score_summary",
]


def parse_where(items: list[str] | None) -> dict[str, str]:
    """`["scenario=normal", "behavior=walk"]` -> {"scenario": "normal", "behavior": "walk"}."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise typer.BadParameter(f"--where {item!r}: expected COLUMN=VALUE")
        out[key.strip()] = value.strip()
    return out


#: `--where COLUMN=VALUE`, repeatable (`fit`, `score`): parsed by `parse_where`.
WhereOption = Annotated[
    list[str] | None,
    typer.Option("--where", help="COLUMN=VALUE filter on the runs table; repeatable."),
]

#: `--device`, the torch device (`fit`, `score`); None: CUDA if there is one, else the CPU.
DeviceOption = Annotated[
    str | None, typer.Option("--device", help="torch device (default: cuda if any).")
]


class Engine(str, enum.Enum):
    """Where `trajcheck score` runs: this process, or a Ray cluster (trajcheck[ray])."""

    local = "local"
    ray = "ray"


def fit(
    lake: Annotated[Path, typer.Option("--lake", help="Lake folder (from `trajcheck ingest`).")],
    out: Annotated[Path, typer.Option("--out", help="Model file to write (safetensors).")],
    where: WhereOption = None,
    false_alarm_rate: Annotated[
        float,
        typer.Option("--false-alarm-rate", help="Share of normal runs the run rule may flag."),
    ] = 0.05,
    sample_alpha: Annotated[
        float,
        typer.Option("--sample-alpha", help="Per-sample tail probability of the threshold."),
    ] = 0.01,
    window: Annotated[float, typer.Option("--window", help="Projection window, seconds.")] = 0.3,
    device: DeviceOption = None,
) -> None:
    """Fit the detector of a behaviour from normal runs in the lake.
    \f

    Writes the detector file `out` and prints `fit_summary`. A bad `--where` raises
    `typer.BadParameter`; bad training data raises the eval stage's error (`EvalError`),
    which `trajcheck` turns into `Error: ...` and exit status 1.
    """
    from trajcheck.eval.engines.local import fit_lake

    det = fit_lake(
        lake,
        where=parse_where(where),
        out=out,
        false_alarm_rate=false_alarm_rate,
        sample_alpha=sample_alpha,
        window_s=window,
        device=device,
    )
    typer.echo(fit_summary(det, out))


def fit_summary(det: Detector, out: Path) -> str:
    """`trajcheck fit`'s two lines: runs, channels, groups, the two run thresholds and the file;
    then the run rule, the false-alarm rate it delivers (guaranteed or assumed, and the check
    of the assumption) and the training runs a guarantee at the rate asked needs."""
    first = (
        f"fitted on {det.n_runs_} runs, {len(det.channels_)} channels "
        f"({len(det.groups_)} groups); run thresholds {det.thresholds_[0]:.4g} (window), "
        f"{det.thresholds_[1]:.4g} (whole run); wrote {out}"
    )
    lines = [first, run_rule_summary(det.calibration_)]
    reg = (getattr(det, "fitted_on_", None) or {}).get("registration")
    if reg and not reg.get("converged", True):
        lines.append(
            f"warning: the registration did not converge (a run's model time still moved "
            f"{reg['change_s']:.2g} s after {reg['rounds']} rounds; tolerance {reg['tol_s']:.2g} s)"
        )
    return "\n".join(lines)


def run_rule_summary(cal: RunCalibration) -> str:
    """One line saying which run rule a model uses and what false-alarm rate it promises."""
    asked = f"{cal.nominal:.3g}"
    if cal.rule == "conformal":
        line = (
            f"run rule: conformal (rank {cal.k} of {cal.n_runs + 1}): false-alarm rate "
            f"<= {cal.rate:.3g} guaranteed for runs exchangeable with the training runs "
            f"(asked {asked})"
        )
    else:
        checks = ", ".join(f"{p:.2g}" for p in cal.normality_p)
        line = (
            f"run rule: parametric (log-normal leave-one-out statistics, Gaussian copula; "
            f"Shapiro-Wilk p = {checks}): false-alarm rate {asked} if that holds; a guarantee "
            f"at {asked} (conformal) needs >= {cal.runs_for_guarantee} training runs, "
            f"have {cal.n_runs}"
        )
        if any(p < 0.05 for p in cal.normality_p):
            line += "; the statistics do not look log-normal (p < 0.05): the rate is not assured"
    if cal.margin != 1.0:
        line += f"; thresholds x{cal.margin:g} (loo_margin): the rate is below that"
    return line


def score(
    model: Annotated[Path, typer.Option("--model", help="Model file from `trajcheck fit`.")],
    lake: Annotated[Path, typer.Option("--lake", help="Lake folder to score.")],
    out: Annotated[Path, typer.Option("--out", help="SCORES folder (samples/ and runs.parquet).")],
    where: WhereOption = None,
    force: Annotated[bool, typer.Option("--force", help="Rescore runs already scored.")] = False,
    device: DeviceOption = None,
    engine: Annotated[
        Engine,
        typer.Option("--engine", help="local (this process) or ray (Ray Data; trajcheck[ray])."),
    ] = Engine.local,
    address: Annotated[
        str | None,
        typer.Option(
            "--address",
            help="Ray cluster to join (auto, HOST:PORT, ray://HOST:PORT); default: a local Ray.",
        ),
    ] = None,
    fail_on: FailOnOption = None,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            "-j",
            min=1,
            help="Runs scored at once, in threads (local engine); default: the CPUs this "
            "process may use, 1 on a GPU. The files are the same bytes whatever N.",
        ),
    ] = None,
) -> None:
    """Score runs in the lake against a fitted detector.

    Writes SCORES (samples/, runs.parquet, meta.json: lake, model, selection, versions), so
    `trajcheck report SCORES --out DIR` needs nothing else.
    \f

    Prints `score_summary`; with `fail_on`, names the selected runs that fail it on stderr and
    raises `typer.Exit(EXIT_FLAGGED)`. `--address` without `--engine ray` or a bad `--where`
    raises `typer.BadParameter`; a missing model file raises `DetectorFileError` (an
    `EvalError`, which `trajcheck` turns into `Error: ...`).
    """
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.engines.local import score_lake
    from trajcheck.eval.errors import DetectorFileError

    if address is not None and engine is not Engine.ray:
        raise typer.BadParameter("--address needs --engine ray", param_hint="--address")
    if jobs is not None and engine is Engine.ray:
        raise typer.BadParameter(
            "--jobs is for the local engine (Ray schedules its own workers)", param_hint="--jobs"
        )
    if not model.is_file():
        raise DetectorFileError(f"{model}: no such model file")
    if engine is Engine.ray:
        from trajcheck.eval.engines.ray import score_lake_ray

        # The driver only plans and merges: the model's tensors stay off its GPU.
        det = Detector.load(model, device="cpu")
        report = score_lake_ray(
            det,
            lake,
            out,
            where=parse_where(where),
            force=force,
            address=address,
            device=device,
        )
    else:
        det = Detector.load(model, device=device)
        report = score_lake(det, lake, out, where=parse_where(where), force=force, jobs=jobs)
    from trajcheck.eval.experiment.job import record_scores

    record_scores(out, det, lake, model, parse_where(where))
    typer.echo(score_summary(report, out))
    if fail_on is not None:
        _check_policy(report, lake, fail_on.verdicts())


def _check_policy(report: ScoreReport, lake: Path, verdicts: tuple[str, ...]) -> None:
    """Name the runs of this call whose verdict is in `verdicts` and exit EXIT_FLAGGED."""
    from trajcheck.eval.experiment.job import failing_runs, selected_runs
    from trajcheck.eval.report.render import run_names

    rows = selected_runs(report).to_dict("records")
    failing = failing_runs(rows, verdicts, run_names(lake))
    if failing:
        echo_failing(failing, verdicts)
        raise typer.Exit(EXIT_FLAGGED)


def score_summary(report: ScoreReport, out: Path) -> str:
    """`trajcheck score`'s one line: runs scored and skipped, their verdict counts, the folder.

    The counts are over the runs this call scored or skipped, verdicts in alphabetical order
    (`experiment.job.score_line`, which `trajcheck run` prints too).
    """
    from trajcheck.eval.experiment.job import score_line

    return score_line(report, out)


def register(app: typer.Typer) -> None:
    """Add the `fit` and `score` commands to `app`."""
    app.command("fit")(user_errors(fit))
    app.command("score")(user_errors(score))
