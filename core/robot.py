"""The Atlas-like robot: a parameter table in code and the URDF generated from it.

The numbers are the first DRC Atlas model's ("v1", 2013; the paper's robot): lower leg `l_lleg`
4.367 kg, knee `l_leg_kny` damping 1 and friction 0. Joint names are the later v3 names, which
the paper's figures use; the v1 -> v3 mapping is `V1_TO_V3`. Collision shapes are primitives
(one box or cylinder per link that can touch the ground), not meshes.

`python -m trajcheck.core.robot` rewrites `datasets/robot/atlas_like.urdf` from the table, and
its robot profile `atlas_like.toml` beside it (the feet, and the v1 names as aliases: see
`trajcheck.ingest.profiles`); both texts are deterministic, so the committed files and fresh
ones are byte-identical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from trajcheck.core.datasets import datasets_dir
from trajcheck.core.files import write_text_atomic
from trajcheck.core.toml import toml_value

ROBOT_NAME = "atlas_like"

#: v1 joint-name parts -> v3 names used here (legs, back, neck, arms).
V1_TO_V3 = {
    "leg_uhz": "leg_hpz",
    "leg_mhx": "leg_hpx",
    "leg_lhy": "leg_hpy",
    "leg_kny": "leg_kny",
    "leg_uay": "leg_aky",
    "leg_lax": "leg_akx",
    "back_lbz": "back_bkz",
    "back_mby": "back_bky",
    "back_ubx": "back_bkx",
    "neck_ay": "neck_ry",
    "arm_usy": "arm_shy",
    "arm_shx": "arm_shx",
    "arm_ely": "arm_ely",
    "arm_elx": "arm_elx",
    "arm_uwy": "arm_wry",
    "arm_mwx": "arm_wrx",
}

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Shape:
    """A primitive collision shape: `box` (size x y z, m) or `cylinder` (radius, length, m)."""

    kind: str
    dims: tuple[float, ...]
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Link:
    """A rigid link: mass (kg), CoM in the link frame (m), inertia about the CoM (kg m^2)."""

    name: str
    mass: float
    com: Vec3
    #: ixx, iyy, izz, ixy, ixz, iyz
    inertia: tuple[float, float, float, float, float, float]
    shapes: tuple[Shape, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class Joint:
    """A revolute joint: origin in the parent frame (m), unit axis, limits (rad), effort (N m)."""

    name: str
    parent: str
    child: str
    xyz: Vec3
    axis: Vec3
    lower: float
    upper: float
    effort: float
    velocity: float = 12.0
    damping: float = 1.0
    friction: float = 0.0


def _cyl_y(radius: float, length: float, xyz: Vec3) -> Shape:
    """A cylinder lying along the link's y axis (arm segments)."""
    return Shape("cylinder", (radius, length), xyz, (math.pi / 2, 0.0, 0.0))


# Left side and the centre; the right side is the mirror image (see `_mirror_*`). One link a
# row: Link(name, mass kg, CoM (m), inertia ixx, iyy, izz, ixy, ixz, iyz (kg m^2), shapes).
_CENTRE_LINKS = (
    Link("pelvis", 14.253, (0.0111, 0.0, 0.0271),
         (0.1244, 0.0958, 0.1167, 0.0008, -0.0007, -0.0005),
         (Shape("box", (0.24, 0.30, 0.16), (0.0, 0.0, 0.0)),)),
    Link("ltorso", 1.92, (-0.0113, 0.0, 0.0747),
         (0.0039092, 0.00341694, 0.00174492, 0.0, -0.000342157, 0.0)),
    Link("mtorso", 0.55, (-0.00816, -0.0131, 0.0306),
         (0.000454181, 0.000483282, 0.000444215, -0.0000611, 0.0000394, 0.0000527)),
    Link("utorso", 18.484, (0.02, -0.001, 0.211), (0.395, 1.089, 0.827, 0.0, 0.083, -0.003),
         (Shape("box", (0.32, 0.24, 0.32), (0.045, 0.0, 0.187)),)),
    Link("head", 1.5, (0.03, 0.0, 0.06), (0.006, 0.006, 0.005, 0.0, 0.0, 0.0),
         (Shape("box", (0.16, 0.14, 0.16), (0.03, 0.0, 0.06)),)),
)  # fmt: skip

