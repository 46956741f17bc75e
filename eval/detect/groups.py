"""Channel groups: the position, velocity and effort of one joint; its torque residual; the CoM;
its velocity.

A group is the unit of the normal projection and of the per-joint Mahalanobis score
(docs/method.md §5.2). Names follow the lake's columns: `<joint>.position|velocity|effort`,
`<joint>.residual` (a group of its own, named like the channel: docs/method.md §7.1),
`com.x|y|z`, `com.vx|vy|vz`.
"""

from __future__ import annotations

import re

__all__ = ["COM_GROUP", "COM_VELOCITY_GROUP", "channel_groups", "is_channel"]

COM_GROUP = "com"
COM_VELOCITY_GROUP = "com_velocity"

_JOINT_KINDS = ("position", "velocity", "effort")
#: A joint's torque residual: its own group `<joint>.residual`, so joint groups keep d <= 3.
RESIDUAL_KIND = "residual"
_COM_POSITION = ("x", "y", "z")
_COM_VELOCITY = ("vx", "vy", "vz")
_CHANNEL = re.compile(
    r"^(?P<head>[^.]+)\.(?P<kind>position|velocity|effort|residual|x|y|z|vx|vy|vz)$"
)


def is_channel(column: str) -> bool:
    """True for the lake's signal columns (`<joint>.position`, `com.vx`, ...)."""
    m = _CHANNEL.match(column)
    if m is None:
        return False
    if m["head"] == "com":
        return m["kind"] in _COM_POSITION + _COM_VELOCITY
    return m["kind"] in (*_JOINT_KINDS, RESIDUAL_KIND)


def channel_groups(channels: list[str]) -> list[tuple[str, list[str]]]:
    """Group channel names, in order of first appearance.

    Returns [(group name, [member channel names in canonical order])]; joints order their
    members position, velocity, effort; a torque residual is a group of its own named like its
    channel; the CoM x, y, z (group "com") and vx, vy, vz (group "com_velocity"). Members
    absent from `channels` are left out.
    """
    order: list[str] = []
    members: dict[str, list[str]] = {}
    for ch in channels:
        m = _CHANNEL.match(ch)
        if m is None or not is_channel(ch):
            continue
        head, kind = m["head"], m["kind"]
        if head == "com":
            name = COM_GROUP if kind in _COM_POSITION else COM_VELOCITY_GROUP
        elif kind == RESIDUAL_KIND:
            name = ch
        else:
            name = head
        if name not in members:
            order.append(name)
            members[name] = []
        members[name].append(ch)
    kinds = (*_JOINT_KINDS, RESIDUAL_KIND, *_COM_POSITION, *_COM_VELOCITY)
    rank = {k: i for i, k in enumerate(kinds)}
    return [(g, sorted(members[g], key=lambda c: rank[c.rsplit(".", 1)[1]])) for g in order]
