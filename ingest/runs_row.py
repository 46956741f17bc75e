"""Build one runs/ row: rate statistics, ground-truth labels, cleaning counts."""

from __future__ import annotations

import hashlib
import json
from collections import Counter

import numpy as np

from trajcheck.ingest.layout import LAKE_SCHEMA_VERSION

#: An interval longer than this many median intervals counts as a gap (dropped samples).
GAP_FACTOR = 1.5
#: Cleaning counters that are values made null (the rest are samples or messages dropped).
NULLED = (
    "nonfinite_nulled",
    "implausible_nulled",
    "base_nonfinite_nulled",
    "sensor_nonfinite_nulled",
    "sensor_implausible_nulled",
)
#: Counters that say something about the data but drop nothing.
INFORMATIVE = ("reordered", "duplicate_stamp_kept")


def make_run_id(sha256_hex: str, key: str | None = None) -> str:
    """`r` + 16 hex chars of the content hash (of hash + run key for multi-run files).

    The letter keeps Hive-partition readers (pyarrow, DuckDB) from inferring an integer or a
    float from an id that happens to be all digits.
    """
    digest = (
        sha256_hex if key is None else hashlib.sha256(f"{sha256_hex}\0{key}".encode()).hexdigest()
    )
    return "r" + digest[:16]


def rate_stats(intervals_ns: np.ndarray) -> dict[str, float | int | None]:
    """Rate columns from the (n-1,) intervals between consecutive samples, ns."""
    dt = intervals_ns.astype(np.float64) * 1e-9
    pos = dt[dt > 0]
    if pos.size == 0:
        return dict.fromkeys(("rate_hz_median", "dt_min_s", "dt_max_s", "dt_std_s")) | {
            "n_gaps": 0,
            "n_missing_est": 0,
        }
    med = float(np.median(pos))
    gaps = dt > GAP_FACTOR * med
    return {
        "rate_hz_median": 1.0 / med,
        "dt_min_s": float(dt.min()),
        "dt_max_s": float(dt.max()),
        "dt_std_s": float(dt.std()),
        "n_gaps": int(gaps.sum()),
        "n_missing_est": int(np.sum(np.round(dt[gaps] / med) - 1)),
    }


def truth_fields(truth: str | None, t_start_ns: int) -> tuple[dict[str, object], list[str]]:
    """Labels from the ground-truth JSON (null when absent), with notes on problems."""
    out: dict[str, object] = {
        "behavior": None,
        "scenario": None,
        "seed": None,
        "fault_onset_s": None,
        "fall_start_s": None,
    }
    if truth is None:
        return out, []
    try:
        doc = json.loads(truth)
    except ValueError as err:
        return out, [f"ground truth is not valid JSON ({err}); kept verbatim, no labels"]
    if not isinstance(doc, dict):
        return out, ["ground truth is not a JSON object; kept verbatim, no labels"]
    notes = []
    for k in ("behavior", "scenario"):
        if isinstance(doc.get(k), str):
            out[k] = doc[k]
    if isinstance(doc.get("seed"), int) and not isinstance(doc.get("seed"), bool):
        out["seed"] = doc["seed"]
    for src, dst in (("fault_onset_ns", "fault_onset_s"), ("fall_start_ns", "fall_start_s")):
        v = doc.get(src)
        if isinstance(v, int) and not isinstance(v, bool):
            out[dst] = (v - t_start_ns) * 1e-9
        elif v is not None:
            notes.append(f"ground truth {src} is {v!r}, expected an integer or null")
    return out, notes


def split_counts(counts: Counter[str]) -> tuple[int, dict[str, int], int]:
    """(messages dropped, reasons, values nulled) from the cleaning counters."""
    reasons = {
        k: v for k, v in sorted(counts.items()) if v and k not in NULLED and k not in INFORMATIVE
    }
    nulled = sum(counts[k] for k in NULLED)
    return sum(reasons.values()), reasons, nulled


def schema_version() -> int:
    """The schema version written into every row."""
    return LAKE_SCHEMA_VERSION
