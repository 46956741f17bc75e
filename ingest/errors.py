"""Errors raised by trajcheck.ingest; each names the input and says what to do."""

from __future__ import annotations


class IngestError(Exception):
    """Base class of every error trajcheck.ingest raises for bad input or bad use."""


class SourceError(IngestError, ValueError):
    """A source file cannot be ingested; the message names the file and the problem."""


class UnsupportedSourceError(SourceError):
    """A path is not a ROS1 bag, a ROS2 bag (folder, .db3, .mcap) or a Parquet file."""


class MissingSourceError(SourceError, FileNotFoundError):
    """A path names no file or folder, or a pattern matches nothing."""


class CorruptSourceError(SourceError):
    """A bag or Parquet file is empty, truncated, unindexed or otherwise unreadable."""


class NoJointStateError(SourceError):
    """A bag has no usable sensor_msgs/JointState topic, or no valid message on it."""


class MissingTopicError(NoJointStateError):
    """A bag lacks a topic the user named (`--joint-topic`, `--odom-topic`, `--wrench-topic`,
    `--imu-topic`), or that topic has another message type."""


class NoProfileError(SourceError):
    """A reader gave samples before it knew the robot profile (a defect in that reader).

    The message names the file; like any SourceError it fails that file only.
    """


class ParquetSchemaError(SourceError, KeyError):
    """A Parquet file lacks the columns its layout needs (see `ParquetMapping`)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class DecodeError(IngestError, ValueError):
    """A bag message could not be decoded, by the fast path or by rosbags.

    Raised by `trajcheck.ingest.rawdecode` per message; the bag reader counts it (a dropped
    message) rather than failing the file.
    """


class LengthMismatchError(DecodeError):
    """A JointState array's length is neither 0 nor len(name)."""


class MappingError(IngestError, ValueError):
    """Parquet column-mapping options that cannot work (unknown layout or time unit)."""


class ProfileError(IngestError, ValueError):
    """An unknown robot profile was named, or a profile definition is inconsistent."""


class LakeError(IngestError, OSError):
    """A lake path is unusable (not a directory, not a lake, or a run that is not there)."""


class LakeWriteError(LakeError):
    """A run could not be written into the lake (read-only, full, ...).

    The message names the source and the lake path that refused; it fails that source only.
    """


class RunNotFoundError(LakeError, KeyError):
    """A run id asked for is not committed in the lake."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""
