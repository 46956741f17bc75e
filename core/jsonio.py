"""The one JSON encoding trajcheck writes: numpy scalars and arrays as numbers, paths as text."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["json_default", "to_json"]


def json_default(x: object) -> object:
    """`json.dumps(default=...)` hook: numpy scalars/arrays as Python numbers/lists, Path as str.

    Anything else is a TypeError naming its type: a value nobody meant to write is a bug.
    """
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


def to_json(obj: Any, **kwargs: Any) -> str:
    """`json.dumps(obj, default=json_default, **kwargs)`."""
    return json.dumps(obj, default=json_default, **kwargs)
