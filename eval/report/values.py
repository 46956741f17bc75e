"""Loose numbers read from SCORES, a lake or a detector record, as finite floats or None."""

from __future__ import annotations

import math

__all__ = ["finite_or_none", "first_finite"]


def finite_or_none(x: object) -> float | None:
    """`x` as a float when it is one and finite; None for None, NaN, +-inf or a non-number."""
    if x is None:
        return None
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def first_finite(*values: object) -> float | None:
    """The first of `values` that is a finite number (see `finite_or_none`), else None."""
    for v in values:
        f = finite_or_none(v)
        if f is not None:
            return f
    return None
