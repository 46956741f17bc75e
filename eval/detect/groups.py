"""Channel groups: the position, velocity and effort of one joint; the CoM; its velocity.

A group is the unit of the normal projection and of the per-joint Mahalanobis score
(docs/method.md §5.2). Names follow the lake's columns: `<joint>.position|velocity|effort`,
`com.x|y|z`, `com.vx|vy|vz`.
"""

from __future__ import annotations

import re

__all__ = ["COM_GROUP", "COM_VELOCITY_GROUP", "channel_groups", "is_channel"]

COM_GROUP = "com"
COM_VELOCITY_GROUP = "com_velocity"

_JOINT_KINDS = ("position", "velocity", "effort")
_COM_POSITION = ("x", "y", "z")
_COM_VELOCITY = ("vx", "vy", "vz")
_CHANNEL = re.compile(r"^(?P<head>[^.]+)\.(?P<kind>position|velocity|effort|x|y|z|vx|vy|vz)$")


def is_channel(column: str) -> bool:
    """True for the lake's signal columns (`<joint>.position`, `com.vx`, ...)."""
    m = _CHANNEL.match(column)
    if m is None:
        return False
    if m["head"] == "com":
        return m["kind"] in _COM_POSITION + _COM_VELOCITY
    return m["kind"] in _JOINT_KINDS


def channel_groups(channels: list[str]) -> list[tuple[str, list[str]]]:
    """Group channel names, in order of first appearance.

    Returns [(group name, [member channel names in canonical order])]; joints order their
    members position, velocity, effort; the CoM x, y, z (group "com") and vx, vy, vz (group
    "com_velocity"). Members absent from `channels` are left out.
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
        else:
            name = head
        if name not in members:
            order.append(name)
            members[name] = []
        members[name].append(ch)
    rank = {k: i for i, k in enumerate(_JOINT_KINDS + _COM_POSITION + _COM_VELOCITY)}
    return [(g, sorted(members[g], key=lambda c: rank[c.rsplit(".", 1)[1]])) for g in order]
