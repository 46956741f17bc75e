"""Ingest: ROS bags and Parquet into one normalised, partitioned Parquet lake."""

from __future__ import annotations

from trajcheck.ingest.bag import BagTopics
from trajcheck.ingest.errors import (
    CorruptSourceError,
    IngestError,
    LakeError,
    MappingError,
    MissingSourceError,
    MissingTopicError,
    NoJointStateError,
    NoProfileError,
    ParquetSchemaError,
    ProfileError,
    RunNotFoundError,
    SourceError,
    UnsupportedSourceError,
)
from trajcheck.ingest.ingest import IngestReport, SourceResult, ingest_paths
from trajcheck.ingest.lake import Lake
from trajcheck.ingest.layout import LAKE_SCHEMA_VERSION, READABLE_SCHEMA_VERSIONS, RUNS_SCHEMA
from trajcheck.ingest.parquet_source import ParquetMapping
from trajcheck.ingest.profiles import RobotProfile, builtin_profiles, get_profile
from trajcheck.ingest.sensors import SENSOR_CHANNELS

__all__ = [
    "LAKE_SCHEMA_VERSION",
    "READABLE_SCHEMA_VERSIONS",
    "RUNS_SCHEMA",
    "SENSOR_CHANNELS",
    "BagTopics",
    "CorruptSourceError",
    "IngestError",
    "IngestReport",
    "Lake",
    "LakeError",
    "MappingError",
    "MissingSourceError",
    "MissingTopicError",
    "NoJointStateError",
    "NoProfileError",
    "ParquetMapping",
    "ParquetSchemaError",
    "ProfileError",
    "RobotProfile",
    "RunNotFoundError",
    "SourceError",
    "SourceResult",
    "UnsupportedSourceError",
    "builtin_profiles",
    "get_profile",
    "ingest_paths",
]
