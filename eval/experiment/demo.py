"""`trajcheck demo` / `make demo`: the paper's experiment end to end, and a model-only mode.

`run_paper_demo` runs the recipe `datasets/recipes/paper.toml` through `eval.experiment`:
simulate the data set, ingest it, fit, score, report, reusing whatever the work folder holds.

`run_demo` / `demo_tables` (the `--model-only` mode, seconds): the model stage alone on a
synthetic irregular multi-run gait data set (`trajcheck.model.synthetic`: runs shifted in time,
truncated, at mixed rates with jitter, 30 % of samples lost in bursts), fitted with registration
(`trajcheck.model.fit_runs`) and checked against the known truth.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from rich.table import Table

from trajcheck.model import fit_runs
from trajcheck.model.synthetic import STAND_END_S, WALK_END_S, make_runs

if TYPE_CHECKING:
    from rich.console import Console

    from trajcheck.eval.experiment.pipeline import ExperimentResult

__all__ = ["DemoResult", "demo_tables", "print_paper_demo", "run_demo", "run_paper_demo"]


@dataclass(frozen=True)
class DemoResult:
    """What the demo found. Offsets are relative to run 0 (the model's gauge), seconds;
    errors are against the noise-free truth over the walk, in channel units."""

    rates_hz: np.ndarray  # (R,)
    samples: np.ndarray  # (R,)
    durations_s: np.ndarray  # (R,)
    true_offsets_s: np.ndarray  # (R,)
    estimated_offsets_s: np.ndarray  # (R,)
    channel_names: tuple[str, ...]
    rho: np.ndarray  # (C,)
    noise: np.ndarray  # (C,) standard deviation of the added noise
    rms_error: np.ndarray  # (C,)
    max_error: np.ndarray  # (C,)
    n_knots: int
    seconds: float


def run_demo(
    *, n_runs: int = 10, n_channels: int = 6, seed: int = 0, device: str | None = None
) -> DemoResult:
    """Make the synthetic runs, fit them with registration, compare with the truth."""
    data = make_runs(n_runs, n_channels=n_channels, seed=seed)
    start = time.perf_counter()
    res = fit_runs(data.runs, rho="auto", knots="auto", device=device)
    seconds = time.perf_counter() - start
    s = np.linspace(STAND_END_S, WALK_END_S, 4000)
    # Model axis = the reference run's clock: truth time s is model time s - its offset.
    model = res.spline.predict(s - data.offsets[res.reference_]).cpu().numpy()
    err = model - data.truth(s)
    return DemoResult(
        rates_hz=data.rates_hz,
        samples=np.array([len(t) for t, _ in data.runs]),
        durations_s=np.array([t[-1] - t[0] for t, _ in data.runs]),
        true_offsets_s=data.offsets - data.offsets[0],
        estimated_offsets_s=res.offsets_ - res.offsets_[0],
        channel_names=data.channel_names,
        rho=res.spline.rho_.cpu().numpy(),
        noise=data.noise,
        rms_error=np.sqrt(np.mean(err**2, axis=0)),
        max_error=np.abs(err).max(axis=0),
        n_knots=res.spline.n_knots_,
        seconds=seconds,
    )


def demo_tables(result: DemoResult) -> list[Table]:
    """Rich tables of a DemoResult: runs, channels, summary."""
    runs = Table(title="Runs: registration (offsets relative to run 0)")
    for name in ("run", "rate Hz", "samples", "duration s", "true ms", "estimated ms", "error ms"):
        runs.add_column(name, justify="right")
    for r in range(len(result.rates_hz)):
        true_ms = 1e3 * result.true_offsets_s[r]
        est_ms = 1e3 * result.estimated_offsets_s[r]
        runs.add_row(
            str(r),
            f"{result.rates_hz[r]:.0f}",
            str(result.samples[r]),
            f"{result.durations_s[r]:.2f}",
            f"{true_ms:+.2f}",
            f"{est_ms:+.2f}",
            f"{est_ms - true_ms:+.3f}",
        )
    channels = Table(title="Channels: chosen rho (GCV) and error vs the truth")
    for name in ("channel", "rho", "noise sd", "rms error", "max error", "rms / noise"):
        channels.add_column(name, justify="right")
    for c, name in enumerate(result.channel_names):
        channels.add_row(
            name,
            f"{result.rho[c]:.2e}",
            f"{result.noise[c]:.3g}",
            f"{result.rms_error[c]:.3g}",
            f"{result.max_error[c]:.3g}",
            f"{result.rms_error[c] / result.noise[c]:.2f}",
        )
    summary = Table(title="Summary", show_header=False)
    summary.add_column("what")
    summary.add_column("value", justify="right")
    offset_err = np.abs(result.estimated_offsets_s - result.true_offsets_s).max()
    summary.add_row("runs x channels", f"{len(result.rates_hz)} x {len(result.channel_names)}")
    summary.add_row("pooled samples", str(int(result.samples.sum())))
    summary.add_row("knots", str(result.n_knots))
    summary.add_row("worst offset error", f"{1e3 * offset_err:.3f} ms")
    summary.add_row("fit time (registration + per-channel rho)", f"{result.seconds:.2f} s")
    summary.add_row("torch threads", str(torch.get_num_threads()))
    return [runs, channels, summary]


def run_paper_demo(
    *,
    recipe: str | Path = "paper",
    work: str | Path = "demo-out",
    jobs: int = 2,
    figures: bool = True,
    console: Console | None = None,
    show_progress: bool = True,
) -> ExperimentResult:
    """The main job: the recipe's data set simulated, ingested, fitted, scored and reported in
    `work` (see `trajcheck.eval.experiment.pipeline.run_experiment`); progress bars on `console`."""
    from trajcheck.eval.experiment.pipeline import run_experiment
    from trajcheck.eval.experiment.recipe import load_recipe

    return run_experiment(
        load_recipe(recipe),
        work,
        console=console,
        show_progress=show_progress,
        jobs=jobs,
        figures=figures,
    )


def print_paper_demo(result: ExperimentResult, console: Console) -> None:
    """The summary table, what was reused, and where the report is."""
    from trajcheck.eval.report import print_summary

    print_summary(result.summary, console)
    reused = "reused" if result.reused_model else "fitted"
    console.print(
        f"{result.simulated} runs simulated now ({len(result.train_ids)} training, "
        f"{len(result.test_ids)} test in all); model {reused}: {result.model}; "
        f"{result.scored} runs scored now."
    )
    console.print(f"Report: {result.report}")
