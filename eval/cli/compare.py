"""`trajcheck compare`: trajcheck against established detectors on the same runs."""

from __future__ import annotations

from pathlib import Path

import typer

from trajcheck.eval.cli.support import user_errors

DEFAULT_METHODS = "stumpy-mp,dtw-nn,pyod-lof"


def register(app: typer.Typer) -> None:
    """Add the `compare` command to `app`."""

    @app.command("compare")
    @user_errors
    def compare(
        recipe: str = typer.Argument(
            "paper", help="Recipe name (datasets/recipes/NAME.toml) or path."
        ),
        work: Path = typer.Option(
            Path("demo-out"), "--work", "-w", help="Work folder (shared with `demo`)."
        ),
        methods: str = typer.Option(
            DEFAULT_METHODS, "--methods", help="Comma-separated baselines to run."
        ),
        dose: bool = typer.Option(
            True, "--dose-response/--no-dose-response", help="Also run the dose-response study."
        ),
        jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="Simulation processes."),
        bootstrap: int = typer.Option(200, "--bootstrap", min=0, help="Bootstrap replicates."),
    ) -> None:
        """Compare trajcheck with matrix profile, DTW and LOF baselines on the same runs.

        Runs stumpy's matrix profile, a DTW nearest neighbour and PyOD's LOF on exactly the
        experiment's train / test runs, calibrated like trajcheck, scores them with the same
        metrics and runs the dose-response study (needs the optional extra:
        pip install -e '.[baselines]').
        """
        from rich.console import Console

        from trajcheck.eval.baselines.methods import METHODS
        from trajcheck.eval.errors import EvalError
        from trajcheck.eval.experiment.pipeline import load_recipe, run_compare

        chosen = [m.strip() for m in methods.split(",") if m.strip()]
        unknown = [m for m in chosen if m not in METHODS]
        if unknown:
            raise EvalError(
                f"--methods: unknown baseline(s) {', '.join(unknown)}; "
                f"expected some of {', '.join(METHODS)}"
            )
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


def main() -> None:
    """`python -m trajcheck.eval.cli.compare`: the command on its own (same options)."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    register(app)
    app()


if __name__ == "__main__":
    main()
