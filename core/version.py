"""The installed trajcheck's version, for `trajcheck --version`, SCORES/meta.json and reports."""

from __future__ import annotations

__all__ = ["tool_version"]


def tool_version() -> str:
    """The version in the installed package's metadata ("0.1.0"), or "unknown" when trajcheck
    runs from a tree that was never installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("trajcheck")
    except PackageNotFoundError:
        return "unknown"
