"""What trajcheck reads from a URDF: the kinematic tree, the links' masses and CoMs, joint limits.

Read with the standard library's XML parser (no torch, no meshes: geometry is ignored), so a
profile loads fast and `trajcheck robots` starts quickly. Supported joints: revolute,
continuous, prismatic (the movable joints, in file order) and fixed; a floating or planar joint
inside the tree, a link with two parents or a second root is refused with the file and the
element named. A mimic joint is a joint of its own whose value comes from the log (real
drivers report it; PyBullet and pytorch-kinematics treat it so too). Units as in the URDF: m,
rad, kg.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from trajcheck.core.errors import KinematicsError

__all__ = [
    "MOVABLE",
    "JointLimits",
    "UrdfJoint",
    "UrdfLink",
    "UrdfModel",
    "parse_urdf",
    "rpy_matrix",
]

#: Joint types with a coordinate in the logs, in the order they may appear.
MOVABLE = ("revolute", "continuous", "prismatic")
_SUPPORTED = (*MOVABLE, "fixed")

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class UrdfLink:
    """A link: mass (kg; 0 when the URDF gives no inertial) and its CoM in the link frame (m)."""

    name: str
    mass: float
    com: Vec3


@dataclass(frozen=True)
class JointLimits:
    """A joint's URDF limits (rad or m, rad/s or m/s, N m or N); None where it gives none (a
    continuous joint has no position limits)."""

    lower: float | None = None
    upper: float | None = None
    velocity: float | None = None
    effort: float | None = None


@dataclass(frozen=True)
class UrdfJoint:
    """A joint: origin (xyz m, rpy rad) in the parent frame, unit axis, limits."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: Vec3
    rpy: Vec3
    axis: Vec3
    limits: JointLimits = JointLimits()


@dataclass(frozen=True)
class UrdfModel:
    """A parsed URDF: links and joints in file order, the root link's name."""

    name: str
    root: str
    links: tuple[UrdfLink, ...]
    joints: tuple[UrdfJoint, ...]

    @property
    def movable(self) -> tuple[UrdfJoint, ...]:
        """The joints a log reports (revolute, continuous, prismatic), in file order."""
        return tuple(j for j in self.joints if j.kind in MOVABLE)

    @property
    def massive_links(self) -> tuple[str, ...]:
        """Links with a positive mass, in file order."""
        return tuple(lk.name for lk in self.links if lk.mass > 0)

    def link(self, name: str) -> UrdfLink:
        """The link called `name` (KinematicsError naming the robot when there is none)."""
        for lk in self.links:
            if lk.name == name:
                return lk
        raise KinematicsError(f"robot {self.name!r} has no link {name!r}")


def rpy_matrix(rpy: Vec3) -> list[list[float]]:
    """URDF roll-pitch-yaw (fixed axes x, y, z) -> 3x3 rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y),
                              math.sin(y))  # fmt: skip
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def _floats(text: str | None, n: int, default: tuple[float, ...], where: str) -> tuple:
    if text is None:
        return default
    try:
        values = tuple(float(x) for x in text.split())
    except ValueError:
        values = ()
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise KinematicsError(f"{where}: expected {n} finite numbers, got {text!r}")
    return values


def _origin(el: ET.Element | None, where: str) -> tuple[Vec3, Vec3]:
    if el is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    zero = (0.0, 0.0, 0.0)
    return (
        _floats(el.get("xyz"), 3, zero, f"{where} origin xyz"),
        _floats(el.get("rpy"), 3, zero, f"{where} origin rpy"),
    )


def _opt_float(el: ET.Element | None, key: str, where: str) -> float | None:
    if el is None or el.get(key) is None:
        return None
    return _floats(el.get(key), 1, (0.0,), f"{where} {key}")[0]


def _link(el: ET.Element, source: str) -> UrdfLink:
    name = el.get("name")
    if not name:
        raise KinematicsError(f"{source}: a <link> without a name")
    inertial = el.find("inertial")
    if inertial is None:
        return UrdfLink(name, 0.0, (0.0, 0.0, 0.0))
    where = f"{source}: link {name!r}"
    mass = _opt_float(inertial.find("mass"), "value", f"{where} mass") or 0.0
    if mass < 0:
        raise KinematicsError(f"{where}: negative mass {mass}")
    xyz, _ = _origin(inertial.find("origin"), where)  # the CoM; rpy only turns the inertia
    return UrdfLink(name, mass, xyz)


def _joint(el: ET.Element, source: str) -> UrdfJoint:
    name, kind = el.get("name"), el.get("type")
    where = f"{source}: joint {name!r}"
    if not name:
        raise KinematicsError(f"{source}: a <joint> without a name")
    if kind not in _SUPPORTED:
        raise KinematicsError(f"{where}: joint type {kind!r} is not supported ({_SUPPORTED})")
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise KinematicsError(f"{where}: needs <parent link=...> and <child link=...>")
    xyz, rpy = _origin(el.find("origin"), where)
    axis = (0.0, 0.0, 1.0)
    if kind in MOVABLE:
        ax = el.find("axis")
        axis = _floats(None if ax is None else ax.get("xyz"), 3, (1.0, 0.0, 0.0), f"{where} axis")
        norm = math.sqrt(sum(a * a for a in axis))
        if norm == 0.0:
            raise KinematicsError(f"{where}: zero axis")
        axis = tuple(a / norm for a in axis)
    lim = el.find("limit")
    return UrdfJoint(
        name, kind, str(parent.get("link")), str(child.get("link")), xyz, rpy, axis,
        JointLimits(
            lower=None if kind == "continuous" else _opt_float(lim, "lower", f"{where} limit"),
            upper=None if kind == "continuous" else _opt_float(lim, "upper", f"{where} limit"),
            velocity=_opt_float(lim, "velocity", f"{where} limit"),
            effort=_opt_float(lim, "effort", f"{where} limit"),
        ),
    )  # fmt: skip


def parse_urdf(text: str, source: str = "URDF") -> UrdfModel:
    """Parse URDF `text`; `source` (the file) names it in every KinematicsError.

    Only top-level <link> and <joint> elements are read (a <transmission>'s joints are not).
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise KinematicsError(f"{source}: not valid XML: {err}") from err
    if root.tag != "robot":
        raise KinematicsError(f"{source}: the top element is <{root.tag}>, not <robot>")
    links = tuple(_link(el, source) for el in root.findall("link"))
    joints = tuple(_joint(el, source) for el in root.findall("joint"))
    names = [lk.name for lk in links]
    for what, seq in (("link", names), ("joint", [j.name for j in joints])):
        dup = sorted({n for n in seq if seq.count(n) > 1})
        if dup:
            raise KinematicsError(f"{source}: {what} names used twice: {dup}")
    children = [j.child for j in joints]
    for j in joints:
        for end in (j.parent, j.child):
            if end not in names:
                raise KinematicsError(f"{source}: joint {j.name!r} names no link {end!r}")
    twice = sorted({c for c in children if children.count(c) > 1})
    if twice:
        raise KinematicsError(f"{source}: links with more than one parent joint: {twice}")
    roots = [n for n in names if n not in children]
    if len(roots) != 1:
        raise KinematicsError(f"{source}: expected one root link, found {roots or 'none'}")
    return UrdfModel(root.get("name") or "robot", roots[0], links, joints)
