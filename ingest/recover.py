"""Recover the complete messages of cut-off bags: a sequential scan of the file's records.

A recorder killed mid-run (the robot fell, the battery died) leaves a ROS1 bag without its
index (index_pos 0, or an index past the end of the file) and an MCAP file without its summary
and footer. rosbags reads neither (it needs the ROS1 index and the MCAP footer), and the `mcap`
package's stream reader reads records in order but drops a chunk that is cut short, with every
message in it (with rosbags' writers a whole short bag is one chunk). This scan reads records in
file order, the records inside chunks too, and keeps every message whose bytes are complete,
also those at the start of a cut chunk (uncompressed, bz2 or lz4 in ROS1; uncompressed, zstd or
lz4 in MCAP). What follows the last complete message is reported as lost, in bytes, and for a
ROS2 folder whose metadata.yaml lists the message counts, in messages.

`open_recovered` gives a reader with rosbags' interface as `bag.BagRun` uses it: `connections`
(id, topic, msgtype, msgcount) and `messages(connections=...)` yielding (connection, log time
ns, raw bytes) in file order.
"""

from __future__ import annotations

import bz2
import mmap
import os
import struct
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import yaml

from trajcheck.ingest.errors import CorruptSourceError

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")


class RecoveredConnection(NamedTuple):
    """A topic found by the scan; msgcount is the number of its complete messages."""

    id: int
    topic: str
    msgtype: str
    msgcount: int


@dataclass
class _Message:
    conn: int
    log_ns: int
    raw: bytes


class _CutError(Exception):
    """The bytes end (or stop making sense) inside a record."""


def _need(buf: bytes | memoryview, at: int, n: int) -> None:
    if at + n > len(buf):
        raise _CutError


def _normalize(msgtype: str) -> str:
    """ROS1 `pkg/Name` as rosbags names it: `pkg/msg/Name`."""
    pkg, _, name = msgtype.rpartition("/")
    return msgtype if "/msg/" in msgtype or not pkg else f"{pkg}/msg/{name}"


# -- ROS1 ------------------------------------------------------------------------------------------
def _ros1_header(buf: bytes, at: int) -> tuple[dict[str, bytes], int]:
    """(fields, offset after) of the record header at `at`; _CutError when it does not fit."""
    _need(buf, at, 4)
    (size,) = _U32.unpack_from(buf, at)
    at += 4
    _need(buf, at, size)
    fields: dict[str, bytes] = {}
    end = at + size
    while at < end:
        if at + 4 > end:
            raise _CutError
        (flen,) = _U32.unpack_from(buf, at)
        at += 4
        if at + flen > end:
            raise _CutError
        name, sep, value = bytes(buf[at : at + flen]).partition(b"=")
        if not sep:
            raise _CutError
        fields[name.decode("ascii", "replace")] = value
        at += flen
    return fields, end


def _ros1_records(buf: bytes, at: int) -> Iterator[tuple[dict[str, bytes], bytes, int]]:
    """(header fields, data, offset after) of each complete record from `at`; stops at a cut."""
    while at < len(buf):
        try:
            fields, at2 = _ros1_header(buf, at)
            _need(buf, at2, 4)
            (dlen,) = _U32.unpack_from(buf, at2)
            _need(buf, at2 + 4, dlen)
        except _CutError:
            return
        end = at2 + 4 + dlen
        yield fields, buf[at2 + 4 : end], end
        at = end


def _decompress_prefix(compression: str, data: bytes) -> bytes:
    """As much of a (maybe cut) compressed chunk as decompresses."""
    if compression == "none" or compression == "":
        return data
    try:
        if compression == "bz2":
            return bz2.BZ2Decompressor().decompress(data)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.LZ4FrameDecompressor().decompress(data)
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
    except Exception:  # a damaged stream: nothing usable
        return b""
    return b""


