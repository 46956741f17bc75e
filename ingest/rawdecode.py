"""Decode JointState and Odometry straight from serialized bytes (ROS1 and CDR).

rosbags' `deserialize` builds Python objects field by field; ingest only needs the stamp, the
names and three float64 arrays, which sit at offsets the wire format fixes. These decoders
read them with `struct` and `numpy.frombuffer`, check that the parse consumed the message
exactly, and fall back to rosbags' own deserializer for anything that does not match (big-endian
CDR, other padding conventions), so a fast-path miss costs speed, never correctness.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING, Generic, NamedTuple, TypeVar

import numpy as np

from trajcheck.ingest.errors import DecodeError, LengthMismatchError
from trajcheck.ingest.sensors import IMU_TYPES

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

JOINT_STATE_TYPES = frozenset({"sensor_msgs/msg/JointState", "sensor_msgs/JointState"})
ODOMETRY_TYPES = frozenset({"nav_msgs/msg/Odometry", "nav_msgs/Odometry"})
STRING_TYPES = frozenset({"std_msgs/msg/String", "std_msgs/String"})

_U32 = struct.Struct("<I")
_I32U32 = struct.Struct("<iI")
_ROS1_HEADER = struct.Struct("<IIII")  # seq, sec, nsec, len(frame_id)
_CDR_LE = b"\x00\x01"


def _header(raw: bytes, cdr: bool) -> tuple[int, int]:
    """(header.stamp in ns, offset of the first u32 field after the header) of a message.

    ROS1: seq, sec, nsec, then frame_id. Little-endian CDR: 4 bytes of encapsulation, sec, nsec,
    frame_id (with its NUL), then padding to 4 bytes. ValueError for any other CDR.
    """
    if cdr:
        if raw[:2] != _CDR_LE:
            raise ValueError("not little-endian CDR")
        sec, nsec = _I32U32.unpack_from(raw, 4)
        (flen,) = _U32.unpack_from(raw, 12)
        return sec * 1_000_000_000 + nsec, (16 + flen + 3) & ~3
    _, sec, nsec, flen = _ROS1_HEADER.unpack_from(raw, 0)
    return sec * 1_000_000_000 + nsec, 16 + flen


#: What a `MessageDecoder` gives for one message.
Sample = TypeVar("Sample")


class JointStateSample(NamedTuple):
    """One decoded JointState message.

    stamp_ns: header.stamp in ns (0 when the stamp is unset).
    names_id: index into `JointStateDecoder.names` (the message's name tuple).
    position, velocity, effort: raw little-endian float64 bytes, 8 * len(names) or empty.
    """

    stamp_ns: int
    names_id: int
    position: bytes
    velocity: bytes
    effort: bytes


class OdometrySample(NamedTuple):
    """One decoded Odometry message.

    stamp_ns: header.stamp in ns.
    values: (13,) float64: position xyz (m), orientation xyzw, twist linear xyz (m/s) and
        angular xyz (rad/s), the twist in the child frame as REP 105 says.
    """

    stamp_ns: int
    values: np.ndarray


class MessageDecoder(Generic[Sample]):
    """Decoder of one connection's messages: a fast path over the wire bytes, and rosbags'
    deserializer for any message the fast path cannot read (counted in `fallbacks`).

    cdr: ROS2 (CDR) rather than ROS1 serialization; typestore, msgtype: for rosbags.
    Subclasses give `_fast` and `_slow`; `_fast` raises one of FAST_MISSES when the message
    does not have the layout it reads.
    """

    FAST_MISSES: tuple[type[Exception], ...] = (struct.error, ValueError)

    def __init__(self, *, cdr: bool, typestore: Typestore, msgtype: str) -> None:
        self.cdr = cdr
        self.fallbacks = 0  # messages the fast path handed to rosbags
        self._typestore = typestore
        self._msgtype = msgtype

    def decode(self, raw: bytes | memoryview) -> Sample:
        """Decode one serialized message; DecodeError when neither path can."""
        raw = bytes(raw)
        try:
            return self._fast(raw)
        except self.FAST_MISSES:
            self.fallbacks += 1
            return self._slow(raw)

    def _fast(self, raw: bytes) -> Sample:
        raise NotImplementedError

    def _slow(self, raw: bytes) -> Sample:
        raise NotImplementedError


class JointStateDecoder(MessageDecoder[JointStateSample]):
    """Stateful decoder of one connection's JointState messages.

    Distinct name lists are kept in `names` and each message refers to its list by index, so
    that the caller maps names to columns once per distinct order, not once per message.
    """

    FAST_MISSES = (struct.error, IndexError, ValueError, UnicodeDecodeError)

    def __init__(self, *, cdr: bool, typestore: Typestore, msgtype: str) -> None:
        super().__init__(cdr=cdr, typestore=typestore, msgtype=msgtype)
        self.names: list[tuple[str, ...]] = []
        self._ids: dict[tuple[str, ...], int] = {}
        self._block_cache: dict[bytes, int] = {}
        self._block_len: dict[int, int] = {}

    def reset(self) -> None:
        """Forget the name lists seen so far (ids restart at 0); bounds memory per batch."""
        self.names.clear()
        self._ids.clear()
        self._block_cache.clear()
        self._block_len.clear()

    def _names_id(self, names: tuple[str, ...]) -> int:
        i = self._ids.get(names)
        if i is None:
            i = self._ids[names] = len(self.names)
            self.names.append(names)
        return i

    def _names(self, raw: bytes, o: int, n: int, pad4: bool) -> tuple[int, int]:
        """(names_id, offset after the name block) for the n strings starting at o."""
        size = self._block_len.get(n)
        if size is not None:
            hit = self._block_cache.get(raw[o : o + size])
            if hit is not None:
                return hit, o + size
        start = o
        names = []
        for _ in range(n):
            if pad4:
                o = (o + 3) & ~3
            (length,) = _U32.unpack_from(raw, o)
            o += 4
            end = o + length
            if end > len(raw):
                raise ValueError("string runs past the message")
            if pad4:  # CDR strings carry their terminating NUL in the length
                if length == 0 or raw[end - 1] != 0:
                    raise ValueError("CDR string without NUL")
                names.append(raw[o : end - 1].decode())
            else:
                names.append(raw[o:end].decode())
            o = end
        nid = self._names_id(tuple(names))
        if len(self._block_cache) > 4096:  # bounded: a recorder may shuffle every message
            self._block_cache.clear()
        self._block_len[n] = o - start
        self._block_cache[raw[start:o]] = nid
        return nid, o

    @staticmethod
    def _array(raw: bytes, o: int, n: int, cdr: bool) -> tuple[bytes, int]:
        if cdr:
            o = (o + 3) & ~3
        (count,) = _U32.unpack_from(raw, o)
        o += 4
        if count == 0:
            return b"", o
        if count != n:
            raise LengthMismatchError(f"array of length {count} for {n} names")
        if cdr:
            o = ((o - 4 + 7) & ~7) + 4  # CDR aligns to 8 relative to the data after the header
        end = o + 8 * count
        if end > len(raw):
            raise ValueError("array runs past the message")
        return raw[o:end], end

    def _fast(self, raw: bytes) -> JointStateSample:
        cdr = self.cdr
        stamp, o = _header(raw, cdr)
        (n,) = _U32.unpack_from(raw, o)
        nid, o = self._names(raw, o + 4, n, pad4=cdr)
        pos, o = self._array(raw, o, n, cdr)
        vel, o = self._array(raw, o, n, cdr)
        eff, o = self._array(raw, o, n, cdr)
        if not 0 <= len(raw) - o < (4 if cdr else 1):  # CDR may pad the end to 4 bytes
            raise ValueError("trailing bytes")
        return JointStateSample(stamp, nid, pos, vel, eff)

    def _slow(self, raw: bytes) -> JointStateSample:
        msg = _deserialize(self._typestore, raw, self._msgtype, self.cdr)
        try:
            names = tuple(str(x) for x in msg.name)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            arrays = [np.asarray(a, dtype="<f8") for a in (msg.position, msg.velocity, msg.effort)]
        except (AttributeError, TypeError, ValueError) as err:
            raise DecodeError(f"not a JointState: {err}") from err
        for a in arrays:
            if a.size not in (0, len(names)):
                raise LengthMismatchError(f"array of length {a.size} for {len(names)} names")
        return JointStateSample(stamp, self._names_id(names), *(a.tobytes() for a in arrays))


class OdometryDecoder(MessageDecoder[OdometrySample]):
    """Decoder of one connection's Odometry messages (pose, twist; covariances skipped)."""

    def __init__(self, *, cdr: bool, typestore: Typestore, msgtype: str) -> None:
        super().__init__(cdr=cdr, typestore=typestore, msgtype=msgtype)
        self._offset = 0

    def child_length_offset(self, raw: bytes) -> int:
        """Offset of the child_frame_id length field."""
        if self.cdr:
            (flen,) = _U32.unpack_from(raw, 12)
            return (16 + flen + 3) & ~3
        (flen,) = _U32.unpack_from(raw, 12)
        return 16 + flen

    def offset(self, raw: bytes) -> int | None:
        """Offset of the 85 doubles (pose, covariance, twist, covariance) when the fast layout
        holds for `raw`, else None."""
        try:
            self._fast(raw)
            return self._offset
        except (struct.error, ValueError):
            return None

    def _fast(self, raw: bytes) -> OdometrySample:
        stamp, o = _header(raw, self.cdr)
        (clen,) = _U32.unpack_from(raw, o)
        if self.cdr:  # the doubles align to 8 relative to the data after the encapsulation
            o = ((o + 4 + clen - 4 + 7) & ~7) + 4
        else:
            o += 4 + clen
        end = o + 85 * 8  # pose 7 + covariance 36 + twist 6 + covariance 36
        if not 0 <= len(raw) - end < (4 if self.cdr else 1):
            raise ValueError("unexpected Odometry size")
        self._offset = o
        flat = np.frombuffer(raw, dtype="<f8", count=85, offset=o)
        values = np.concatenate([flat[0:7], flat[43:49]])
        return OdometrySample(stamp, values)

    def _slow(self, raw: bytes) -> OdometrySample:
        msg = _deserialize(self._typestore, raw, self._msgtype, self.cdr)
        try:
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
            values = np.array(
                [p.x, p.y, p.z, q.x, q.y, q.z, q.w, lin.x, lin.y, lin.z, ang.x, ang.y, ang.z],
                dtype=np.float64,
            )
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        except (AttributeError, TypeError, ValueError) as err:
            raise DecodeError(f"not an Odometry: {err}") from err
        return OdometrySample(stamp, values)


class SensorSample(NamedTuple):
    """One decoded sensor message: stamp_ns, header.stamp in ns; values, (F,) float64 in the
    field order of its `sensors.SensorGroup`."""

    stamp_ns: int
    values: np.ndarray


#: Imu doubles kept (orientation 0-3, angular velocity 13-15, linear acceleration 25-27) of
#: the 37 after the header; the covariances between them are skipped.
_IMU_PICKS = np.r_[0:4, 13:16, 25:28]


class SensorDecoder(MessageDecoder[SensorSample]):
    """Decoder of geometry_msgs/WrenchStamped (6 doubles after the header) or sensor_msgs/Imu
    (37 doubles after the header) messages: both are a header and then only doubles."""

    def __init__(self, *, cdr: bool, typestore: Typestore, msgtype: str) -> None:
        super().__init__(cdr=cdr, typestore=typestore, msgtype=msgtype)
        self.imu = msgtype in IMU_TYPES
        self.n_doubles = 37 if self.imu else 6
        self.picks = _IMU_PICKS if self.imu else np.arange(6)

    def offset(self, raw: bytes) -> int:
        """Offset of the doubles in `raw`; ValueError or struct.error when the layout differs."""
        _, o = _header(raw, self.cdr)
        if self.cdr:  # doubles align to 8 relative to the data after the encapsulation
            o = ((o - 4 + 7) & ~7) + 4
        end = o + 8 * self.n_doubles
        if not 0 <= len(raw) - end < (4 if self.cdr else 1):
            raise ValueError("unexpected sensor message size")
        return o

    def _fast(self, raw: bytes) -> SensorSample:
        o = self.offset(raw)
        stamp, _ = _header(raw, self.cdr)
        flat = np.frombuffer(raw, dtype="<f8", count=self.n_doubles, offset=o)
        return SensorSample(stamp, flat[self.picks].copy())

    def _slow(self, raw: bytes) -> SensorSample:
        msg = _deserialize(self._typestore, raw, self._msgtype, self.cdr)
        try:
            if self.imu:
                q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
                vals = [q.x, q.y, q.z, q.w, w.x, w.y, w.z, a.x, a.y, a.z]
            else:
                f, t = msg.wrench.force, msg.wrench.torque
                vals = [f.x, f.y, f.z, t.x, t.y, t.z]
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        except (AttributeError, TypeError, ValueError) as err:
            raise DecodeError(f"not a {self._msgtype}: {err}") from err
        return SensorSample(stamp, np.array(vals, dtype=np.float64))


def decode_string(raw: bytes | memoryview, *, cdr: bool, typestore: Typestore, msgtype: str) -> str:
    """The `data` of a std_msgs/String message."""
    return str(_deserialize(typestore, bytes(raw), msgtype, cdr).data)


def _deserialize(typestore: Typestore, raw: bytes, msgtype: str, cdr: bool) -> object:
    # rosbags raises its own SerdeError but also plain IndexError, struct.error,
    # UnicodeDecodeError, KeyError (unknown type) or OverflowError on damaged bytes.
    try:
        if cdr:
            return typestore.deserialize_cdr(raw, msgtype)
        return typestore.deserialize_ros1(raw, msgtype)
    except Exception as err:
        raise DecodeError(f"{type(err).__name__}: {err}") from err