_LEFT_LINKS = (
    Link("l_uglut", 0.5166, (0.00529, -0.00345, 0.00313),
         (0.00074276, 0.000688179, 0.00041242, 0.0, -0.0000279549, 0.0)),
    Link("l_lglut", 0.69, (0.0133, 0.0170, -0.0312),
         (0.000691326, 0.00126856, 0.00106487, -0.0000224, 0.0000025, 0.000137862)),
    Link("l_uleg", 7.34, (0.0, 0.0, -0.21), (0.09, 0.09, 0.02, 0.0, 0.0, 0.0),
         (Shape("cylinder", (0.08, 0.28), (-0.02, 0.0, -0.19)),)),
    Link("l_lleg", 4.367, (0.001, 0.0, -0.187), (0.077, 0.076, 0.01, 0.0, -0.003, 0.0),
         (Shape("cylinder", (0.065, 0.32), (0.02, 0.0, -0.18), (0.0, 0.1, 0.0)),)),
    Link("l_talus", 0.1, (0.0, 0.0, 0.0), (1.01674e-05, 8.42775e-06, 1.30101e-05, 0.0, 0.0, 0.0)),
    Link("l_foot", 1.634, (0.027, 0.0, -0.067), (0.002, 0.007, 0.008, 0.0, 0.0, 0.0),
         (Shape("box", (0.26, 0.125, 0.05), (0.048, 0.0, -0.056)),)),
    Link("l_clav", 2.369, (0.014, 0.058, 0.029), (0.004, 0.006, 0.007, 0.001, 0.0, 0.0),
         (_cyl_y(0.045, 0.15, (0.0, 0.07, 0.026)),)),
    Link("l_scap", 2.707, (-0.002, 0.108, 0.0), (0.01, 0.005, 0.013, 0.0, 0.0, 0.0),
         (_cyl_y(0.045, 0.125, (0.0, 0.12, 0.015)),)),
    Link("l_uarm", 1.881, (0.007, 0.114, 0.008), (0.002, 0.003, 0.003, 0.0, 0.0, 0.0),
         (_cyl_y(0.045, 0.125, (0.0, 0.11, 0.0)),)),
    Link("l_larm", 2.148, (-0.003, 0.099, -0.014), (0.005, 0.003, 0.006, 0.0, 0.0, 0.0),
         (_cyl_y(0.045, 0.125, (0.0, 0.12, 0.0)),)),
    Link("l_farm", 0.981, (0.0, 0.041, 0.0), (0.003, 0.001, 0.003, 0.0, 0.0, 0.0),
         (_cyl_y(0.045, 0.1, (0.0, 0.06, 0.0)),)),
    Link("l_hand", 2.263, (0.0, 0.093, 0.0), (0.01, 0.002, 0.01, 0.0, 0.0, 0.0),
         (Shape("box", (0.13, 0.09, 0.07), (0.0, 0.07, 0.01)),)),
)  # fmt: skip

_X: Vec3 = (1.0, 0.0, 0.0)
_Y: Vec3 = (0.0, 1.0, 0.0)
_Z: Vec3 = (0.0, 0.0, 1.0)

_CENTRE_JOINTS = (
    Joint("back_bkz", "pelvis", "ltorso", (-0.0125, 0.0, 0.0), _Z, -0.610865, 0.610865, 124.016,
          damping=10.0),
    Joint("back_bky", "ltorso", "mtorso", (0.0, 0.0, 0.09), _Y, -1.2, 1.28, 206.843, damping=10.0),
    Joint("back_bkx", "mtorso", "utorso", (0.0, 0.0, 0.05), _X, -0.790809, 0.790809, 94.91,
          damping=10.0),
    Joint("neck_ry", "utorso", "head", (0.21672, 0.0, 0.53796), _Y, -0.610865, 1.134464, 5.0),
)  # fmt: skip

