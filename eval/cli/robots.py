"""`trajcheck robots [NAME]`: the known robot profiles, or one profile's joints and CoM links."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from trajcheck.eval.cli.support import user_errors

if TYPE_CHECKING:
    from trajcheck.ingest.profiles import RobotProfile

__all__ = ["profile_lines", "register", "robots"]


def _limit(x: float | None) -> str:
    return "-" if x is None else f"{x:g}"


def _frame(profile: RobotProfile) -> str:
    if not profile.has_com:
        return "no CoM"
    without = f"stance foot of {', '.join(profile.feet)}" if profile.feet else "root link"
    return f"world with odometry, else {without}"


def profile_lines(profile: RobotProfile, where: str) -> list[str]:
    """`trajcheck robots NAME`'s lines: where it lives, the URDF, CoM links, joints, aliases."""
    model = profile.model()
    com_links = profile.com_links if profile.com_links is not None else model.massive_links
    mass = sum(model.link(n).mass for n in com_links)
    lines = [
        f"robot      {profile.name} ({where})",
        f"urdf       {profile.origin} (sha256 {profile.urdf_sha256})",
        f"root       {model.root}; CoM frame: {_frame(profile)}",
        f"CoM        {len(com_links)} links, {mass:.6g} kg: {', '.join(com_links)}",
        f"joints     {len(profile.joint_names)}, lake channel order (lower upper velocity effort):",
    ]
    for name in profile.joint_names:
        lim = profile.limits.get(name)
        values = (lim.lower, lim.upper, lim.velocity, lim.effort) if lim else (None,) * 4
        lines.append(f"  {name:<24} " + " ".join(f"{_limit(v):>9}" for v in values))
    if profile.aliases:
        lines.append(f"aliases    {len(profile.aliases)}:")
        lines += [f"  {a} -> {c}" for a, c in sorted(profile.aliases.items())]
    return lines


def robots(
    name: Annotated[
        str | None, typer.Argument(help="Show this profile's joints, limits and CoM links.")
    ] = None,
    lake: Annotated[
        Path | None, typer.Option("--lake", help="Also list the profiles saved in this lake.")
    ] = None,
) -> None:
    """List the known robot profiles (built in, and saved in a lake by `ingest --urdf`).
    \f

    With NAME, print `profile_lines` for it. An unknown name or a damaged saved profile raises
    `ProfileError` (an `IngestError`; `trajcheck` prints `Error: ...`, exit status 1).
    """
    from rich.console import Console
    from rich.table import Table

    from trajcheck.ingest.profiles import builtin_profiles, get_profile, lake_profiles

    builtin = builtin_profiles()
    saved = {} if lake is None else lake_profiles(lake)
    if name is not None:
        profile = get_profile(name, lake)
        where = "built in" if name in builtin else f"saved in {lake}"
        for line in profile_lines(profile, where):
            typer.echo(line)
        return
    table = Table(title="robot profiles")
    for col in ("name", "where", "joints", "CoM links", "mass kg", "CoM frame", "urdf"):
        table.add_column(col)
    for where, profiles in (("built in", builtin), (f"lake {lake}", saved)):
        for p in profiles.values():
            model = p.model()
            links = p.com_links if p.com_links is not None else model.massive_links
            mass = sum(model.link(n).mass for n in links)
            table.add_row(p.name, where, str(len(p.joint_names)), str(len(links)),
                          f"{mass:.4g}", _frame(p), Path(p.origin or "").name)  # fmt: skip
    Console(width=200).print(table)


def register(app: typer.Typer) -> None:
    """Add the `robots` command to `app`."""
    app.command("robots")(user_errors(robots))
