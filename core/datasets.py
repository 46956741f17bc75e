"""Where the shipped data lives: datasets/ (robot description, scenarios, recipes).

In a checkout it is the top-level datasets/ folder; installed, setuptools puts it beside the
code as trajcheck/datasets/. Both are the folder next to this package's parent.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["datasets_dir"]


def datasets_dir(*parts: str) -> Path:
    """The shipped datasets folder, or a path inside it (`datasets_dir("scenarios")`)."""
    return Path(__file__).resolve().parent.parent.joinpath("datasets", *parts)