_LEFT_JOINTS = (
    Joint("l_leg_hpz", "pelvis", "l_uglut", (0.0, 0.089, 0.0), _Z, -0.32, 1.14, 110.0),
    Joint("l_leg_hpx", "l_uglut", "l_lglut", (0.0, 0.0, 0.0), _X, -0.47, 0.495, 180.0),
    Joint("l_leg_hpy", "l_lglut", "l_uleg", (0.05, 0.0, -0.05), _Y, -1.75, 0.524, 260.0),
    Joint("l_leg_kny", "l_uleg", "l_lleg", (-0.05, 0.0, -0.374), _Y, 0.0, 2.45, 400.0),
    Joint("l_leg_aky", "l_lleg", "l_talus", (0.0, 0.0, -0.422), _Y, -0.9, 0.698, 220.0),
    Joint("l_leg_akx", "l_talus", "l_foot", (0.0, 0.0, 0.0), _X, -0.436, 0.436, 90.0),
    Joint("l_arm_shy", "utorso", "l_clav", (0.024, 0.221, 0.289), (0.0, 0.5, 0.866025),
          -1.9635, 1.9635, 212.0),
    Joint("l_arm_shx", "l_clav", "l_scap", (0.0, 0.075, 0.036), _X, -1.39626, 1.74533, 170.0),
    Joint("l_arm_ely", "l_scap", "l_uarm", (0.0, 0.185, 0.0), _Y, 0.0, 3.14159, 114.0),
    Joint("l_arm_elx", "l_uarm", "l_larm", (0.0, 0.121, 0.013), _X, 0.0, 2.35619, 114.0),
    Joint("l_arm_wry", "l_larm", "l_farm", (0.0, 0.188, -0.013), _Y, -1.571, 1.571, 114.0),
    Joint("l_arm_wrx", "l_farm", "l_hand", (0.0, 0.058, 0.0), _X, -0.436, 1.571, 60.0),
)  # fmt: skip


def _mirror_name(name: str) -> str:
    return "r_" + name[2:] if name.startswith("l_") else name


def _mirror_vec(v: Vec3) -> Vec3:
    return (v[0], -v[1], v[2])


def _mirror_link(link: Link) -> Link:
    ixx, iyy, izz, ixy, ixz, iyz = link.inertia
    shapes = tuple(
        Shape(s.kind, s.dims, _mirror_vec(s.xyz), (-s.rpy[0], s.rpy[1], -s.rpy[2]))
        for s in link.shapes
    )
    return Link(
        _mirror_name(link.name),
        link.mass,
        _mirror_vec(link.com),
        (ixx, iyy, izz, -ixy, ixz, -iyz),
        shapes,
    )


def _mirror_joint(joint: Joint) -> Joint:
    # An axis is a pseudo-vector: reflecting y maps (ax, ay, az) to (-ax, ay, -az). Flip it
    # back so that y (else the largest component) stays positive, negating the angle, and so
    # the limits: the result is the drcsim convention (hpz -1.14..0.32 on the right).
    ax, ay, az = -joint.axis[0], joint.axis[1], -joint.axis[2]
    lead = ay if ay != 0.0 else max((ax, az), key=abs)
    lower, upper = joint.lower, joint.upper
    if lead < 0.0:
        ax, ay, az = -ax, -ay, -az
        lower, upper = -joint.upper, -joint.lower
    return Joint(
        _mirror_name(joint.name),
        _mirror_name(joint.parent),
        _mirror_name(joint.child),
        _mirror_vec(joint.xyz),
        (ax + 0.0, ay + 0.0, az + 0.0),
        lower + 0.0,
        upper + 0.0,
        joint.effort,
        joint.velocity,
        joint.damping,
        joint.friction,
    )


