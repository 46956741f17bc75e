"""Centre of mass of any URDF robot for many samples at once: a structure-of-arrays chain.

The URDF's tree is compiled once into per-link arrays in tree order (parent index, joint kind,
column of q, joint origin rotation and position, axis, mass weight, link CoM); one compiled
numba loop then runs over the samples and, for each, down the links: a link's rotation and
origin from its parent's and its joint's (Rodrigues' formula for a hinge), its angular
velocity and origin velocity with them (w_child = w_parent + a qd for a hinge; v_child =
v_parent + w_parent x r, + a qd for a slider): exact time derivatives, like forward-mode
differentiation, not finite differences. The CoM is the mass-weighted mean of the chosen links'
CoMs. `trajcheck.core.kinematics.CenterOfMass` (pytorch-kinematics) computes the same
quantities and is the oracle in tests (to 1e-9 m); this chain is ~65x faster (benchmarks.md).
The kernel is compiled on first use and cached (numba `cache=True`).

Frames: the root link's frame (`root`), the stance foot's frame (`stance`: the lowest of the
feet in the root frame, the root taken as level, as the paper computes it without a base
pose), or the world (`world`: the root's pose from odometry applied on top). Rows with a
missing (NaN) input give NaN rows: nothing is invented for missing samples.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from trajcheck.core.errors import KinematicsError
from trajcheck.core.urdf import UrdfModel, rpy_matrix

__all__ = ["ComChain"]

_HINGE, _SLIDER, _FIXED = 0, 1, 2
_ROOT, _STANCE, _WORLD = 0, 1, 2  # the kernel's output frames
_KIND = {"revolute": _HINGE, "continuous": _HINGE, "prismatic": _SLIDER, "fixed": _FIXED}


class ComChain:
    """CoM and CoM velocity of a URDF robot from joint positions and velocities.

    chain = ComChain(parse_urdf(text), joint_names, com_links, feet)
    chain.root(q, qd)          # (B, 3) m and (B, 3) m/s, root link's frame
    chain.stance(q, qd)        # the same in the stance foot's frame
    chain.world(q, qd, pos, quat, lin, ang)   # in the world, from the base pose and twist

    joint_names: the columns of q and qd (every movable joint of the URDF, any order).
    com_links: the links whose mass counts (default: every link with a mass); a joint that
        moves none of them nor a foot (`needed_joints` lists the others) may be NaN.
    feet: links for the stance frame (none: `stance` is refused).
    """

    def __init__(
        self,
        model: UrdfModel,
        joint_names: Sequence[str] | None = None,
        com_links: Sequence[str] | None = None,
        feet: Sequence[str] = (),
    ) -> None:
        movable = [j.name for j in model.movable]
        self.joint_names = tuple(movable if joint_names is None else joint_names)
        if sorted(self.joint_names) != sorted(movable):
            raise KinematicsError(
                f"robot {model.name!r}: q's columns must be its movable joints {movable}, "
                f"got {list(self.joint_names)}"
            )
        self.links, parent, kind, col, R0, p0, axis = _compile(model, self.joint_names)
        index = {n: i for i, n in enumerate(self.links)}
        chosen = model.massive_links if com_links is None else tuple(com_links)
        unknown = [n for n in (*chosen, *feet) if n not in index]
        if unknown:
            raise KinematicsError(f"robot {model.name!r} has no link {unknown[0]!r}")
        masses = np.array([model.link(n).mass for n in chosen])
        if not chosen or masses.sum() <= 0:
            raise KinematicsError(f"robot {model.name!r}: the CoM links have no mass")
        self.com_links = chosen
        self.total_mass = float(masses.sum())
        weight, com = np.zeros(len(self.links)), np.zeros((len(self.links), 3))
        for n, m in zip(chosen, masses, strict=True):
            weight[index[n]] = m / self.total_mass
            com[index[n]] = model.link(n).com
        #: The chain as structure of arrays, one row a link in tree order (see `_kernel`).
        self.feet = tuple(feet)
        self._feet_idx = [index[n] for n in feet]
        # The joints between the root and a CoM link or a foot: only their values matter (a
        # gripper left out of com_links may be missing from the log).
        needed = np.zeros(len(self.links), dtype=bool)
        for i in [*(index[n] for n in chosen), *self._feet_idx]:
            while i and not needed[i]:
                needed[i], i = True, int(parent[i])
        need = np.array(sorted(int(col[i]) for i in np.flatnonzero(needed) if col[i] >= 0))
        self.needed_joints = tuple(self.joint_names[c] for c in need)
        self._arrays = (need.astype(np.int64), parent, kind, col, R0, p0, axis, weight, com)

    # -- public API ---------------------------------------------------------------------------
    def _check(self, name: str, x: np.ndarray, cols: int) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != cols:
            what = " in the order of joint_names" if name in ("q", "qd") else ""
            raise KinematicsError(f"{name} has shape {x.shape}, expected (B, {cols}){what}")
        return x

    def _run(
        self, q: np.ndarray, qd: np.ndarray, mode: int, base: np.ndarray, child: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        J = len(self.joint_names)
        q, qd = self._check("q", q, J), self._check("qd", qd, J)
        if qd.shape[0] != q.shape[0] or (mode == _WORLD and base.shape[0] != q.shape[0]):
            raise KinematicsError(f"q has {q.shape[0]} rows; give qd and the base pose as many")
        pos, vel = np.empty((q.shape[0], 3)), np.empty((q.shape[0], 3))
        feet = np.asarray(self._feet_idx, dtype=np.int64)
        _kernel(q, qd, mode, base, child, *self._arrays, feet, pos, vel)
        return pos, vel

    def root(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CoM (B, 3) m and velocity (B, 3) m/s in the root link's frame.

        q, qd: (B, J) rad (m for a slider), rad/s, columns in `joint_names` order.
        """
        return self._run(q, qd, _ROOT, np.empty((0, 13)), False)

    def stance(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CoM and velocity in the stance foot's frame, (B, 3) m and m/s.

        The stance foot is, sample by sample, the foot lowest in the root frame (z; the first
        of `feet` on a tie); the derivative is that of the chosen foot's frame.
        """
        if not self._feet_idx:
            raise KinematicsError("this robot's profile names no feet: no stance-foot frame")
        return self._run(q, qd, _STANCE, np.empty((0, 13)), False)

    def world(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        pos: np.ndarray,
        quat: np.ndarray,
        lin: np.ndarray,
        ang: np.ndarray,
        *,
        twist_in_child: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """CoM (B, 3) m and velocity (B, 3) m/s in the world.

        pos: (B, 3) m, root origin; quat: (B, 4) x, y, z, w, root orientation; lin, ang:
        (B, 3) m/s, rad/s, the root's twist, in the root frame when `twist_in_child` (ROS
        odometry, REP 105), else in the world. c_w = R c + p; v_w = v + w x (R c) + R c'.
        """
        named = (("base_pos", pos, 3), ("base_quat", quat, 4), ("lin", lin, 3), ("ang", ang, 3))
        parts = [self._check(n, x, k) for n, x, k in named]
        return self.world13(q, qd, np.concatenate(parts, axis=1), twist_in_child=twist_in_child)

    def world13(
        self, q: np.ndarray, qd: np.ndarray, base: np.ndarray, *, twist_in_child: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """`world` with the base as one (B, 13) array: position, quaternion x y z w, linear
        and angular velocity (the order of odometry, `trajcheck.ingest.channels.BASE_FIELDS`)."""
        return self._run(q, qd, _WORLD, self._check("base", base, 13), twist_in_child)


def _compile(model: UrdfModel, joint_names: tuple[str, ...]) -> tuple:
    """Links in tree order from the root (parents first), and per link: its parent's index,
    joint kind, column of q (-1: fixed), joint origin rotation (3, 3) and position (3,) in the
    parent frame, unit axis (3,); row 0 (the root) is unused."""
    col = {n: i for i, n in enumerate(joint_names)}
    below: dict[str, list] = {}
    for j in model.joints:
        below.setdefault(j.parent, []).append(j)
    links, rows = [model.root], [(0, _FIXED, -1, np.eye(3), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))]
    index = {model.root: 0}
    k = 0
    while k < len(links):
        for j in below.get(links[k], []):
            kind = _KIND[j.kind]
            c = -1 if kind == _FIXED else col[j.name]
            rows.append((index[j.parent], kind, c, rpy_matrix(j.rpy), j.xyz, j.axis))
            index[j.child] = len(links)
            links.append(j.child)
        k += 1
    missing = [lk.name for lk in model.links if lk.name not in index]
    if missing:
        raise KinematicsError(f"robot {model.name!r}: links not connected to the root {missing}")
    parent, kind, cols, R0, p0, axis = zip(*rows, strict=True)
    ints = (np.array(x, dtype=np.int64) for x in (parent, kind, cols))
    floats = (np.array(x, dtype=np.float64) for x in (R0, p0, axis))
    return (tuple(links), *ints, *floats)


@njit(cache=True)
def _kernel(  # pragma: no cover - compiled
    q, qd, mode, base, child, need, parent, kind, col, R0, p0, axis, weight, com, feet, out_p, out_v
):
    """CoM (B, 3) and its velocity (B, 3) into out_p, out_v, in the frame `mode` says: the
    root's, the lowest of `feet` (link indices), or the world's from `base` (B, 13; its twist in
    the root frame when `child`). One sample at a time, every link's rotation R, origin p,
    angular velocity w and origin velocity v kept in (L, 3[, 3]) arrays; a hinge turns by
    Rodrigues' formula, R = M (I + sin(q) K + (1 - cos(q)) K^2). A NaN among a sample's
    positions (q[need], base pose) makes both outputs NaN, among its velocities the velocity
    only; the other joints move links that count for nothing."""
    L = parent.shape[0]
    R = np.zeros((L, 3, 3))
    p = np.zeros((L, 3))
    w = np.zeros((L, 3))
    v = np.zeros((L, 3))
    M = np.empty((3, 3))
    E = np.empty((3, 3))
    a = np.empty(3)
    d = np.empty(3)
    for r in range(3):
        R[0, r, r] = 1.0
    for b in range(q.shape[0]):
        pose_bad = _any_nan(q[b], need) or (mode == _WORLD and np.isnan(base[b, :7]).any())
        if pose_bad:
            out_p[b] = np.nan
            out_v[b] = np.nan
            continue
        twist_bad = _any_nan(qd[b], need) or (mode == _WORLD and np.isnan(base[b, 7:]).any())
        c0 = c1 = c2 = 0.0
        v0 = v1 = v2 = 0.0
        for i in range(1, L):
            P = parent[i]
            for r in range(3):  # M = R_P R0; p = p_P + R_P p0; a = M axis
                for k in range(3):
                    M[r, k] = (
                        R[P, r, 0] * R0[i, 0, k]
                        + R[P, r, 1] * R0[i, 1, k]
                        + R[P, r, 2] * R0[i, 2, k]
                    )
                p[i, r] = (
                    p[P, r] + R[P, r, 0] * p0[i, 0] + R[P, r, 1] * p0[i, 1] + R[P, r, 2] * p0[i, 2]
                )
            for r in range(3):
                a[r] = M[r, 0] * axis[i, 0] + M[r, 1] * axis[i, 1] + M[r, 2] * axis[i, 2]
            x = q[b, col[i]] if kind[i] != _FIXED else 0.0
            xd = qd[b, col[i]] if kind[i] != _FIXED and not twist_bad else 0.0
            if kind[i] == _HINGE:
                s, c = np.sin(x), 1.0 - np.cos(x)
                ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
                E[0, 0], E[0, 1], E[0, 2] = (
                    1.0 - c * (uy * uy + uz * uz),
                    -s * uz + c * ux * uy,
                    s * uy + c * ux * uz,
                )
                E[1, 0], E[1, 1], E[1, 2] = (
                    s * uz + c * ux * uy,
                    1.0 - c * (ux * ux + uz * uz),
                    -s * ux + c * uy * uz,
                )
                E[2, 0], E[2, 1], E[2, 2] = (
                    -s * uy + c * ux * uz,
                    s * ux + c * uy * uz,
                    1.0 - c * (ux * ux + uy * uy),
                )
                for r in range(3):
                    for k in range(3):
                        R[i, r, k] = M[r, 0] * E[0, k] + M[r, 1] * E[1, k] + M[r, 2] * E[2, k]
            else:
                R[i] = M
            if kind[i] == _SLIDER:
                for r in range(3):
                    p[i, r] += a[r] * x
            for r in range(3):
                d[r] = p[i, r] - p[P, r]
            # v_i = v_P + w_P x (p_i - p_P) (+ a qd for a slider); w_i = w_P (+ a qd for a hinge)
            v[i, 0] = v[P, 0] + w[P, 1] * d[2] - w[P, 2] * d[1]
            v[i, 1] = v[P, 1] + w[P, 2] * d[0] - w[P, 0] * d[2]
            v[i, 2] = v[P, 2] + w[P, 0] * d[1] - w[P, 1] * d[0]
            for r in range(3):
                w[i, r] = w[P, r] + (a[r] * xd if kind[i] == _HINGE else 0.0)
                v[i, r] += a[r] * xd if kind[i] == _SLIDER else 0.0
        for i in range(L):
            m = weight[i]
            if m == 0.0:
                continue
            for r in range(3):  # r = R_i c_i, the link's CoM offset in the root frame
                d[r] = R[i, r, 0] * com[i, 0] + R[i, r, 1] * com[i, 1] + R[i, r, 2] * com[i, 2]
            c0 += m * (p[i, 0] + d[0])
            c1 += m * (p[i, 1] + d[1])
            c2 += m * (p[i, 2] + d[2])
            v0 += m * (v[i, 0] + w[i, 1] * d[2] - w[i, 2] * d[1])
            v1 += m * (v[i, 1] + w[i, 2] * d[0] - w[i, 0] * d[2])
            v2 += m * (v[i, 2] + w[i, 0] * d[1] - w[i, 1] * d[0])
        if mode == _ROOT:
            out_p[b, 0], out_p[b, 1], out_p[b, 2] = c0, c1, c2
            out_v[b, 0], out_v[b, 1], out_v[b, 2] = v0, v1, v2
        elif mode == _STANCE:
            f = feet[0]
            for k in range(1, feet.shape[0]):  # the lowest foot; the first on a tie
                if p[feet[k], 2] < p[f, 2]:
                    f = feet[k]
            # R_f^T (c - p_f) and R_f^T (c' - v_f - w_f x (c - p_f))
            d[0], d[1], d[2] = c0 - p[f, 0], c1 - p[f, 1], c2 - p[f, 2]
            e0 = v0 - v[f, 0] - (w[f, 1] * d[2] - w[f, 2] * d[1])
            e1 = v1 - v[f, 1] - (w[f, 2] * d[0] - w[f, 0] * d[2])
            e2 = v2 - v[f, 2] - (w[f, 0] * d[1] - w[f, 1] * d[0])
            for k in range(3):
                out_p[b, k] = R[f, 0, k] * d[0] + R[f, 1, k] * d[1] + R[f, 2, k] * d[2]
                out_v[b, k] = R[f, 0, k] * e0 + R[f, 1, k] * e1 + R[f, 2, k] * e2
        else:
            _to_world(base[b], child, c0, c1, c2, v0, v1, v2, M, out_p[b], out_v[b])
        if twist_bad:
            out_v[b] = np.nan


@njit(cache=True)
def _any_nan(row, idx):  # pragma: no cover - compiled
    """Whether row[idx] holds a NaN (without the copy fancy indexing makes)."""
    for c in idx:  # noqa: SIM110 - a generator in any() does not compile in numba
        if np.isnan(row[c]):
            return True
    return False


@njit(cache=True)
def _to_world(base, child, c0, c1, c2, v0, v1, v2, Rb, out_p, out_v):  # pragma: no cover - compiled
    """c_w = R c + p and v_w = v_b + w_b x (R c) + R c' for one sample; `Rb` is scratch."""
    x, y, z, w = base[3], base[4], base[5], base[6]
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    Rb[0, 0], Rb[0, 1], Rb[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    Rb[1, 0], Rb[1, 1], Rb[1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    Rb[2, 0], Rb[2, 1], Rb[2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    r = np.empty(3)
    lin = np.empty(3)
    ang = np.empty(3)
    for k in range(3):
        r[k] = Rb[k, 0] * c0 + Rb[k, 1] * c1 + Rb[k, 2] * c2
        if child:  # the twist in the root frame: rotate it into the world
            lin[k] = Rb[k, 0] * base[7] + Rb[k, 1] * base[8] + Rb[k, 2] * base[9]
            ang[k] = Rb[k, 0] * base[10] + Rb[k, 1] * base[11] + Rb[k, 2] * base[12]
        else:
            lin[k], ang[k] = base[7 + k], base[10 + k]
    for k in range(3):
        out_p[k] = r[k] + base[k]
        out_v[k] = lin[k] + Rb[k, 0] * v0 + Rb[k, 1] * v1 + Rb[k, 2] * v2
    out_v[0] += ang[1] * r[2] - ang[2] * r[1]
    out_v[1] += ang[2] * r[0] - ang[0] * r[2]
    out_v[2] += ang[0] * r[1] - ang[1] * r[0]
