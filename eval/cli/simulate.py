"""`trajcheck simulate`: run scenarios on the simulated humanoid and write logs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from trajcheck.eval.cli.support import progress_bar, user_errors

__all__ = ["register", "simulate"]


def simulate(
    scenario: Annotated[
        str,
        typer.Option("--scenario", help="Shipped scenario name (e.g. normal) or a .toml file."),
    ],
    out: Annotated[Path, typer.Option("--out", help="Folder to write the runs into.")],
    runs: Annotated[int, typer.Option("--runs", min=1, help="Number of runs.")] = 1,
    seed: Annotated[
        int, typer.Option("--seed", help="Base seed; run k uses a seed from (S, k).")
    ] = 0,
    fmt: Annotated[
        str, typer.Option("--format", help="Output format: bag, mcap, db3 or parquet.")
    ] = "parquet",
    jobs: Annotated[int, typer.Option("--jobs", min=1, help="Parallel worker processes.")] = 1,
) -> None:
    """Simulate runs of the Atlas-like humanoid (scenario file, faults, recording).
    \f

    Prints one written path per line on stdout (the progress bar goes to stderr). Raises the
    simulator's errors (`SimulateError`, e.g. an unknown scenario or format); `trajcheck`
    turns them into `Error: ...` and exit status 1.
    """
    from rich.console import Console

    from trajcheck.simulate import load_scenario
    from trajcheck.simulate import simulate as run_simulation

    sc = load_scenario(scenario)
    # stdout carries only the paths written
    with progress_bar(console=Console(stderr=True)) as bar:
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


def register(app: typer.Typer) -> None:
    """Add the `simulate` command to `app`."""
    app.command("simulate")(user_errors(simulate))
