"""Derived centre-of-mass channels of any profiled robot, by the structure-of-arrays chain.

World frame when the source carries the base pose (odometry); otherwise the stance foot's frame
as the paper computes it without a base pose, for a profile that names its feet, or the root
link's frame for one that does not (a fixed-base arm's root is its mount). Velocities are exact
time derivatives along the measured joint velocities, not finite differences. Rows with a
missing input give null outputs. The chain is `trajcheck.core.chain.ComChain` (numba, CPU),
checked in tests against pytorch-kinematics (`trajcheck.core.kinematics`).
"""

from __future__ import annotations

import functools

import numpy as np

from trajcheck.core.chain import ComChain
from trajcheck.core.errors import CoreError
from trajcheck.ingest.channels import Piece
from trajcheck.ingest.errors import ProfileError
from trajcheck.ingest.profiles import RobotProfile

#: Samples per batch: bounds the copies of q, qd and the base made for the chain.
BATCH = 4096

COM_FRAME_WORLD = "world"
COM_FRAME_STANCE = "stance_foot"
COM_FRAME_ROOT = "root_link"


def _chain(profile: RobotProfile) -> ComChain:
    if profile.urdf is None:
        raise ProfileError(f"profile {profile.name!r} has no robot description: no CoM")
    return _built(profile.name, profile.urdf, profile.joint_names, profile.com_links, profile.feet)


@functools.lru_cache(maxsize=8)
def _built(name: str, urdf: str, joints: tuple, com_links: tuple | None, feet: tuple) -> ComChain:
    from trajcheck.core.urdf import parse_urdf

    try:
        return ComChain(parse_urdf(urdf, name), joints, com_links, feet)
    except CoreError as err:
        raise ProfileError(f"profile {name!r}: {err}") from err


def com_frame(piece: Piece, profile: RobotProfile) -> str:
    """The frame `com_values` uses for this piece of a run of `profile`'s robot."""
    if piece.base is not None:
        return COM_FRAME_WORLD
    return COM_FRAME_STANCE if profile.feet else COM_FRAME_ROOT


def com_values(
    piece: Piece,
    profile: RobotProfile,
    joint_names: tuple[str, ...] | None = None,
    *,
    device: str | None = None,
) -> np.ndarray:
    """(K, 6) com.x, y, z (m) and com.vx, vy, vz (m/s) for a cleaned piece.

    joint_names: the piece's joint order (axis 1 of `piece.joints`), default the profile's.
    device: accepted for compatibility; the chain runs on the CPU (it replaced a torch path
    that was ~10x slower there and gained nothing on a GPU at ingest's batch sizes).
    """
    del device
    chain = _chain(profile)
    names = profile.joint_names if joint_names is None else joint_names
    cols = [names.index(n) for n in chain.joint_names]
    out = np.empty((len(piece), 6))
    for s in range(0, len(piece), BATCH):
        sl = slice(s, s + BATCH)
        q = piece.joints[sl][:, cols, 0]
        qd = piece.joints[sl][:, cols, 1]
        if piece.base is not None:
            base = piece.base[sl]
            pos, vel = chain.world13(q, qd, base, twist_in_child=piece.twist_in_child)
        elif profile.feet:
            pos, vel = chain.stance(q, qd)
        else:
            pos, vel = chain.root(q, qd)
        out[sl, :3] = pos
        out[sl, 3:] = vel
    return out


def reported(piece: Piece, seen: np.ndarray | None) -> np.ndarray:
    """(J,) bool: the joints with a position in `piece` or in the pieces before (`seen`)."""
    now = ~np.isnan(piece.joints[:, :, 0]).all(axis=0)
    return now if seen is None else seen | now


def unreported_note(profile: RobotProfile, seen: np.ndarray | None) -> str | None:
    """The run note when a joint the CoM needs (one that moves a CoM link or a foot) never had
    a position, so that the CoM is null throughout; else None."""
    if seen is None or seen.all():
        return None
    needed = set(_chain(profile).needed_joints)
    missing = [n for n, ok in zip(profile.joint_names, seen, strict=True) if not ok and n in needed]
    if not missing:
        return None
    more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
    return (
        f"no CoM: the log never gives a position of {', '.join(missing[:5])}{more} "
        f"(robot {profile.name}); a profile's com_links can leave out the links they move"
    )
