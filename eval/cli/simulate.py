"""`trajcheck simulate`: run scenarios on the simulated humanoid and write logs."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

from trajcheck.eval.cli.support import user_errors


def register(app: typer.Typer) -> None:
    """Add the `simulate` command to `app`."""

    @app.command("simulate")
    @user_errors
    def simulate(
        scenario: str = typer.Option(
            ..., "--scenario", help="Shipped scenario name (e.g. normal) or a .toml file."
        ),
        out: Path = typer.Option(..., "--out", help="Folder to write the runs into."),
        runs: int = typer.Option(1, "--runs", min=1, help="Number of runs."),
        seed: int = typer.Option(0, "--seed", help="Base seed; run k uses a seed from (S, k)."),
        fmt: str = typer.Option(
            "parquet", "--format", help="Output format: bag, mcap, db3 or parquet."
        ),
        jobs: int = typer.Option(1, "--jobs", min=1, help="Parallel worker processes."),
    ) -> None:
        """Simulate runs of the Atlas-like humanoid (scenario file, faults, recording)."""
        from trajcheck.simulate import load_scenario
        from trajcheck.simulate import simulate as run_simulation

        sc = load_scenario(scenario)
        with Progress(
            "[progress.description]{task.description}",
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=Console(stderr=True),  # stdout carries only the paths written
        ) as bar:
            task = bar.add_task(f"simulate {sc.name}", total=runs)
            paths = run_simulation(
                sc,
                runs,
                seed,
                fmt,
                out,
                jobs=jobs,
                progress=lambda done, total: bar.update(task, completed=done),
            )
        for path in paths:
            typer.echo(str(path))
