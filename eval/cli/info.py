"""`trajcheck info MODEL`: what a detector file holds, without scoring anything."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import typer

from trajcheck.eval.cli.support import user_errors

__all__ = ["info", "info_lines", "register"]


def _listing(items: list[str], limit: int = 8) -> str:
    """The first `limit` items, comma-separated, and how many more."""
    head = ", ".join(items[:limit])
    return head + (f", ... ({len(items) - limit} more)" if len(items) > limit else "")


def info_lines(summary: Mapping[str, Any], names: Mapping[str, str] | None = None) -> list[str]:
    """`trajcheck info`'s lines from `report.about.model_summary`'s dict.

    names: run_id -> source file name of the training runs (where the lake is still there).
    """
    names = names or {}
    th = summary["thresholds"]
    sel = " ".join(f"{k}={v}" for k, v in summary["where"].items()) or "all runs"
    runs = sorted(names.get(r, r) for r in summary["run_ids"])
    lo, hi = summary["support_s"]
    return [
        f"model        {summary['path']}",
        f"version      detector format {summary['format_version']}; sha256 {summary['hash']}",
        f"fitted on    {summary['n_runs']} runs ({sel}) of lake {summary['lake'] or '?'}; "
        f"robot {summary['robot'] or '?'}, behaviour {summary['behavior'] or '?'}",
        f"training     {_listing(runs)}",
        f"channels     {len(summary['channels'])}: {_listing(summary['channels'])}",
        f"groups       {len(summary['groups'])}: {_listing(summary['groups'])}",
        f"thresholds   window {th['window']:.4g}, whole run {th['whole_run']:.4g} "
        "(run statistics are reported as multiples of them)",
        f"rates        false alarms {100 * summary['false_alarm_rate']:g} % of normal runs; "
        f"per-sample tail probability {100 * summary['sample_alpha']:g} % per joint test",
        f"support      model time {lo:.3f} s to {hi:.3f} s; a judgement needs "
        f"{summary['min_runs']} training runs",
        f"rule         {summary['rule']}",
    ]


def info(
    model: Annotated[Path, typer.Argument(help="Model file from `trajcheck fit` or `run`.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Show what a model file holds: training runs, channels, thresholds, rates, rule, version.
    \f

    Prints `info_lines` (or the JSON of `model_summary`). A missing or damaged file raises
    `DetectorFileError` (an `EvalError`; `trajcheck` prints `Error: ...`, exit status 1).
    """
    from trajcheck.core.jsonio import to_json
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.report.about import model_summary
    from trajcheck.eval.report.render import run_names

    det = Detector.load(model, device="cpu")
    summary = model_summary(det, model)
    if as_json:
        typer.echo(to_json(summary, indent=2, allow_nan=False))
        return
    for line in info_lines(summary, run_names(summary["lake"])):
        typer.echo(line)


def register(app: typer.Typer) -> None:
    """Add the `info` command to `app`."""
    app.command("info")(user_errors(info))
