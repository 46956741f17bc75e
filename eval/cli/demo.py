"""`trajcheck demo`: the main job, end to end (and a fast model-only mode)."""

from __future__ import annotations

from pathlib import Path

import typer

from trajcheck.eval.cli.support import user_errors


def register(app: typer.Typer) -> None:
    """Add the `demo` command to `app`."""

    @app.command("demo")
    @user_errors
    def demo(
        recipe: str = typer.Option(
            "paper", "--recipe", help="Recipe name (datasets/recipes/NAME.toml) or path."
        ),
        work: Path = typer.Option(
            Path("demo-out"), "--work", "-w", help="Work folder; what it holds is reused."
        ),
        jobs: int = typer.Option(2, "--jobs", "-j", min=1, help="Simulation processes."),
        figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the figures."),
        model_only: bool = typer.Option(
            False,
            "--model-only",
            help="Only the model stage, on synthetic runs (seconds); implied by --runs, "
            "--channels, --seed, --device or --threads.",
        ),
        runs: int | None = typer.Option(None, "--runs", min=2, help="Model-only: runs."),
        channels: int | None = typer.Option(
            None, "--channels", min=1, help="Model-only: channels per run."
        ),
        seed: int | None = typer.Option(None, "--seed", help="Model-only: data seed."),
        device: str | None = typer.Option(
            None, "--device", help="Model-only: torch device (default: CUDA if any, else CPU)."
        ),
        threads: int | None = typer.Option(
            None, "--threads", min=1, help="Model-only: torch CPU threads."
        ),
    ) -> None:
        """Run the paper's experiment end to end and print what it found.

        Simulates the data set from the recipe, ingests, fits, scores and reports; prints the
        summary table and where the report is. Reuses what the work folder holds.
        """
        from rich.console import Console

        console = Console()
        synthetic = (runs, channels, seed, device, threads)
        if model_only or any(v is not None for v in synthetic):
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
