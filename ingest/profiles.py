"""Robot profiles: how a robot's JointState names map to canonical joint names.

A profile is data: a name, the canonical joint names in their canonical order (that order is
the lake's channel order) and aliases (other names a log may use for the same joint). The
Atlas-like profile takes its canonical names from `trajcheck.core.robot.JOINT_NAMES` and
accepts the first DRC Atlas model's (v1) names as aliases, built from
`trajcheck.core.robot.V1_TO_V3`, so a log from the original model ingests with canonical names.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from trajcheck.core.robot import JOINT_NAMES, V1_TO_V3
from trajcheck.ingest.errors import ProfileError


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


def atlas_v1_aliases() -> dict[str, str]:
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


def atlas_like_profile() -> RobotProfile:
    """The project's Atlas-like humanoid (canonical v3 names; v1 names as aliases)."""
    return RobotProfile(
        name="atlas_like",
        joint_names=JOINT_NAMES,
        aliases=atlas_v1_aliases(),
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


#: The run note of a robot no profile knows.
UNKNOWN_ROBOT_NOTE = "unknown robot: no profile knows its joint names; no CoM"


def resolve_profile(
    given: RobotProfile | None, names: Iterable[str], notes: list[str]
) -> RobotProfile:
    """The profile of a run whose joints are `names`.

    `given` (the caller named one) wins; else the built-in profile that knows every name; else
    `unknown_profile(names)`, with `UNKNOWN_ROBOT_NOTE` appended to `notes`.
    """
    if given is not None:
        return given
    names = list(names)
    found = detect_profile(names)
    if found is None:
        notes.append(UNKNOWN_ROBOT_NOTE)
        return unknown_profile(names)
    return found