LINKS: tuple[Link, ...] = (
    _CENTRE_LINKS + _LEFT_LINKS + tuple(_mirror_link(link) for link in _LEFT_LINKS)
)
JOINTS: tuple[Joint, ...] = (
    tuple(j for j in _LEFT_JOINTS if "_leg_" in j.name)
    + tuple(_mirror_joint(j) for j in _LEFT_JOINTS if "_leg_" in j.name)
    + _CENTRE_JOINTS
    + tuple(j for j in _LEFT_JOINTS if "_arm_" in j.name)
    + tuple(_mirror_joint(j) for j in _LEFT_JOINTS if "_arm_" in j.name)
)

#: The 28 actuated joints in canonical order: left leg, right leg, back, neck, left arm, right arm.
JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in JOINTS)
LINK_NAMES: tuple[str, ...] = tuple(link.name for link in LINKS)
LEG_JOINTS: tuple[str, ...] = tuple(n for n in JOINT_NAMES if "_leg_" in n)

#: The feet: the stance-foot frame (the lower one) when a log has no odometry.
FEET: tuple[str, str] = ("l_foot", "r_foot")

#: Virtual planar base used in simulation only: world -> x slider -> z slider -> pitch -> pelvis.
BASE_JOINT_NAMES: tuple[str, ...] = ("base_x", "base_z", "base_pitch")

_JOINT_BY_NAME = {j.name: j for j in JOINTS}
_LINK_BY_NAME = {link.name: link for link in LINKS}


def joint(name: str) -> Joint:
    """The table row of joint `name` (KeyError if the robot has no such joint)."""
    return _JOINT_BY_NAME[name]


def link(name: str) -> Link:
    """The table row of link `name` (KeyError if the robot has no such link)."""
    return _LINK_BY_NAME[name]


def total_mass() -> float:
    """Mass of the whole robot (kg), head included."""
    return sum(link.mass for link in LINKS)


def _f(x: float) -> str:
    # repr() of a float is the shortest text that round-trips: deterministic and exact.
    return repr(float(x) + 0.0)


def _v(v: tuple[float, ...]) -> str:
    return " ".join(_f(x) for x in v)


def _link_xml(link: Link) -> list[str]:
    ixx, iyy, izz, ixy, ixz, iyz = link.inertia
    out = [
        f'  <link name="{link.name}">',
        "    <inertial>",
        f'      <origin xyz="{_v(link.com)}" rpy="0 0 0"/>',
        f'      <mass value="{_f(link.mass)}"/>',
        f'      <inertia ixx="{_f(ixx)}" ixy="{_f(ixy)}" ixz="{_f(ixz)}" iyy="{_f(iyy)}"'
        f' iyz="{_f(iyz)}" izz="{_f(izz)}"/>',
        "    </inertial>",
    ]
    for shape in link.shapes:
        if shape.kind == "box":
            geometry = f'<box size="{_v(shape.dims)}"/>'
        else:
            geometry = f'<cylinder radius="{_f(shape.dims[0])}" length="{_f(shape.dims[1])}"/>'
        out += [
            "    <collision>",
            f'      <origin xyz="{_v(shape.xyz)}" rpy="{_v(shape.rpy)}"/>',
            f"      <geometry>{geometry}</geometry>",
            "    </collision>",
        ]
    out.append("  </link>")
    return out


def _joint_xml(j: Joint) -> list[str]:
    return [
        f'  <joint name="{j.name}" type="revolute">',
        f'    <parent link="{j.parent}"/>',
        f'    <child link="{j.child}"/>',
        f'    <origin xyz="{_v(j.xyz)}" rpy="0 0 0"/>',
        f'    <axis xyz="{_v(j.axis)}"/>',
        f'    <limit lower="{_f(j.lower)}" upper="{_f(j.upper)}" effort="{_f(j.effort)}"'
        f' velocity="{_f(j.velocity)}"/>',
        f'    <dynamics damping="{_f(j.damping)}" friction="{_f(j.friction)}"/>',
        "  </joint>",
    ]


