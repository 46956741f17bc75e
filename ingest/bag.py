"""Stream one ROS1 or ROS2 bag into pieces of decoded samples.

Messages are read one at a time from rosbags' low-level readers and decoded by the fast path
in `rawdecode`; a piece (a few thousand samples, as numpy arrays) is handed on as soon as it
is full, so memory does not grow with the bag. Timestamps are header.stamp, or the log time
where the stamp is zero. The base pose comes from a nav_msgs/Odometry topic with the same
stamps, and the ground truth from `/trajcheck/ground_truth` or the ROS2 metadata.
"""

from __future__ import annotations

import contextlib
from collections import Counter
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2
from rosbags.typesys import Stores, get_typestore

from trajcheck.ingest.batchdecode import decode_joint_states, decode_odometry, decode_sensors
from trajcheck.ingest.channels import Piece
from trajcheck.ingest.clean import MISSING
from trajcheck.ingest.errors import (
    CorruptSourceError,
    DecodeError,
    MissingTopicError,
    NoJointStateError,
)
from trajcheck.ingest.profiles import RobotProfile, resolve_profile
from trajcheck.ingest.rawdecode import (
    JOINT_STATE_TYPES,
    ODOMETRY_TYPES,
    STRING_TYPES,
    JointStateDecoder,
    OdometryDecoder,
    SensorDecoder,
    decode_string,
)
from trajcheck.ingest.recover import RecoveredBag, cut_short, open_recovered, read_metadata
from trajcheck.ingest.sensors import SENSOR_GROUPS, SensorGroup, SensorTrack, sensor_group
from trajcheck.ingest.sources import ROS1, ROS2_MCAP, Source

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

JOINT_TOPIC = "/joint_states"
ODOM_TOPIC = "/base/odom"
TRUTH_TOPIC = "/trajcheck/ground_truth"
TRUTH_KEY = "trajcheck.truth"

#: Newest samples held back from a full piece for the next one: stamps arrive slightly out of
#: order, and the odometry message with the same stamp may be logged just after.
LOOKAHEAD = 64


def _pick(conns: list[Connection], types: frozenset[str], topic: str) -> Connection | None:
    found = [c for c in conns if c.msgtype in types]
    if not found:
        return None
    named = [c for c in found if c.topic == topic]
    return (named or sorted(found, key=lambda c: -c.msgcount))[0]


@dataclass(frozen=True)
class BagTopics:
    """The topics a bag's run is read from; None (or a sensor not named) = detect.

    joint: the sensor_msgs/JointState topic (detected: `/joint_states`, else the JointState
        topic with the most messages). odom: the nav_msgs/Odometry topic (detected:
        `/base/odom`, else the one with the most messages). sensors: sensor prefix (l_foot,
        r_foot, imu) -> topic (detected: the sensor contract's topics, `sensors.SENSOR_GROUPS`).
    A topic named here that a bag lacks, or with another message type, fails that bag.
    """

    joint: str | None = None
    odom: str | None = None
    sensors: Mapping[str, str] = field(default_factory=dict)


class _Topics(NamedTuple):
    """What a bag reader takes: the chosen topics and, per connection id, its kind."""

    joint_states: Connection
    odometry: Connection | None
    kinds: dict[int, str]  # connection id -> "js", "odom", "truth" or a sensor's prefix
    wanted: list[Connection]
    sensors: dict[str, Connection]  # sensor prefix -> its connection (SENSOR_GROUPS order)


