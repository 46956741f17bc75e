"""What every stage shares: the robot description, atomic files, the JSON and TOML formats.

`trajcheck.core.robot` (the Atlas-like parameter table and its URDF) and
`trajcheck.core.kinematics` (centre of mass by forward kinematics) are read by the simulator
and by ingest alike, so neither has to import the other. `files`, `jsonio` and `toml` are the
single home of the on-disk conventions every writer and reader uses.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from trajcheck.core.errors import CoreError, KinematicsError, TomlFileError
from trajcheck.core.lazy import lazy_exports

if TYPE_CHECKING:
    from trajcheck.core.files import atomic_write, write_bytes_atomic, write_text_atomic
    from trajcheck.core.jsonio import json_default, to_json
    from trajcheck.core.robot import JOINT_NAMES, LINK_NAMES, ROBOT_NAME, robot_urdf_path

# Imported on first use: `python -m trajcheck.core.robot` must not find the module loaded.
_LAZY = {
    "atomic_write": "files",
    "write_bytes_atomic": "files",
    "write_text_atomic": "files",
    "json_default": "jsonio",
    "to_json": "jsonio",
    "JOINT_NAMES": "robot",
    "LINK_NAMES": "robot",
    "ROBOT_NAME": "robot",
    "robot_urdf_path": "robot",
}
__getattr__ = lazy_exports(__name__, _LAZY)

__all__ = [
    "JOINT_NAMES",
    "LINK_NAMES",
    "ROBOT_NAME",
    "CoreError",
    "KinematicsError",
    "TomlFileError",
    "atomic_write",
    "json_default",
    "robot_urdf_path",
    "to_json",
    "write_bytes_atomic",
    "write_text_atomic",
]
