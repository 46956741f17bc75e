"""Decode a batch of serialized JointState / Odometry messages at once, with numpy.

The per-message work left in Python is appending the raw bytes to a list. Messages of the
same length are stacked into one (G, L) byte matrix and their fields gathered column-wise:
stamps, the name strings (slot by slot; each slot's strings are hashed, grouped, checked
byte for byte and decoded once per distinct name), and the three float64 arrays. Every row
is validated (counts, string terminators, exact consumption of the message); a row that does
not fit goes to the scalar decoder in `rawdecode`, which itself falls back to rosbags.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from trajcheck.ingest.errors import DecodeError, LengthMismatchError
from trajcheck.ingest.rawdecode import JointStateDecoder, OdometryDecoder, SensorDecoder

#: Batches with fewer rows of one length go to the scalar decoder (numpy's per-call cost).
MIN_ROWS = 8
#: Longest name the vectorized path compares; longer names go to the scalar decoder.
MAX_NAME = 64
_MISSING_BITS = np.uint64(0xFFF8_0000_DEAD_BEEF)


@dataclass
class NameGroup:
    """Rows sharing one name count.

    rows: (G,) indices into the batch; vocab: the distinct names; name_idx: (G, n) into vocab;
    values: (G, n, 3) float64 position, velocity, effort; MISSING where a field was empty.
    """

    rows: np.ndarray
    vocab: list[str]
    name_idx: np.ndarray
    values: np.ndarray


@dataclass
class JointStateBatch:
    """A decoded batch. stamps: (K,) int64 ns (0 = unset); ok: (K,) decoded rows."""

    stamps: np.ndarray
    ok: np.ndarray
    groups: list[NameGroup]
    length_mismatch: int
    undecodable: int
    fallbacks: int


def _u32(A: np.ndarray, rows: np.ndarray, off: np.ndarray) -> np.ndarray:
    """(G,) little-endian uint32 of each row at its own byte offset."""
    flat = A.reshape(-1)
    p = rows.astype(np.int64) * A.shape[1] + off
    out = flat[p].astype(np.uint32)
    for k in (1, 2, 3):
        out |= flat[p + k].astype(np.uint32) << np.uint32(8 * k)
    return out


def _gather(A: np.ndarray, off: np.ndarray, width: int) -> np.ndarray:
    """(G, width) bytes of each row from its own offset (a slice when offsets agree)."""
    if off.size and off.min() == off.max() and int(off[0]) + width <= A.shape[1]:
        o = int(off[0])
        return A[:, o : o + width]
    flat = A.reshape(-1)
    p = np.arange(A.shape[0], dtype=np.int64)[:, None] * A.shape[1] + off[:, None]
    return flat[np.minimum(p + np.arange(width), flat.size - 1)]


#: MASK[k]: the low k bytes of a little-endian uint64 word.
_MASK = np.array([(1 << (8 * k)) - 1 for k in range(8)] + [2**64 - 1], dtype=np.uint64)
_WEIGHTS = np.uint64(0x9E3779B97F4A7C15) ** np.arange(1, MAX_NAME // 8 + 1, dtype=np.uint64)


class _Vocab:
    """Distinct name strings of a batch, keyed by a hash of their bytes, checked exactly."""

    def __init__(self) -> None:
        self.names: dict[str, int] = {}
        self.hashes = np.empty(0, np.uint64)  # sorted
        self.codes = np.empty(0, np.intp)
        self.rep = np.zeros((0, MAX_NAME // 8), np.uint64)  # words of each code's string
        self.rep_len = np.empty(0, np.int64)

    def lookup(
        self, h: np.ndarray, words: np.ndarray, strlen: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(codes (G,), exact (G,)) for strings given as masked words and lengths."""
        pos = np.minimum(np.searchsorted(self.hashes, h), max(self.hashes.size - 1, 0))
        hit = self.hashes[pos] == h if self.hashes.size else np.zeros(h.size, bool)
        if not hit.all():
            new, first = np.unique(h[~hit], return_index=True)
            rows = np.flatnonzero(~hit)[first]
            for hv, r in zip(new, rows, strict=True):
                text = words[r].tobytes()[: strlen[r]].decode("utf-8", "replace")
                code = self.names.setdefault(text, len(self.names))
                w = np.zeros(MAX_NAME // 8, np.uint64)
                w[: words.shape[1]] = words[r]
                self.rep = np.vstack([self.rep, w]) if code == len(self.rep) else self.rep
                self.rep_len = (
                    np.append(self.rep_len, strlen[r])
                    if code == len(self.rep_len)
                    else self.rep_len
                )
                at = np.searchsorted(self.hashes, hv)
                self.hashes = np.insert(self.hashes, at, hv)
                self.codes = np.insert(self.codes, at, code)
            pos = np.minimum(np.searchsorted(self.hashes, h), self.hashes.size - 1)
        codes = self.codes[pos]
        nw = words.shape[1]
        exact = (self.rep_len[codes] == strlen) & (words == self.rep[codes, :nw]).all(axis=1)
        return codes, exact


def _names(
    A: np.ndarray, off: np.ndarray, n: int, cdr: bool, good: np.ndarray, vocab: _Vocab
) -> tuple[np.ndarray, np.ndarray]:
    """(name_idx (G, n), offset after the names); clears `good` for rows that do not fit."""
    G, L = A.shape
    rows = np.arange(G)
    flat = A.reshape(-1)
    base = rows.astype(np.int64) * L
    idx = np.zeros((G, n), dtype=np.intp)
    for _ in range(n):
        if cdr:
            off = (off + 3) & ~3
        off = np.minimum(off, L - 4)
        ln = _u32(A, rows, off).astype(np.int64)
        off = off + 4
        strlen = ln - 1 if cdr else ln
        fits = (strlen >= 0) & (strlen <= MAX_NAME) & (off + ln <= L)
        if cdr:
            last = flat[base + np.clip(off + ln - 1, 0, L - 1)]
            fits &= (ln >= 1) & (last == 0)
        good &= fits
        strlen = np.where(fits, strlen, 0)
        nw = max((int(strlen.max()) + 7) // 8, 1)
        words = np.ascontiguousarray(_gather(A, off, 8 * nw)).view(np.uint64)
        words = words & _MASK[np.clip(strlen[:, None] - 8 * np.arange(nw), 0, 8)]
        h = (words * _WEIGHTS[:nw]).sum(axis=1, dtype=np.uint64) + strlen.astype(np.uint64)
        codes, exact = vocab.lookup(h, words, strlen)
        good &= exact  # a hash collision: leave those rows to the scalar decoder
        idx[:, _] = codes
        off = off + ln
    return idx, off


def _arrays(
    A: np.ndarray, off: np.ndarray, n: int, cdr: bool, good: np.ndarray, mismatch: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    G, L = A.shape
    rows = np.arange(G)
    fields = []
    for _ in range(3):
        if cdr:
            off = (off + 3) & ~3
        safe = np.minimum(off, L - 4)
        cnt = _u32(A, rows, safe).astype(np.int64)
        good &= off <= L - 4
        off = off + 4
        full = cnt == n
        mismatch |= good & ~full & (cnt != 0)
        good &= full | (cnt == 0)
        if cdr:
            off = np.where(full, ((off - 4 + 7) & ~7) + 4, off)
        end = off + np.where(full, 8 * n, 0)
        good &= end <= L
        take = full & good
        if take.all():  # the common case: every row carries this array
            fields.append(np.ascontiguousarray(_gather(A, off, 8 * n)).view("<f8"))
        else:
            field = np.empty((G, n))
            field.view(np.uint64)[:] = _MISSING_BITS
            sel = np.flatnonzero(take)
            if sel.size:
                data = _gather(A[sel], off[sel], 8 * n)
                field[sel] = np.ascontiguousarray(data).view("<f8")
            fields.append(field)
        off = end
    return np.stack(fields, axis=2), off


def decode_joint_states(raws: Sequence[bytes], scalar: JointStateDecoder) -> JointStateBatch:
    """Decode `raws` (serialized JointState messages, ROS1 or CDR as `scalar.cdr` says)."""
    K = len(raws)
    cdr = scalar.cdr
    stamps = np.zeros(K, dtype=np.int64)
    ok = np.zeros(K, dtype=bool)
    groups: list[NameGroup] = []
    lengths = np.fromiter((len(r) for r in raws), np.int64, K)
    leftover: list[int] = []
    mismatches = undecodable = 0
    for L in np.unique(lengths):
        rows = np.flatnonzero(lengths == L)
        if rows.size < MIN_ROWS or L < 24:
            leftover += rows.tolist()
            continue
        A = np.frombuffer(b"".join(raws[i] for i in rows), np.uint8).reshape(rows.size, int(L))
        good = np.ones(rows.size, dtype=bool)
        if cdr:
            good &= (A[:, 0] == 0) & (A[:, 1] == 1)
            head = np.ascontiguousarray(A[:, 4:16]).view("<u4")
            sec = head[:, 0].view(np.int32).astype(np.int64)
            off = ((16 + head[:, 2].astype(np.int64)) + 3) & ~3
        else:
            head = np.ascontiguousarray(A[:, 4:16]).view("<u4")
            sec = head[:, 0].astype(np.int64)
            off = 16 + head[:, 2].astype(np.int64)
        nsec = head[:, 1].astype(np.int64)
        good &= off <= L - 4
        off = np.minimum(off, L - 4)
        n_all = _u32(A, np.arange(rows.size), off).astype(np.int64)
        n = int(np.bincount(n_all[good].clip(0, 4096)).argmax()) if good.any() else 0
        good &= n_all == n
        if n == 0 or not good.any():
            leftover += rows.tolist()
            continue
        vocab = _Vocab()
        name_idx, off = _names(A, off + 4, n, cdr, good, vocab)
        mismatch = np.zeros(rows.size, dtype=bool)
        values, off = _arrays(A, off, n, cdr, good, mismatch)
        good &= (L - off >= 0) & (L - off < (4 if cdr else 1))
        leftover += rows[~good].tolist()
        sel = rows[good]
        stamps[sel] = (sec * 1_000_000_000 + nsec)[good]
        ok[sel] = True
        groups.append(NameGroup(sel, list(vocab.names), name_idx[good], values[good]))
    fallbacks = 0
    for i in sorted(leftover):
        fallbacks += 1
        try:
            s = scalar.decode(raws[i])
        except LengthMismatchError:
            mismatches += 1
            continue
        except DecodeError:
            undecodable += 1
            continue
        names = scalar.names[s.names_id]
        n = len(names)
        vals = np.empty((1, n, 3))
        vals.view(np.uint64)[:] = _MISSING_BITS
        for f, blob in enumerate((s.position, s.velocity, s.effort)):
            if blob:
                vals[0, :, f] = np.frombuffer(blob, "<f8")
        stamps[i] = s.stamp_ns
        ok[i] = True
        groups.append(NameGroup(np.array([i]), list(names), np.arange(n)[None, :], vals))
    scalar.reset()  # ids are per batch: the table does not grow with the bag
    return JointStateBatch(stamps, ok, groups, mismatches, undecodable, fallbacks)


def _decode_doubles(
    raws: Sequence[bytes],
    scalar: OdometryDecoder | SensorDecoder,
    n_doubles: int,
    picks: np.ndarray,
    offset_of: Callable[[bytes], int | None],
    fixed: Callable[[bytes], list[tuple[int, int]]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stamps (K,), values (K, len(picks)), ok (K,)) of messages that are a header, strings
    and then `n_doubles` float64s, of which `picks` are kept.

    offset_of(raw): where the doubles start in a message (None: not the fast layout); rows of
    one length whose byte ranges `fixed(row 0)` (the string lengths before the doubles) equal
    row 0's hold them at that offset in every row and are gathered at once, the rest go to
    `scalar` one by one.
    """
    K = len(raws)
    stamps = np.zeros(K, dtype=np.int64)
    values = np.full((K, picks.size), np.nan)
    ok = np.zeros(K, dtype=bool)
    lengths = np.fromiter((len(r) for r in raws), np.int64, K)
    leftover: list[int] = []
    for L in np.unique(lengths):
        rows = np.flatnonzero(lengths == L)
        o = offset_of(raws[rows[0]]) if rows.size >= MIN_ROWS else None
        if o is None:
            leftover += rows.tolist()
            continue
        A = np.frombuffer(b"".join(raws[i] for i in rows), np.uint8).reshape(rows.size, int(L))
        good = np.ones(rows.size, dtype=bool)
        for a, b in [(0, 2), (12, 16), *fixed(raws[rows[0]])]:  # encapsulation, frame_id length
            good &= (A[:, a:b] == A[0, a:b]).all(axis=1)
        head = np.ascontiguousarray(A[:, 4:12]).view("<u4")
        sec = head[:, 0].view(np.int32) if scalar.cdr else head[:, 0]
        flat = np.ascontiguousarray(A[:, o : o + 8 * n_doubles]).view("<f8")
        sel = rows[good]
        stamps[sel] = (sec.astype(np.int64) * 1_000_000_000 + head[:, 1].astype(np.int64))[good]
        values[sel] = flat[:, picks][good]
        ok[sel] = True
        leftover += rows[~good].tolist()
    for i in leftover:
        try:
            sample = scalar.decode(raws[i])
        except DecodeError:
            continue
        stamps[i], values[i], ok[i] = sample.stamp_ns, sample.values, True
    return stamps, values, ok


#: Odometry doubles kept of the 85: pose (7) and twist (6), covariances skipped.
_ODOM_PICKS = np.r_[0:7, 43:49]


def decode_odometry(
    raws: Sequence[bytes], scalar: OdometryDecoder
) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (K,) int64 ns, values (K, 13)) of the rows that decode; see OdometrySample."""

    def child(raw: bytes) -> list[tuple[int, int]]:  # the child_frame_id length
        c = scalar.child_length_offset(raw)
        return [(c, c + 4)]

    stamps, values, ok = _decode_doubles(raws, scalar, 85, _ODOM_PICKS, scalar.offset, child)
    return stamps[ok], values[ok]


def decode_sensors(
    raws: Sequence[bytes], scalar: SensorDecoder
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stamps (K,) int64 ns, values (K, F), ok (K,) bool) of WrenchStamped / Imu messages;
    rows that decode by neither path have ok False."""

    def offset(raw: bytes) -> int | None:
        try:
            return scalar.offset(raw)
        except (ValueError, struct.error):
            return None

    return _decode_doubles(raws, scalar, scalar.n_doubles, scalar.picks, offset, lambda r: [])
