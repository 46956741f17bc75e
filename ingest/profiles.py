"""Robot profiles: how a robot's JointState names map to canonical joint names.

A profile is data: a name, the canonical joint names in their canonical order (that order is
the lake's channel order) and aliases (other names a log may use for the same joint). The
Atlas-like profile takes its canonical names from `trajcheck.core.robot.JOINT_NAMES` and
accepts the first DRC Atlas model's (v1) names as aliases, so a log from the original model
ingests with canonical names (mapping from /work/shared/ATLAS.md).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from trajcheck.ingest.errors import ProfileError

#: Fallback canonical order, used only while `trajcheck.core.robot` is not importable.
_ATLAS_V3_NAMES: tuple[str, ...] = (
    "back_bkz", "back_bky", "back_bkx", "neck_ry",
    "l_leg_hpz", "l_leg_hpx", "l_leg_hpy", "l_leg_kny", "l_leg_aky", "l_leg_akx",
    "r_leg_hpz", "r_leg_hpx", "r_leg_hpy", "r_leg_kny", "r_leg_aky", "r_leg_akx",
    "l_arm_shy", "l_arm_shx", "l_arm_ely", "l_arm_elx", "l_arm_wry", "l_arm_wrx",
    "r_arm_shy", "r_arm_shx", "r_arm_ely", "r_arm_elx", "r_arm_wry", "r_arm_wrx",
)  # fmt: skip

#: v1 (2013 DRC Atlas) joint-name suffixes -> v3 suffixes, per limb group.
_V1_TO_V3 = {
    "leg": {"uhz": "hpz", "mhx": "hpx", "lhy": "hpy", "kny": "kny", "uay": "aky", "lax": "akx"},
    "arm": {"usy": "shy", "shx": "shx", "ely": "ely", "elx": "elx", "uwy": "wry", "mwx": "wrx"},
}
_V1_TRUNK = {"back_lbz": "back_bkz", "back_mby": "back_bky", "back_ubx": "back_bkx"}
_V1_NECK = {"neck_ay": "neck_ry"}


@dataclass(frozen=True)
class RobotProfile:
    """How one robot's joint names map to canonical names.

    name: profile name, also the `robot` recorded in the lake's runs table.
    joint_names: canonical joint names, in the lake's channel order.
    aliases: other name -> canonical name.
    has_com: whether derived CoM channels can be computed (the simulator's robot only).
    """

    name: str
    joint_names: tuple[str, ...]
    aliases: Mapping[str, str] = field(default_factory=dict)
    has_com: bool = False
    _lookup: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(set(self.joint_names)) != len(self.joint_names):
            raise ProfileError(f"profile {self.name!r}: joint_names has duplicates")
        bad = sorted(v for v in self.aliases.values() if v not in self.joint_names)
        if bad:
            raise ProfileError(
                f"profile {self.name!r}: aliases point to names that are not joints: {bad}"
            )
        idx = {n: i for i, n in enumerate(self.joint_names)}
        lookup = dict(idx) | {a: idx[c] for a, c in self.aliases.items()}
        object.__setattr__(self, "_lookup", lookup)

    def canonical(self, name: str) -> str | None:
        """The canonical name of `name`, or None when the profile does not know it."""
        i = self._lookup.get(name)
        return None if i is None else self.joint_names[i]

    def index_map(self) -> dict[str, int]:
        """Every accepted name (canonical and alias) -> column index in `joint_names`."""
        return dict(self._lookup)

    def matches(self, names: Iterable[str]) -> bool:
        """True when every name in `names` is a joint (or alias) of this profile."""
        names = list(names)
        return bool(names) and all(n in self._lookup for n in names)


def _atlas_canonical_names() -> tuple[str, ...]:
    try:
        from trajcheck.core.robot import JOINT_NAMES
    except ImportError:  # the simulator stage is optional at import time
        return _ATLAS_V3_NAMES
    return tuple(JOINT_NAMES)


def _atlas_v1_aliases() -> dict[str, str]:
    aliases = dict(_V1_TRUNK) | dict(_V1_NECK)
    for side in ("l", "r"):
        for limb, table in _V1_TO_V3.items():
            for old, new in table.items():
                if old != new:
                    aliases[f"{side}_{limb}_{old}"] = f"{side}_{limb}_{new}"
    return aliases


def atlas_like_profile() -> RobotProfile:
    """The project's Atlas-like humanoid (canonical v3 names; v1 names as aliases)."""
    return RobotProfile(
        name="atlas_like",
        joint_names=_atlas_canonical_names(),
        aliases=_atlas_v1_aliases(),
        has_com=True,
    )


def builtin_profiles() -> dict[str, RobotProfile]:
    """Every profile that ships with trajcheck, by name."""
    atlas = atlas_like_profile()
    return {atlas.name: atlas}


def get_profile(name: str) -> RobotProfile:
    """The built-in profile called `name`; ProfileError naming the known ones otherwise."""
    profiles = builtin_profiles()
    if name not in profiles:
        raise ProfileError(f"unknown robot profile {name!r}; known profiles: {sorted(profiles)}")
    return profiles[name]


def detect_profile(names: Iterable[str]) -> RobotProfile | None:
    """The built-in profile that knows every one of `names`, or None (an unknown robot)."""
    names = list(names)
    for profile in builtin_profiles().values():
        if profile.matches(names):
            return profile
    return None


def unknown_profile(names: Iterable[str]) -> RobotProfile:
    """A profile for an unknown robot: its names as they come, in first-seen order, no CoM."""
    return RobotProfile(name="unknown", joint_names=tuple(dict.fromkeys(names)))