class _Scan:
    """What a scan found: connections, messages (in file order) and how far it got."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.conns: dict[int, tuple[str, str]] = {}  # id -> (topic, msgtype)
        self.counts: Counter[int] = Counter()
        self.good_end = 0  # file offset after the last complete message (or header)
        self.size = 0
        self.partial_chunk = False


def _scan_ros1(buf: bytes, scan: _Scan, keep: frozenset[int] | None) -> Iterator[_Message]:
    """The complete messages of the connections `keep` (None: all) in `buf`, in file order;
    `scan` collects the connections, the counts and how far the bytes made sense."""
    if not buf[: len(ROS1_MAGIC)] == ROS1_MAGIC:
        raise CorruptSourceError(f"{scan.path.name} is not a ROS1 bag (no '#ROSBAG V2.0' line)")
    at = len(ROS1_MAGIC)
    scan.good_end = at
    while at < len(buf):
        try:
            fields, at2 = _ros1_header(buf, at)
            _need(buf, at2, 4)
            (dlen,) = _U32.unpack_from(buf, at2)
        except _CutError:
            break
        start, end = at2 + 4, at2 + 4 + dlen
        op = fields.get("op", b"\x00")[:1]
        cut = end > len(buf)
        if op == b"\x05":  # a chunk: its records, as far as they are complete
            data = _decompress_prefix(fields.get("compression", b"none").decode(), buf[start:end])
            uncompressed = fields.get("compression", b"none") in (b"none", b"")
            for f, d, inner_end in _ros1_records(data, 0):
                if (m := _take_ros1(scan, f, d, keep)) is not None:
                    yield m
                if uncompressed and f.get("op", b"")[:1] == b"\x02":
                    scan.good_end = start + inner_end
            if not uncompressed and not cut:
                scan.good_end = end
            scan.partial_chunk |= cut
        elif not cut:
            if (m := _take_ros1(scan, fields, buf[start:end], keep)) is not None:
                yield m
            if op in (b"\x02", b"\x03"):
                scan.good_end = end
        if cut:
            break
        at = end


def _take_ros1(
    scan: _Scan, fields: dict[str, bytes], data: bytes, keep: frozenset[int] | None
) -> _Message | None:
    """Record a connection, or count a message: the message when `keep` wants it."""
    op = fields.get("op", b"")[:1]
    try:
        if op == b"\x07":  # connection
            (cid,) = _U32.unpack_from(fields["conn"])
            inner, _ = _ros1_header(_U32.pack(len(data)) + data, 0)
            topic = fields.get("topic", inner.get("topic", b"")).decode()
            scan.conns.setdefault(cid, (topic, _normalize(inner["type"].decode())))
        elif op == b"\x02":  # message data
            (cid,) = _U32.unpack_from(fields["conn"])
            sec, nsec = struct.unpack_from("<II", fields["time"])
            scan.counts[cid] += 1
            if keep is None or cid in keep:
                return _Message(cid, sec * 1_000_000_000 + nsec, bytes(data))
    except (KeyError, struct.error, UnicodeDecodeError, _CutError):
        pass  # a damaged record: skipped (not counted)
    return None


# -- MCAP ------------------------------------------------------------------------------------------
def _string(buf: bytes, at: int) -> tuple[str, int]:
    _need(buf, at, 4)
    (n,) = _U32.unpack_from(buf, at)
    _need(buf, at + 4, n)
    return bytes(buf[at + 4 : at + 4 + n]).decode("utf-8", "replace"), at + 4 + n


def _mcap_records(buf: bytes, at: int) -> Iterator[tuple[int, bytes, int]]:
    """(opcode, content, offset after) of each complete record from `at`; stops at a cut."""
    while at + 9 <= len(buf):
        op = buf[at]
        (n,) = _U64.unpack_from(buf, at + 1)
        if at + 9 + n > len(buf):
            return
        yield op, buf[at + 9 : at + 9 + n], at + 9 + n
        at += 9 + n


def _scan_mcap(buf: bytes, scan: _Scan, keep: frozenset[int] | None) -> Iterator[_Message]:
    """As `_scan_ros1`, for an MCAP file."""
    if not buf[: len(MCAP_MAGIC)] == MCAP_MAGIC:
        raise CorruptSourceError(f"{scan.path.name} is not an MCAP file (bad magic)")
    schemas: dict[int, str] = {}
    at = len(MCAP_MAGIC)
    scan.good_end = at
    while at + 9 <= len(buf):
        op = buf[at]
        (n,) = _U64.unpack_from(buf, at + 1)
        start, end = at + 9, at + 9 + n
        cut = end > len(buf)
        content = buf[start:end]
        if op == 0x06:  # a chunk
            try:
                at2 = 8 + 8 + 8 + 4
                compression, at2 = _string(content, at2)
                _need(content, at2, 8)
                (rlen,) = _U64.unpack_from(content, at2)
                records = content[at2 + 8 : at2 + 8 + rlen]
            except _CutError:
                scan.partial_chunk = True
                break
            data = _decompress_prefix(compression, records)
            for iop, icontent, iend in _mcap_records(data, 0):
                is_msg, m = _take_mcap(scan, schemas, iop, icontent, keep)
                if m is not None:
                    yield m
                if is_msg and not compression:
                    scan.good_end = start + at2 + 8 + iend
            if compression and not cut:
                scan.good_end = end
            scan.partial_chunk |= cut
        elif op in (0x0F, 0x02):  # data end, footer: the summary is not needed
            scan.good_end = len(buf) if not cut else scan.good_end
            break
        elif not cut:
            _, m = _take_mcap(scan, schemas, op, content, keep)
            if m is not None:
                yield m
            if op in (0x01, 0x05):
                scan.good_end = end
        if cut:
            break
        at = end


def _take_mcap(
    scan: _Scan,
    schemas: dict[int, str],
    op: int,
    content: bytes,
    keep: frozenset[int] | None,
) -> tuple[bool, _Message | None]:
    """Record a schema or a channel, or count a message: (a message?, the message when `keep`
    wants it)."""
    try:
        if op == 0x03:  # schema
            (sid,) = struct.unpack_from("<H", content)
            name, _ = _string(content, 2)
            schemas[sid] = name
        elif op == 0x04:  # channel
            cid, sid = struct.unpack_from("<HH", content)
            topic, _ = _string(content, 4)
            scan.conns.setdefault(cid, (topic, schemas.get(sid, "")))
        elif op == 0x05:  # message
            cid, _seq, log_ns, _pub = struct.unpack_from("<HIQQ", content)
            scan.counts[cid] += 1
            wanted = keep is None or cid in keep
            return True, _Message(cid, log_ns, bytes(content[22:])) if wanted else None
    except (struct.error, _CutError):
        pass
    return False, None


# -- the reader ------------------------------------------------------------------------------------
class RecoveredBag:
    """A cut-off bag read by a sequential scan, with rosbags' reader interface (see module).

    files: the storage files in order (one for ROS1, the `.mcap` files of a ROS2 folder).
    metadata: the ROS2 folder's metadata.yaml, when readable: `expected` (message count per
        topic) and `custom` (its custom_data, e.g. the ground truth) come from it.
    """

    def __init__(
        self, files: list[Path], *, ros1: bool, metadata: BagMetadata | None = None
    ) -> None:
        self.files = files
        self.ros1 = ros1
        self.expected = metadata.counts if metadata is not None else {}
        self.custom = metadata.custom if metadata is not None else {}
        self.scans = [_Scan(f) for f in files]
        for scan in self.scans:  # the first pass: connections and counts, no message kept
            for _ in self._scan(scan, frozenset()):
                pass
        topics: dict[tuple[str, str], int] = {}
        counts: Counter[tuple[str, str]] = Counter()
        for scan in self.scans:
            for cid, key in scan.conns.items():
                topics.setdefault(key, len(topics))
                counts[key] += scan.counts[cid]
        self.connections = [
            RecoveredConnection(i, topic, msgtype, counts[(topic, msgtype)])
            for (topic, msgtype), i in topics.items()
        ]
        self._ids = topics
        if not any(c.msgcount for c in self.connections):
            raise CorruptSourceError("a sequential scan found no complete message")

    def _scan(self, scan: _Scan, keep: frozenset[int] | None) -> Iterator[_Message]:
        """The messages of one file, mapped into memory (the OS pages it, not the heap)."""
        try:
            with scan.path.open("rb") as fh:
                scan.size = os.fstat(fh.fileno()).st_size
                if scan.size == 0:
                    raise CorruptSourceError(f"{scan.path.name} is empty")
                with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
                    fresh = _Scan(scan.path)
                    yield from (_scan_ros1 if self.ros1 else _scan_mcap)(buf, fresh, keep)  # type: ignore[arg-type]
                    scan.conns, scan.counts = fresh.conns, fresh.counts
                    scan.good_end, scan.size = fresh.good_end, len(buf)
                    scan.partial_chunk = fresh.partial_chunk
        except OSError as err:
            raise CorruptSourceError(
                f"cannot read {scan.path.name}: {err.strerror or err}"
            ) from err

    def messages(
        self, connections: list[RecoveredConnection] | None = None
    ) -> Iterator[tuple[RecoveredConnection, int, bytes]]:
        """(connection, log time ns, raw bytes) of every complete message, in file order."""
        wanted = {c.id for c in connections} if connections is not None else None
        by_id = {c.id: c for c in self.connections}
        for scan in self.scans:
            local = {cid: self._ids[key] for cid, key in scan.conns.items()}
            keep = frozenset(cid for cid, g in local.items() if wanted is None or g in wanted)
            for m in self._scan(_Scan(scan.path), keep):
                if m.conn in local:
                    yield by_id[local[m.conn]], m.log_ns, m.raw

    def note(self, why: BaseException | str) -> str:
        """The run's note: that the bag was recovered, why, and how much was lost."""
        kept = sum(c.msgcount for c in self.connections)
        size = sum(s.size for s in self.scans)
        lost = sum(s.size - s.good_end for s in self.scans)
        reason = " ".join(str(why).split()) or type(why).__name__
        text = (
            f"recovered by a sequential scan ({reason}): {kept} complete messages read; "
            f"{lost} bytes ({100 * lost / max(size, 1):.1f} % of the file) after the last "
            "complete message lost"
        )
        if self.expected:
            listed = sum(self.expected.values())
            text += f"; metadata.yaml lists {listed} messages, {listed - kept} of them lost"
        return text

    def close(self) -> None:
        """Nothing to close: each scan reads its file at once."""


