"""`trajcheck ingest`: ROS bags and Parquet files into the lake."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn
from rich.table import Table

from trajcheck.eval.cli.support import user_errors


def _rename(pairs: list[str]) -> dict[str, str]:
    from trajcheck.ingest import MappingError

    out = {}
    for pair in pairs:
        src, sep, dst = pair.partition("=")
        if not sep or not src or not dst:
            raise MappingError(f"--rename takes SOURCE=CHANNEL, got {pair!r}")
        out[src] = dst
    return out


def register(app: typer.Typer) -> None:
    """Add the `ingest` command to `app`."""

    @app.command("ingest")
    @user_errors
    def ingest(
        sources: list[str] = typer.Argument(
            ..., help="Bags (.bag, ROS2 folders, .db3, .mcap), Parquet files, folders or globs."
        ),
        lake: Path = typer.Option(..., "--lake", help="Lake folder (created if missing)."),
        strict: bool = typer.Option(False, "--strict", help="Stop at the first bad file."),
        robot: str | None = typer.Option(
            None, "--robot", help="Robot profile (e.g. atlas_like); default: detect from names."
        ),
        com: bool = typer.Option(True, "--com/--no-com", help="Derive CoM channels if known."),
        layout: str = typer.Option("auto", "--layout", help="Parquet layout: auto, wide, long."),
        time_col: str = typer.Option(
            "auto", "--time-column", help="Parquet time column (auto: t_ns, else t)."
        ),
        time_unit: str = typer.Option(
            "auto", "--time-unit", help="Parquet time unit: auto, s, ms, us, ns."
        ),
        run_col: str = typer.Option("run", "--run-column", help="Long Parquet run column."),
        joint_col: str = typer.Option("joint", "--joint-column", help="Long Parquet joint column."),
        position_col: str = typer.Option("position", "--position-column"),
        velocity_col: str = typer.Option("velocity", "--velocity-column"),
        effort_col: str = typer.Option("effort", "--effort-column"),
        rename: list[str] = typer.Option(
            [], "--rename", help="Wide Parquet: SOURCE=<joint>.<field>; repeatable."
        ),
    ) -> None:
        """Ingest ROS bags and Parquet files into a partitioned Parquet lake.

        Exit status 1 when any file failed (each gets a one-line reason).
        """
        from trajcheck.ingest import ParquetMapping, ingest_paths

        mapping = ParquetMapping(
            layout=layout,
            time=time_col,
            time_unit=time_unit,
            run=run_col,
            joint=joint_col,
            position=position_col,
            velocity=velocity_col,
            effort=effort_col,
            rename=_rename(rename),
        )
        with Progress(
            "[progress.description]{task.description}",
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            transient=True,
        ) as bar:
            task = bar.add_task("ingest", total=None)
            report = ingest_paths(
                sources,
                lake,
                strict=strict,
                robot=robot,
                mapping=mapping,
                com=com,
                progress=lambda done, total, path: bar.update(task, completed=done, total=total),
            )
        table = Table(title=f"ingest into {lake}")
        for col in ("source", "status", "runs", "samples", "reason"):
            table.add_column(col)
        for r in report.results:
            table.add_row(
                str(r.path), r.status, ", ".join(r.run_ids), str(r.n_samples), r.error or ""
            )
        console = Console(width=200)
        console.print(table)
        typer.echo(
            f"{len(report.added)} added, {len(report.skipped)} skipped (already in the lake), "
            f"{len(report.failed)} failed"
        )
        for r in report.failed:
            typer.echo(f"Error: {r.error}", err=True)
        if not report.ok:
            raise typer.Exit(1)
