"""TOML files named by path or by the name of one shipped in datasets/, with key checks.

Scenarios, recipes and robot profiles are read the same way: `read_named_toml` finds and reads
the file, `parse_toml` parses it, `check_keys` refuses any key nobody reads (a typo must not be
a silent default). Every error names the file (and the table) and is the caller's exception type.
`toml_value` writes one value (the files trajcheck generates).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, packaged as tomli
    import tomli as tomllib

__all__ = ["check_keys", "parse_toml", "read_named_toml", "toml_value"]


def read_named_toml(
    name_or_path: str | Path, folder: Path, what: str, error: type[Exception]
) -> tuple[Path, str]:
    """(path, text) of a TOML file given as a path, or by the name of one shipped in `folder`.

    what: the kind of file, for messages ("scenario", "recipe"); error: the exception raised
    (with a message naming the file) when there is no such file or it cannot be read.
    """
    path = Path(name_or_path)
    if not path.suffix and not path.is_file():  # a folder of that name is not the file either
        path = folder / f"{name_or_path}.toml"
        if not path.exists():
            shipped = ", ".join(sorted(p.stem for p in folder.glob("*.toml")))
            raise error(
                f"{what} {str(name_or_path)!r}: no such file and no shipped {what} of that "
                f"name (shipped: {shipped})"
            )
    try:
        return path, path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"{path}: cannot read the {what} file: {err}") from err


def parse_toml(text: str, source: str, error: type[Exception]) -> dict[str, Any]:
    """Parse TOML `text`; `source` names it in the `error` raised when it is not valid TOML."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{source}: not valid TOML: {err}") from err


def check_keys(
    table: Mapping[str, Any], allowed: Iterable[str], where: str, error: type[Exception]
) -> None:
    """Raise `error` naming `where` and the first unknown key of `table`, with the known ones."""
    known = sorted(allowed)
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise error(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(known)})")


def toml_value(v: Any) -> str:
    """A TOML value's text: bool, int, float, string, or a list of those (one line)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is a JSON string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")
