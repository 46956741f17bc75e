"""Column renames for wide Parquet and CSV inputs (`--rename SOURCE=CHANNEL`, repeatable).

SOURCE is a column name or a regular expression that must match a whole column name; CHANNEL
may use its groups (`\\1`, `\\g<name>`): `--rename 'JOINT_(.*)_pos=\\1.position'` maps
`JOINT_knee_pos` to `knee.position`. A column that SOURCE names exactly takes that rule; else
the first rule whose pattern matches it; a column no rule matches keeps its name. Renames that
would give two columns one name are refused, naming the file and both columns.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from trajcheck.ingest.errors import MappingError, ParquetSchemaError

_GROUP_REF = re.compile(r"\\(\d+)|\\g<([^>]*)>")


@dataclass(frozen=True)
class Rename:
    """One `--rename` rule: the source text, its compiled pattern and the replacement."""

    source: str
    pattern: re.Pattern[str]
    target: str


def compile_renames(rename: Mapping[str, str]) -> list[Rename]:
    """The rules of `rename` (SOURCE -> CHANNEL) in order; MappingError (one line, naming the
    rule) for a pattern that does not compile or a replacement naming a group it lacks."""
    rules = []
    for src, dst in rename.items():
        try:
            pattern = re.compile(src)
        except re.error as err:
            raise MappingError(f"--rename {src}={dst}: bad pattern: {err}") from None
        for number, name in _GROUP_REF.findall(dst):
            if number and int(number) > pattern.groups:
                raise MappingError(
                    f"--rename {src}={dst}: the pattern has {pattern.groups} group(s), "
                    f"no group {number}"
                )
            if (
                name
                and not (name.isdigit() and int(name) <= pattern.groups)
                and (name not in pattern.groupindex)
            ):
                raise MappingError(f"--rename {src}={dst}: the pattern has no group {name!r}")
        rules.append(Rename(src, pattern, dst))
    return rules


def _target(name: str, rules: list[Rename]) -> str:
    exact = next((r for r in rules if r.source == name), None)
    if exact is not None:
        return exact.target
    for rule in rules:
        m = rule.pattern.fullmatch(name)
        if m is not None:
            return m.expand(rule.target)
    return name


def rename_columns(names: list[str], rules: list[Rename], path: Path) -> list[str]:
    """The new name of each of `names` (a file's columns); ParquetSchemaError naming `path`
    and the columns when two of them would get one name."""
    out = [_target(n, rules) for n in names]
    seen: dict[str, str] = {}
    for old, new in zip(names, out, strict=True):
        if new in seen:
            raise ParquetSchemaError(
                f"{path}: --rename gives columns {seen[new]!r} and {old!r} the one name {new!r}"
            )
        seen[new] = old
    return out
