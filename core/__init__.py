"""What every stage shares: the robot description, atomic files, the JSON and TOML formats.

`trajcheck.core.robot` (the Atlas-like parameter table and its URDF), `trajcheck.core.urdf` (any
URDF's tree, masses and limits), `trajcheck.core.chain` (the fast CoM chain, numpy and numba) and
`trajcheck.core.kinematics` (the CoM by pytorch-kinematics) are read by the simulator and by
ingest alike, so neither has to import the other; they are imported by module path (torch loads
only with the kinematics). `files`, `jsonio`, `toml` and `parquet` (page
checksums) are the single home of the on-disk conventions every writer and reader uses.
"""

from __future__ import annotations

from trajcheck.core.errors import CoreError, KinematicsError, TomlFileError
from trajcheck.core.files import atomic_write, write_bytes_atomic, write_text_atomic
from trajcheck.core.jsonio import json_default, to_json

__all__ = [
    "CoreError",
    "KinematicsError",
    "TomlFileError",
    "atomic_write",
    "json_default",
    "to_json",
    "write_bytes_atomic",
    "write_text_atomic",
]