class BagRun:
    """One bag as a run: `pieces()` yields its samples; the attributes describe it after.

    profile: the robot profile named by the caller, or None to detect it from the names.
    max_stamp_skew_s: a message whose (log time - stamp) differs from the bag's typical
        logging delay by more than this is dropped as damaged (a flipped bit in the stamp).
    """

    def __init__(
        self,
        source: Source,
        *,
        profile: RobotProfile | None = None,
        rows_per_piece: int = 16384,
        max_stamp_skew_s: float = 2.0,
        topics: BagTopics | None = None,
        recover: bool = True,
    ) -> None:
        self.source = source
        self.topics = topics or BagTopics()
        self.recover = recover
        self.profile = profile
        self.rows_per_piece = rows_per_piece
        self.max_skew_ns = int(max_stamp_skew_s * 1e9)
        self.dropped: Counter[str] = Counter()
        self.stamps: Counter[str] = Counter()
        self.notes: list[str] = [] if source.note is None else [source.note]
        self.truth: str | None = None
        self.truth_origin: str | None = None
        self.has_base = False
        self._skew_ref: int | None = None
        self.skipped_names = 0  # messages that carried names outside the profile
        self.fallbacks = 0  # messages the batch decoder left to the scalar one
        self._held = Piece(np.empty(0, np.int64), np.empty((0, 0, 3)))
        self._odom_t = np.empty(0, np.int64)
        self._odom_v = np.empty((0, 13))
        self.tracks: dict[str, SensorTrack] = {}  # sensor prefix -> its buffered samples
        self._sensor_raw: dict[str, tuple[list[bytes], list[int]]] = {}
        self._sensor_dec: dict[str, SensorDecoder] = {}

    @property
    def sensor_channels(self) -> list[str]:
        """The run's sensor channels in lake order (known once the first piece is out)."""
        return [c for track in self.tracks.values() for c in track.group.channels]

    # -- reading --------------------------------------------------------------------------------
    def _fail(self, what: str, err: BaseException) -> CorruptSourceError:
        detail = str(err) or type(err).__name__
        return CorruptSourceError(f"{self.source.path}: {what}: {detail}")

    def pieces(self) -> Iterator[Piece]:
        """Decoded pieces of the run, in bag order (each piece not yet sorted)."""
        is1 = self.source.format == ROS1
        try:
            reader = Reader1(self.source.path) if is1 else Reader2(self.source.path)
            reader.open()
        except Exception as err:  # rosbags raises many kinds on damaged files
            reader = self._recovered(err, is1)
        try:
            yield from self._read(reader, is1)
        finally:
            with contextlib.suppress(Exception):  # a damaged reader must not hide the real error
                reader.close()

    def _recovered(self, err: Exception, is1: bool) -> RecoveredBag:
        """The bag read by a sequential scan (`recover`), for a ROS1 bag or an MCAP file cut
        short (no closing magic) that rosbags cannot open; the open error where recovery is
        off, does not apply (a bad metadata.yaml, a complete MCAP file) or finds no message."""
        storage = [p for p in self.source.content if p.suffix in (".bag", ".mcap")]
        cut = self.source.format == ROS1 or any(cut_short(p) for p in storage)
        if not (self.recover and cut and storage and self.source.format in (ROS1, ROS2_MCAP)):
            raise self._fail("cannot open the bag", err) from err
        try:
            reader = open_recovered(storage, ros1=is1, metadata=read_metadata(self.source.path))
        except CorruptSourceError as scan_err:
            detail = str(err) or type(err).__name__
            raise CorruptSourceError(
                f"{self.source.path}: cannot open the bag: {detail}; no complete message to "
                f"recover ({scan_err})"
            ) from err
        self.notes.append(reader.note(err))
        return reader

    def _topics(self, reader: Reader1 | Reader2 | RecoveredBag, is1: bool) -> _Topics:
        """The connections to read; notes the JointState topics left out and ROS2 metadata truth."""
        conns = list(reader.connections)
        chosen = self.topics
        js = (
            _pick(conns, JOINT_STATE_TYPES, JOINT_TOPIC)
            if chosen.joint is None
            else self._named(conns, chosen.joint, JOINT_STATE_TYPES, "--joint-topic")
        )
        if js is None:
            listing = ", ".join(f"{c.topic} ({c.msgtype})" for c in conns) or "none"
            raise NoJointStateError(
                f"{self.source.path}: no sensor_msgs/JointState topic; topics: {listing}"
            )
        others = sorted({c.topic for c in conns if c.msgtype in JOINT_STATE_TYPES} - {js.topic})
        if others:
            self.notes.append(f"JointState topic {js.topic} used; ignored {others}")
        odom = (
            _pick(conns, ODOMETRY_TYPES, ODOM_TOPIC)
            if chosen.odom is None
            else self._named(conns, chosen.odom, ODOMETRY_TYPES, "--odom-topic")
        )
        truth = next(
            (c for c in conns if c.topic == TRUTH_TOPIC and c.msgtype in STRING_TYPES), None
        )
        if not is1:
            storage = getattr(reader, "storage", None)  # none on a recovered bag
            custom = getattr(getattr(storage, "metadata", None), "custom", None) or getattr(
                reader, "custom", None
            )
            if isinstance(custom, dict) and isinstance(custom.get(TRUTH_KEY), str):
                self.truth, self.truth_origin = custom[TRUTH_KEY], "ros2 metadata custom_data"
        # A ROS1 bag has one connection per publisher: take every one on the chosen topics.
        sensors = {g.prefix: c for g in SENSOR_GROUPS if (c := self._sensor(conns, g))}
        kinds: dict[int, str] = {}
        chosen_kinds = [
            (js, "js"),
            (odom, "odom"),
            (truth, "truth"),
            *((c, prefix) for prefix, c in sensors.items()),
        ]
        for chosen, kind in chosen_kinds:
            if chosen is not None:
                for c in conns:
                    if c.topic == chosen.topic and c.msgtype == chosen.msgtype:
                        kinds[c.id] = kind
        return _Topics(js, odom, kinds, [c for c in conns if c.id in kinds], sensors)

    def _sensor(self, conns: list[Connection], group: SensorGroup) -> Connection | None:
        """The connection of one sensor: the topic named for it, else its contract topic with
        a matching message type (None when the bag has none)."""
        named = self.topics.sensors.get(group.prefix)
        if named is not None:
            option = "--imu-topic" if group.prefix == "imu" else f"--wrench-topic {group.prefix}="
            return self._named(conns, named, group.msgtypes, option)
        return next(
            (c for c in conns if c.topic == group.topic and c.msgtype in group.msgtypes), None
        )

    def _named(
        self, conns: list[Connection], topic: str, types: frozenset[str], option: str
    ) -> Connection:
        """The connection of a topic the user named; MissingTopicError naming the bag, the
        option and the topics there when it is absent or of another type."""
        found = [c for c in conns if c.topic == topic]
        if not found:
            listing = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in conns})) or "none"
            raise MissingTopicError(
                f"{self.source.path}: no topic {topic} ({option}); topics: {listing}"
            )
        typed = [c for c in found if c.msgtype in types]
        if not typed:
            want = " or ".join(sorted(t for t in types if "/msg/" in t))
            raise MissingTopicError(
                f"{self.source.path}: topic {topic} ({option}) is {found[0].msgtype}, not {want}"
            )
        return max(typed, key=lambda c: c.msgcount)

    def _read(self, reader: Reader1 | Reader2 | RecoveredBag, is1: bool) -> Iterator[Piece]:
        typestore = get_typestore(Stores.ROS1_NOETIC if is1 else Stores.ROS2_HUMBLE)
        topics = self._topics(reader, is1)
        js, odom = topics.joint_states, topics.odometry
        self.has_base = odom is not None
        cdr = not is1
        jdec = JointStateDecoder(cdr=cdr, typestore=typestore, msgtype=js.msgtype)
        odec = (
            None
            if odom is None
            else OdometryDecoder(cdr=cdr, typestore=typestore, msgtype=odom.msgtype)
        )
        sdec = {
            prefix: SensorDecoder(cdr=cdr, typestore=typestore, msgtype=c.msgtype)
            for prefix, c in topics.sensors.items()
        }
        self.tracks = {prefix: SensorTrack(sensor_group(prefix)) for prefix in topics.sensors}
        expected = sum(c.msgcount for c in topics.wanted if topics.kinds[c.id] == "js")
        js_raw: list[bytes] = []
        js_log: list[int] = []
        od_raw: list[bytes] = []
        sensor_raw: dict[str, tuple[list[bytes], list[int]]] = {p: ([], []) for p in sdec}
        self._sensor_raw, self._sensor_dec = sensor_raw, sdec
        n_read = n_js = 0
        try:
            for conn, log_ns, raw in reader.messages(connections=topics.wanted):
                n_read += 1
                kind = topics.kinds.get(conn.id)
                if kind == "js":
                    n_js += 1
                    js_raw.append(raw)
                    js_log.append(log_ns)
                    if len(js_raw) >= self.rows_per_piece:
                        piece = self._flush(js_raw, js_log, od_raw, jdec, odec, final=False)
                        js_raw, js_log, od_raw = [], [], []
                        if len(piece):
                            yield piece
                elif kind == "odom":
                    od_raw.append(raw)
                elif kind in sensor_raw:
                    sensor_raw[kind][0].append(raw)
                    sensor_raw[kind][1].append(log_ns)
                elif kind == "truth":
                    self._take_truth(raw, cdr, typestore, conn.msgtype)
        except Exception as err:
            # Damaged bags raise rosbags' ReaderError but also plain KeyError,
            # UnicodeDecodeError, OverflowError, struct.error, sqlite3.DatabaseError, ...
            raise self._fail(f"cannot read message {n_read + 1}", err) from err
        if expected and n_js != expected:
            # rosbags skips some damaged chunks without a word; the index still counts them.
            raise CorruptSourceError(
                f"{self.source.path}: {js.topic}: read {n_js} of the {expected} messages "
                "the bag's index lists; the file is damaged"
            )
        piece = self._flush(js_raw, js_log, od_raw, jdec, odec, final=True)
        if len(piece):
            yield piece
        self._check_decoded(js, jdec)

    def _take_sensors(self) -> None:
        """Decode the buffered sensor messages into their tracks; empties the buffers.

        A stamp that disagrees with the log time as a joint state's would (see `_skew_ok`)
        drops the message; a zero stamp takes the log time."""
        for prefix, (msgs, logs) in self._sensor_raw.items():
            if not msgs:
                continue
            stamps, values, ok = decode_sensors(msgs, self._sensor_dec[prefix])
            log = np.asarray(logs, dtype=np.int64)
            self.dropped[f"{prefix}_undecodable"] += int((~ok).sum())
            unstamped = stamps == 0
            t_ns = np.where(unstamped, log, stamps)
            if self._skew_ref is not None:  # the recorder's usual delay, from the joint states
                skewed = (
                    ok & ~unstamped & (np.abs(log - stamps - self._skew_ref) > self.max_skew_ns)
                )
                self.dropped[f"{prefix}_stamp_inconsistent_with_log_time"] += int(skewed.sum())
                ok &= ~skewed
            self.tracks[prefix].add(t_ns[ok], values[ok], self.dropped)
            msgs.clear()
            logs.clear()

    def _check_decoded(self, js: Connection, jdec: JointStateDecoder) -> None:
        """Notes on how the messages were decoded; NoJointStateError when none was valid."""
        if jdec.fallbacks:
            self.notes.append(f"{jdec.fallbacks} JointState messages decoded by rosbags")
        if self.fallbacks:
            self.notes.append(f"{self.fallbacks} JointState messages decoded one by one")
        if self.skipped_names:
            self.notes.append(
                f"{self.skipped_names} messages carried joint names outside the profile "
                f"{self.profile.name if self.profile else ''}; those values were skipped"
            )
        if self.profile is None:
            raise NoJointStateError(
                f"{self.source.path}: topic {js.topic} has no valid JointState message"
                + (f" ({dict(self.dropped)})" if self.dropped else "")
            )

    def _take_truth(self, raw: bytes, cdr: bool, typestore, msgtype: str) -> None:  # type: ignore[no-untyped-def]
        try:
            text = decode_string(raw, cdr=cdr, typestore=typestore, msgtype=msgtype)
        except DecodeError as err:
            self.notes.append(f"ground-truth message undecodable: {err}")
            return
        if self.truth is not None and self.truth != text:
            self.notes.append(f"ground truth from {TRUTH_TOPIC} differs from {self.truth_origin}")
        self.truth, self.truth_origin = text, TRUTH_TOPIC

    # -- decoding a batch ---------------------------------------------------------------------
    def _flush(
        self,
        js_raw: list[bytes],
        js_log: list[int],
        od_raw: list[bytes],
        jdec: JointStateDecoder,
        odec: OdometryDecoder | None,
        *,
        final: bool,
    ) -> Piece:
        """Decode the buffered messages; hand on what no later message is likely to precede.

        Stamps arrive a little out of order (jittered logging delays); samples not older than
        the latest LOOKAHEAD arrivals are held back for the next piece, so consecutive pieces
        rarely overlap in time. Far-out-of-order stamps still come out right: the writer
        merges pieces whose time ranges overlap.
        """
        new = self._decode(js_raw, js_log, jdec)
        self._take_sensors()  # after the joint states: they set the usual logging delay
        if odec is not None and od_raw:
            t, v = decode_odometry(od_raw, odec)
            self.dropped["odometry_undecodable"] += len(od_raw) - t.size
            self._odom_t = np.concatenate([self._odom_t, t])
            self._odom_v = np.concatenate([self._odom_v, v])
        pending = _concat(self._held, new)
        if final or len(pending) <= LOOKAHEAD:
            emit = np.ones(len(pending), dtype=bool) if final else np.zeros(len(pending), bool)
        else:
            emit = pending.t_ns < pending.t_ns[-LOOKAHEAD:].min()
            if self.tracks:  # a sample waits for the sensor samples after it
                emit &= pending.t_ns <= min(tr.latest or -1 for tr in self.tracks.values())
            if emit.sum() < len(pending) // 2:  # badly shuffled: bound the buffer instead
                emit = np.arange(len(pending)) < len(pending) - LOOKAHEAD
        out = pending.take(np.flatnonzero(emit))
        self._held = pending.take(np.flatnonzero(~emit))
        if self.tracks:
            out.sensors = np.hstack([tr.align(out.t_ns) for tr in self.tracks.values()])
            # Keep what a later sample may still be aligned to (a second of margin).
            oldest = self._held.t_ns.min() if len(self._held) else out.t_ns.max(initial=0)
            for tr in self.tracks.values():
                tr.trim(int(oldest) - 1_000_000_000)
        if self.has_base:
            out.base = self._join_odom(out.t_ns)
            # Keep only odometry a held-back sample could still match: a window, not the bag.
            lo = self._held.t_ns.min() - 1_000_000_000 if len(self._held) else None
            keep = self._odom_t >= lo if lo is not None else np.zeros(self._odom_t.size, bool)
            self._odom_t, self._odom_v = self._odom_t[keep], self._odom_v[keep]
        return out

    def _decode(self, raws: list[bytes], logs: list[int], jdec: JointStateDecoder) -> Piece:
        if not raws:
            J = 0 if self.profile is None else len(self.profile.joint_names)
            return Piece(np.empty(0, np.int64), np.empty((0, J, 3)))
        batch = decode_joint_states(raws, jdec)
        self.dropped["length_mismatch"] += batch.length_mismatch
        self.dropped["undecodable"] += batch.undecodable
        self.fallbacks += batch.fallbacks
        if not batch.groups:
            J = 0 if self.profile is None else len(self.profile.joint_names)
            return Piece(np.empty(0, np.int64), np.empty((0, J, 3)))
        first = min(batch.groups, key=lambda g: int(g.rows[0]))
        profile = self._resolve_profile(tuple(first.vocab[i] for i in first.name_idx[0]))
        J = len(profile.joint_names)
        K = len(raws)
        log = np.asarray(logs, dtype=np.int64)
        unstamped = batch.stamps == 0
        t_ns = np.where(unstamped, log, batch.stamps)
        valid = batch.ok & self._skew_ok(batch.stamps, log, unstamped | ~batch.ok)
        self.stamps["log_time"] += int((unstamped & valid).sum())
        self.stamps["header.stamp"] += int((~unstamped & valid).sum())
        lookup = profile.index_map()
        joints = np.full((K, J + 1, 3), MISSING)  # column J collects names outside the profile
        for g in batch.groups:
            cols = np.asarray([lookup.get(v, J) for v in g.vocab], dtype=np.intp)[g.name_idx]
            srt = np.sort(cols, axis=1)
            dup = ((srt[:, 1:] == srt[:, :-1]) & (srt[:, 1:] < J)).any(axis=1)
            self.dropped["duplicate_joint_name"] += int((dup & valid[g.rows]).sum())
            valid[g.rows[dup]] = False
            self.skipped_names += int(((cols == J).any(axis=1) & valid[g.rows]).sum())
            joints[g.rows[:, None], cols] = g.values
        keep = np.flatnonzero(valid)
        return Piece(t_ns[keep], joints[keep, :J])

    def _resolve_profile(self, names: tuple[str, ...]) -> RobotProfile:
        self.profile = resolve_profile(self.profile, names, self.notes)
        return self.profile

    def _skew_ok(self, stamps: np.ndarray, log: np.ndarray, unstamped: np.ndarray) -> np.ndarray:
        offset = log - stamps
        stamped = ~unstamped
        if self._skew_ref is None and stamped.any():
            self._skew_ref = int(np.median(offset[stamped][:256]))
        if self._skew_ref is None:
            return np.ones(stamps.size, dtype=bool)
        ok = unstamped | (np.abs(offset - self._skew_ref) <= self.max_skew_ns)
        self.dropped["stamp_inconsistent_with_log_time"] += int((~ok).sum())
        return ok

    def _join_odom(self, t_ns: np.ndarray) -> np.ndarray:
        base = np.full((t_ns.size, 13), np.nan)
        if not self._odom_t.size:
            return base
        order = np.argsort(self._odom_t, kind="stable")
        ot = self._odom_t[order]
        pos = np.clip(np.searchsorted(ot, t_ns), 0, ot.size - 1)
        hit = ot[pos] == t_ns  # the same stamp, never the nearest one: nothing is invented
        base[hit] = self._odom_v[order][pos[hit]]
        return base


def _concat(a: Piece, b: Piece) -> Piece:
    if len(a) == 0:
        return b
    if len(b) == 0:
        return a
    return Piece(np.concatenate([a.t_ns, b.t_ns]), np.concatenate([a.joints, b.joints]))
