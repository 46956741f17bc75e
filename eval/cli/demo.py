"""`trajcheck demo`: the main job, end to end (and a fast model-only mode)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from trajcheck.eval.cli.support import FiguresOption, SimulationJobsOption, user_errors

__all__ = ["demo", "register", "wants_model_only"]


def wants_model_only(
    model_only: bool,
    runs: int | None = None,
    channels: int | None = None,
    seed: int | None = None,
    device: str | None = None,
    threads: int | None = None,
) -> bool:
    """Whether `trajcheck demo` runs only the model stage: `--model-only`, or any of its options."""
    return model_only or any(v is not None for v in (runs, channels, seed, device, threads))


def demo(
    recipe: Annotated[
        str, typer.Option("--recipe", help="Recipe name (datasets/recipes/NAME.toml) or path.")
    ] = "paper",
    work: Annotated[
        Path, typer.Option("--work", "-w", help="Work folder; what it holds is reused.")
    ] = Path("demo-out"),
    jobs: SimulationJobsOption = 2,
    figures: FiguresOption = True,
    model_only: Annotated[
        bool,
        typer.Option(
            "--model-only",
            help="Only the model stage, on synthetic runs (seconds); implied by --runs, "
            "--channels, --seed, --device or --threads.",
        ),
    ] = False,
    runs: Annotated[int | None, typer.Option("--runs", min=2, help="Model-only: runs.")] = None,
    channels: Annotated[
        int | None, typer.Option("--channels", min=1, help="Model-only: channels per run.")
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Model-only: data seed.")] = None,
    device: Annotated[
        str | None,
        typer.Option("--device", help="Model-only: torch device (default: CUDA if any, else CPU)."),
    ] = None,
    threads: Annotated[
        int | None, typer.Option("--threads", min=1, help="Model-only: torch CPU threads.")
    ] = None,
) -> None:
    """Run the paper's experiment end to end and print what it found.

    Simulates the data set from the recipe, ingests, fits, scores and reports; prints the
    summary table and where the report is. Reuses what the work folder holds.
    \f

    Model-only (`wants_model_only`): 10 synthetic runs of 6 channels, seed 0 unless given.
    A bad recipe raises the eval stage's error (`EvalError`; `trajcheck` prints `Error: ...`).
    """
    from rich.console import Console

    console = Console()
    if wants_model_only(model_only, runs, channels, seed, device, threads):
        import torch

        from trajcheck.eval.experiment.demo import demo_tables, run_demo

        if threads is not None:
            torch.set_num_threads(threads)
        result = run_demo(
            n_runs=runs or 10, n_channels=channels or 6, seed=seed or 0, device=device
        )
        for table in demo_tables(result):
            console.print(table)
        return
    from trajcheck.eval.experiment.demo import print_paper_demo, run_paper_demo

    done = run_paper_demo(recipe=recipe, work=work, jobs=jobs, figures=figures, console=console)
    print_paper_demo(done, console)


def register(app: typer.Typer) -> None:
    """Add the `demo` command to `app`."""
    app.command("demo")(user_errors(demo))