def open_recovered(
    files: list[Path], *, ros1: bool, metadata: BagMetadata | None = None
) -> RecoveredBag:
    """Scan `files` (see `RecoveredBag`); CorruptSourceError when no complete message is there."""
    return RecoveredBag(files, ros1=ros1, metadata=metadata)


def cut_short(path: Path) -> bool:
    """Whether the MCAP file `path` lacks its closing magic (a file cut short), so that a
    scan may recover it; a complete file that rosbags refuses is damaged otherwise."""
    try:
        with path.open("rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size < len(MCAP_MAGIC):
                return True
            fh.seek(size - len(MCAP_MAGIC))
            return fh.read() != MCAP_MAGIC
    except OSError:
        return False


class BagMetadata(NamedTuple):
    """What a ROS2 bag folder's metadata.yaml says: message count per topic, custom data."""

    counts: dict[str, int]
    custom: dict[str, str]


def read_metadata(bag: Path) -> BagMetadata | None:
    """The metadata.yaml of a ROS2 bag folder (None: no folder, no readable file)."""
    meta = bag / "metadata.yaml"
    if not meta.is_file():
        return None
    try:
        info = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        topics = info["topics_with_message_count"]
        counts = {str(t["topic_metadata"]["name"]): int(t["message_count"]) for t in topics}
        custom = info.get("custom_data") or {}
        return BagMetadata(counts, {str(k): str(v) for k, v in dict(custom).items()})
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return None
