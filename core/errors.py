"""Errors raised by trajcheck.core; each names the input and says what to do."""

from __future__ import annotations

__all__ = [
    "CoreError",
    "KinematicsError",
    "ParquetChecksumError",
    "ParquetReadError",
    "TomlFileError",
]


class CoreError(Exception):
    """Base class of every error trajcheck.core raises for bad input or bad use."""


class KinematicsError(CoreError, ValueError):
    """Bad input to the kinematics (array shapes, an unreadable robot description)."""


class ParquetReadError(CoreError, OSError):
    """A Parquet file cannot be read: damaged structure (page headers, footer) or not Parquet."""


class ParquetChecksumError(ParquetReadError):
    """A Parquet file's page checksums do not match its bytes (damaged after it was written)."""


class TomlFileError(CoreError, ValueError):
    """A TOML file is missing, unreadable, not TOML, or has a key nobody reads."""
