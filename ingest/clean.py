"""Pure cleaning steps on a piece of a run: validate values, sort, drop exact duplicates.

Nothing is resampled or interpolated: a value that is not a finite number becomes null
(NaN here, null in Parquet) and is counted; samples keep their own timestamps.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from trajcheck.ingest.channels import Piece

#: |value| above which a joint value is taken as damaged (a flipped exponent bit), per field:
#: position rad, velocity rad/s, effort N m. Generous: a real robot stays far below.
IMPLAUSIBLE = np.array([1e3, 1e5, 1e7])


def null_invalid(piece: Piece, counts: Counter[str]) -> Piece:
    """NaN out non-finite and implausibly large joint values; count them in `counts`."""
    j = piece.joints
    nonfinite = np.isinf(j) | (np.isnan(j) & ~missing_mask(j))
    huge = np.isfinite(j) & (np.abs(j) > IMPLAUSIBLE)
    if nonfinite.any() or huge.any():
        counts["nonfinite_nulled"] += int(nonfinite.sum())
        counts["implausible_nulled"] += int(huge.sum())
        j = np.where(nonfinite | huge, np.nan, j)
    base = piece.base
    if base is not None and not np.isfinite(base).all():
        bad_rows = ~np.isfinite(base).all(axis=1) & ~np.isnan(base).all(axis=1)
        counts["base_nonfinite_nulled"] += int(bad_rows.sum())
        base = np.where(bad_rows[:, None], np.nan, base)
    return Piece(piece.t_ns, j, base, piece.twist_in_child, piece.sensors)


def missing_mask(j: np.ndarray) -> np.ndarray:
    """Where `j` holds `MISSING` (a value not in the source), as opposed to a source NaN."""
    # Missing values arrive as a quiet NaN with the sign bit set (see MISSING); a NaN that came
    # from the source has its own bit pattern and counts as non-finite.
    return j.view(np.uint64) == MISSING_BITS


#: The NaN payload used for "not in the message"; distinct from NaNs a source sends.
MISSING_BITS = np.uint64(0xFFF8_0000_DEAD_BEEF)
MISSING = MISSING_BITS.view(np.float64)


def sort_dedupe(piece: Piece, counts: Counter[str]) -> Piece:
    """Sort by time (stable) and drop exact duplicate samples (same stamp, same values)."""
    order = np.argsort(piece.t_ns, kind="stable")
    if np.any(order[1:] < order[:-1]):
        counts["reordered"] += int(np.sum(order != np.arange(order.size)))
    piece = piece.take(order)
    t = piece.t_ns
    same = np.flatnonzero(t[1:] == t[:-1])
    if same.size == 0:
        return piece
    keep = np.ones(len(piece), dtype=bool)
    flat = piece.flat() if piece.sensors is None else np.hstack([piece.flat(), piece.sensors])
    base = piece.base
    # Groups of equal stamps are rare; compare rows within each group.
    starts = same[np.r_[True, np.diff(same) > 1]]
    for s in starts:
        e = s + 1
        while e < len(t) and t[e] == t[s]:
            e += 1
        kept: list[int] = []
        for i in range(s, e):
            dup = any(
                np.array_equal(flat[i], flat[k], equal_nan=True)
                and (base is None or np.array_equal(base[i], base[k], equal_nan=True))
                for k in kept
            )
            if dup:
                keep[i] = False
            else:
                kept.append(i)
        if len(kept) > 1:
            counts["duplicate_stamp_kept"] += len(kept) - 1
    counts["duplicates_dropped"] += int((~keep).sum())
    return piece.take(np.flatnonzero(keep))