def _planar_base_xml(pelvis_height: float) -> list[str]:
    # PyBullet has no planar constraint: chain two sliders and a hinge from a fixed world link.
    # The virtual links weigh 1 g each so that the multibody solver keeps them well posed.
    tiny = ["    <inertial>", '      <mass value="0.001"/>',
            '      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>',
            "    </inertial>"]  # fmt: skip
    out = ['  <link name="world"/>']
    out += ['  <link name="base_x_link">', *tiny, "  </link>"]
    out += ['  <link name="base_z_link">', *tiny, "  </link>"]
    chain = (
        ("base_x", "prismatic", "world", "base_x_link", (0.0, 0.0, 0.0), _X),
        ("base_z", "prismatic", "base_x_link", "base_z_link", (0.0, 0.0, pelvis_height), _Z),
        ("base_pitch", "continuous", "base_z_link", "pelvis", (0.0, 0.0, 0.0), _Y),
    )
    for name, kind, parent, child, xyz, axis in chain:
        out += [
            f'  <joint name="{name}" type="{kind}">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>',
            f'    <origin xyz="{_v(xyz)}" rpy="0 0 0"/>',
            f'    <axis xyz="{_v(axis)}"/>',
        ]
        if kind == "prismatic":
            out.append('    <limit lower="-100.0" upper="100.0" effort="0.0" velocity="100.0"/>')
        out += ['    <dynamics damping="0.0" friction="0.0"/>', "  </joint>"]
    return out


def urdf_text(*, planar_base: bool = False, pelvis_height: float = 0.0) -> str:
    """The robot's URDF as text (deterministic).

    With `planar_base`, the pelvis hangs from a fixed `world` link through the virtual joints
    `BASE_JOINT_NAMES` (x slider, z slider at `pelvis_height` m, pitch hinge): the sagittal-plane
    simulation model. Without it, the pelvis is the root (the file other stages read).
    """
    lines = ['<?xml version="1.0"?>', f'<robot name="{ROBOT_NAME}">']
    lines.append(
        "  <!-- Generated by trajcheck.core.robot from its parameter table; do not edit. -->"
    )
    if planar_base:
        lines += _planar_base_xml(pelvis_height)
    for lk in LINKS:
        lines += _link_xml(lk)
    for j in JOINTS:
        lines += _joint_xml(j)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def robot_urdf_path() -> Path:
    """Path of the committed robot description, `datasets/robot/atlas_like.urdf`."""
    return datasets_dir("robot", f"{ROBOT_NAME}.urdf")


def v1_aliases() -> dict[str, str]:
    """v1 joint name -> canonical (v3) name, for every v1 name that differs from its v3 name.

    `V1_TO_V3` maps name parts: limb parts (`leg_*`, `arm_*`) take an `l_` or `r_` side prefix;
    the trunk and neck parts are whole names.
    """
    aliases: dict[str, str] = {}
    for old, new in V1_TO_V3.items():
        if old == new:
            continue
        if old.startswith(("leg_", "arm_")):
            aliases |= {f"{side}_{old}": f"{side}_{new}" for side in ("l", "r")}
        else:
            aliases[old] = new
    return aliases


def profile_text(urdf_file: str = f"{ROBOT_NAME}.urdf") -> str:
    """The robot's profile file (`trajcheck.ingest.profiles` format): URDF, feet, aliases."""
    lines = [
        "# Generated by trajcheck.core.robot; do not edit. v1 joint names are aliases.",
        f"name = {toml_value(ROBOT_NAME)}",
        f"urdf = {toml_value(urdf_file)}",
        f"feet = {toml_value(FEET)}",
        "",
        "[aliases]",
    ]
    lines += [f"{toml_value(a)} = {toml_value(c)}" for a, c in sorted(v1_aliases().items())]
    return "\n".join(lines) + "\n"


def write_urdf(path: Path | None = None) -> Path:
    """Write the pelvis-rooted URDF to `path` (default `robot_urdf_path()`) and the profile
    (`profile_text`) beside it as <stem>.toml; return the URDF's path."""
    path = robot_urdf_path() if path is None else Path(path)
    write_text_atomic(path.with_suffix(".toml"), profile_text(path.name))
    return write_text_atomic(path, urdf_text())


if __name__ == "__main__":
    print(write_urdf())
