"""`trajcheck compare`: trajcheck against established detectors on the same runs.

`python -m trajcheck.eval.cli.compare` runs the command on its own (`main`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from trajcheck.eval.cli.support import SimulationJobsOption, user_errors

__all__ = ["DEFAULT_METHODS", "compare", "main", "parse_methods", "register"]

DEFAULT_METHODS = "stumpy-mp,dtw-nn,pyod-lof"


def parse_methods(methods: str) -> list[str]:
    """`"stumpy-mp, pyod-lof"` -> ["stumpy-mp", "pyod-lof"] (`--methods`; blanks dropped).

    Raises `EvalError` naming each entry that is not a baseline (`baselines.methods.METHODS`).
    """
    from trajcheck.eval.baselines.methods import METHODS
    from trajcheck.eval.errors import EvalError

    chosen = [m.strip() for m in methods.split(",") if m.strip()]
    unknown = [m for m in chosen if m not in METHODS]
    if unknown:
        raise EvalError(
            f"--methods: unknown baseline(s) {', '.join(unknown)}; "
            f"expected some of {', '.join(METHODS)}"
        )
    return chosen


def compare(
    recipe: Annotated[
        str, typer.Argument(help="Recipe name (datasets/recipes/NAME.toml) or path.")
    ] = "paper",
    work: Annotated[
        Path, typer.Option("--work", "-w", help="Work folder (shared with `demo`).")
    ] = Path("demo-out"),
    methods: Annotated[
        str, typer.Option("--methods", help="Comma-separated baselines to run.")
    ] = DEFAULT_METHODS,
    dose: Annotated[
        bool,
        typer.Option(
            "--dose-response/--no-dose-response", help="Also run the dose-response study."
        ),
    ] = True,
    jobs: SimulationJobsOption = 1,
    bootstrap: Annotated[
        int, typer.Option("--bootstrap", min=0, help="Bootstrap replicates.")
    ] = 200,
) -> None:
    """Compare trajcheck with matrix profile, DTW and LOF baselines on the same runs.

    Runs stumpy's matrix profile, a DTW nearest neighbour and PyOD's LOF on exactly the
    experiment's train / test runs, calibrated like trajcheck, scores them with the same
    metrics and runs the dose-response study (needs the optional extra:
    pip install -e '.[baselines]').
    \f

    Writes `work`/compare/ (Markdown and JSON) and prints the Markdown table. An unknown
    `--methods` entry or a bad recipe raises the eval stage's error (`EvalError`), which
    `trajcheck` turns into `Error: ...` and exit status 1.
    """
    from rich.console import Console

    from trajcheck.eval.experiment import load_recipe, run_compare

    chosen = parse_methods(methods)
    console = Console()
    result = run_compare(
        load_recipe(recipe),
        work,
        methods=chosen,
        dose=dose,
        console=console,
        jobs=jobs,
        n_boot=bootstrap,
    )
    console.print(result.markdown.read_text(encoding="utf-8"), markup=False)
    typer.echo(f"Comparison: {result.markdown} and {result.json}")


def register(app: typer.Typer) -> None:
    """Add the `compare` command to `app`."""
    app.command("compare")(user_errors(compare))


def main() -> None:
    """`python -m trajcheck.eval.cli.compare`: the command on its own (same options)."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    register(app)
    app()


if __name__ == "__main__":
    main()
