"""Parquet time columns -> int64 ns, checked: numbers, no nulls, finite, in range.

A float time near 1e12 s times 1e9 does not fit in int64 ns; numpy's cast would turn it
into INT64_MIN without a word. Every time must lie within `MAX_ABS_NS` of the epoch (about
146 years either side of 1970), so that differences of two times fit in int64 too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from trajcheck.ingest.errors import ParquetSchemaError

#: Largest |time| accepted, ns (2^62 ns = 146.1 years); beyond it t_ns or t_end - t_start overflow.
MAX_ABS_NS = 1 << 62

#: ns per unit of a time column.
SCALE_NS = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}


def time_to_ns(col: pa.Array | pa.ChunkedArray, *, path: Path, name: str, unit: str) -> np.ndarray:
    """(K,) int64 ns of the time column `name` of the Parquet file `path`.

    unit: "auto" (ns for integers, s for floats), "s", "ms", "us" or "ns"; a timestamp column
    carries its own unit. ParquetSchemaError naming the file and the column for a column that
    is not numbers, has nulls, non-finite values or values out of range.
    """
    typ = col.type
    if pa.types.is_timestamp(typ):
        unit, col = typ.unit, col.cast(pa.int64())
    elif not (pa.types.is_integer(typ) or pa.types.is_floating(typ)):
        raise ParquetSchemaError(f"{path}: time column {name!r} has type {typ}, not numbers")
    elif unit == "auto":
        unit = "ns" if pa.types.is_integer(typ) else "s"
    if col.null_count:
        raise ParquetSchemaError(f"{path}: time column {name!r} has {col.null_count} nulls")
    v = col.to_numpy(zero_copy_only=False)
    scale = SCALE_NS[unit]
    if v.dtype.kind in "iu":
        limit = (MAX_ABS_NS - 1) // scale  # |v| * scale < MAX_ABS_NS
        bad = v > limit if v.dtype.kind == "u" else (v > limit) | (v < -limit)
        if bad.any():
            raise _out_of_range(path, name, float(v[bad][0]), unit)
        return v.astype(np.int64) * np.int64(scale)
    v = v.astype(np.float64)
    if not np.isfinite(v).all():
        raise ParquetSchemaError(f"{path}: time column {name!r} has non-finite values (NaN or Inf)")
    ns = v * scale
    bad = np.abs(ns) >= MAX_ABS_NS
    if bad.any():
        raise _out_of_range(path, name, float(v[bad][0]), unit)
    return np.round(ns).astype(np.int64)


def _out_of_range(path: Path, name: str, value: float, unit: str) -> ParquetSchemaError:
    return ParquetSchemaError(
        f"{path}: time column {name!r} has a value out of range ({value:g} {unit}); times must "
        "lie within 146 years of 1970 (|t| < 2^62 ns); is the time unit right?"
    )
