"""`trajcheck ingest`: ROS bags and Parquet files into the lake."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from trajcheck.eval.cli.support import progress_bar, user_errors

if TYPE_CHECKING:
    from trajcheck.ingest import BagTopics, IngestReport

__all__ = ["ingest", "parse_labels", "parse_rename", "parse_topics", "register"]


def parse_rename(pairs: list[str] | None) -> dict[str, str]:
    """`["HIP=hip.position"]` -> {"HIP": "hip.position"} (`--rename`, wide Parquet files).

    Raises `MappingError` (an `IngestError`) for a pair that is not SOURCE=CHANNEL.
    """
    from trajcheck.ingest import MappingError

    out = {}
    for pair in pairs or []:
        src, sep, dst = pair.partition("=")
        if not sep or not src or not dst:
            raise MappingError(f"--rename takes SOURCE=CHANNEL, got {pair!r}")
        out[src] = dst
    return out


def parse_labels(pairs: list[str] | None) -> dict[str, str]:
    """`["scenario=normal"]` -> {"scenario": "normal"} (`--set`); MappingError for a pair that
    is not KEY=VALUE or a key given twice with two values."""
    from trajcheck.ingest import MappingError

    out: dict[str, str] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise MappingError(f"--set takes KEY=VALUE, got {pair!r}")
        if out.get(key, value) != value:
            raise MappingError(f"--set {key} given twice: {out[key]!r} and {value!r}")
        out[key] = value
    return out


def parse_topics(
    joint: str | None, odom: str | None, wrench: list[str] | None, imu: str | None
) -> BagTopics:
    """The bag topics of `--joint-topic`, `--odom-topic`, `--wrench-topic SIDE=TOPIC` (SIDE
    l_foot or r_foot, repeatable) and `--imu-topic`; MappingError for a bad `--wrench-topic`."""
    from trajcheck.ingest import BagTopics, MappingError

    sensors: dict[str, str] = {}
    for pair in wrench or []:
        side, sep, topic = pair.partition("=")
        if not sep or side not in ("l_foot", "r_foot") or not topic:
            raise MappingError(f"--wrench-topic takes l_foot=TOPIC or r_foot=TOPIC, got {pair!r}")
        sensors[side] = topic
    if imu is not None:
        sensors["imu"] = imu
    return BagTopics(joint=joint, odom=odom, sensors=sensors)


def ingest(
    sources: Annotated[
        list[str],
        typer.Argument(
            help="Bags (.bag, ROS2 folders, .db3, .mcap), Parquet files, folders or globs."
        ),
    ],
    lake: Annotated[Path, typer.Option("--lake", help="Lake folder (created if missing).")],
    strict: Annotated[bool, typer.Option("--strict", help="Stop at the first bad file.")] = False,
    robot: Annotated[
        str | None,
        typer.Option(
            "--robot",
            help="Robot profile: a name (`trajcheck robots`) or a profile .toml; with --urdf, "
            "the name to save it under. Default: detect from the joint names.",
        ),
    ] = None,
    urdf: Annotated[
        Path | None,
        typer.Option(
            "--urdf",
            help="The robot's URDF (CoM from its inertials), or a profile .toml naming it "
            "(aliases, feet, CoM links); kept in the lake.",
        ),
    ] = None,
    com: Annotated[
        bool, typer.Option("--com/--no-com", help="Derive CoM channels if known.")
    ] = True,
    layout: Annotated[
        str, typer.Option("--layout", help="Parquet layout: auto, wide, long.")
    ] = "auto",
    time_col: Annotated[
        str, typer.Option("--time-column", help="Parquet time column (auto: t_ns, else t).")
    ] = "auto",
    time_unit: Annotated[
        str, typer.Option("--time-unit", help="Parquet time unit: auto, s, ms, us, ns.")
    ] = "auto",
    run_col: Annotated[str, typer.Option("--run-column", help="Long Parquet run column.")] = "run",
    joint_col: Annotated[
        str, typer.Option("--joint-column", help="Long Parquet joint column.")
    ] = "joint",
    position_col: Annotated[str, typer.Option("--position-column")] = "position",
    velocity_col: Annotated[str, typer.Option("--velocity-column")] = "velocity",
    effort_col: Annotated[str, typer.Option("--effort-column")] = "effort",
    rename: Annotated[
        list[str] | None,
        typer.Option(
            "--rename",
            help="Wide Parquet: SOURCE=<joint>.<field>, SOURCE a name or a regex matching "
            r"whole names (e.g. 'JOINT_(.*)_pos=\1.position'); repeatable.",
        ),
    ] = None,
    labels: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="KEY=VALUE label on every run added (scenario, behavior, ...); repeatable.",
        ),
    ] = None,
    joint_topic: Annotated[
        str | None, typer.Option("--joint-topic", help="JointState topic (default: detect).")
    ] = None,
    odom_topic: Annotated[
        str | None, typer.Option("--odom-topic", help="Odometry topic (default: detect).")
    ] = None,
    wrench_topic: Annotated[
        list[str] | None,
        typer.Option(
            "--wrench-topic",
            help="l_foot=TOPIC or r_foot=TOPIC (default: /l_foot/wrench, /r_foot/wrench).",
        ),
    ] = None,
    imu_topic: Annotated[
        str | None, typer.Option("--imu-topic", help="Imu topic (default: /imu).")
    ] = None,
    recover: Annotated[
        bool,
        typer.Option(
            "--recover/--no-recover",
            help="Read the complete messages of cut-off bags (no index, no MCAP footer).",
        ),
    ] = True,
    residuals: Annotated[
        bool,
        typer.Option(
            "--residuals",
            help="Also compute torque residual channels <joint>.residual by inverse dynamics "
            "(the shipped robot, logs with odometry; needs the physics extra).",
        ),
    ] = False,
    follow_links: Annotated[
        bool,
        typer.Option(
            "--follow-links",
            help="Follow symbolic links that lead out of a named folder (default: list them).",
        ),
    ] = False,
) -> None:
    """Ingest ROS bags and Parquet files into a partitioned Parquet lake.

    Exit status 1 when any file failed (each gets a one-line reason).
    \f

    Prints the table of sources and the counts on stdout, one `Error: ...` line a failed file
    on stderr, and raises `typer.Exit(1)` when any file failed. A bad option (`--rename`,
    `--layout`, `--time-unit`, `--robot`, `--urdf`, `--set`, `--wrench-topic`, `--residuals`
    without pinocchio) raises the ingest
    stage's error (`IngestError`), as does the first bad file under `strict`; `trajcheck` turns
    those into `Error: ...`.
    """
    from trajcheck.ingest import IngestError, ParquetMapping, ingest_paths
    from trajcheck.ingest.dynamics import available as dynamics_available

    if residuals and not dynamics_available():
        raise IngestError(
            "--residuals needs pinocchio: pip install 'trajcheck[physics]' (the physics extra)"
        )

    # The long layout's columns, as ParquetMapping names them.
    columns = {
        "run": run_col,
        "joint": joint_col,
        "position": position_col,
        "velocity": velocity_col,
        "effort": effort_col,
    }
    mapping = ParquetMapping(
        layout=layout, time=time_col, time_unit=time_unit, rename=parse_rename(rename), **columns
    )
    with progress_bar(transient=True) as bar:
        task = bar.add_task("ingest", total=None)
        report = ingest_paths(
            sources,
            lake,
            strict=strict,
            robot=robot,
            mapping=mapping,
            com=com,
            progress=lambda done, total, path: bar.update(task, completed=done, total=total),
            follow_links=follow_links,
            labels=parse_labels(labels),
            topics=parse_topics(joint_topic, odom_topic, wrench_topic, imu_topic),
            urdf=urdf,
            recover=recover,
            residuals=residuals,
        )
    print_report(report, lake)
    if not report.ok:
        raise typer.Exit(1)


def print_report(report: IngestReport, lake: Path) -> None:
    """Print what `ingest_paths` did: a table a source, the counts, then each failure's reason.

    The table and counts go to stdout; `Error: <reason>` lines, one a failed file, to stderr.
    """
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"ingest into {lake}")
    for col in ("source", "status", "runs", "samples", "reason"):
        table.add_column(col)
    for r in report.results:
        table.add_row(str(r.path), r.status, ", ".join(r.run_ids), str(r.n_samples), r.error or "")
    Console(width=200).print(table)
    links = len(report.not_followed)
    tail = f", {links} links out of the named folders not followed (--follow-links)"
    typer.echo(
        f"{len(report.added)} added, {len(report.skipped)} skipped (already in the lake), "
        f"{len(report.failed)} failed" + (tail if links else "")
    )
    for r in report.failed:
        typer.echo(f"Error: {r.error}", err=True)


def register(app: typer.Typer) -> None:
    """Add the `ingest` command to `app`."""
    app.command("ingest")(user_errors(ingest))
