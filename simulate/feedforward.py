"""Feed-forward torques from a nominal, position-controlled pass over the walking plan.

The pass replays the plan with PyBullet's position motors on the healthy robot and records the
torques they applied; the torque-controlled runs then add PD on top (controller.py). The base
is free in the pass, except sideways: a soft spring holds the pelvis on the plan's y. A free
replay has no lateral balance of its own: it drifts from the plan's sway (measured: pelvis y
+0.049 m against +0.013 planned in the closing step, then rocking +-0.04 m from foot to foot
in the final stand), and its torques would carry the rocking into every run. The spring's
force is the plan's lateral error, small where the plan is consistent. The pass
depends only on seed-independent inputs, so it is computed once per (plan parameters, robot,
PyBullet version) and cached as a plain .npz (no pickle) under the cache directory.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import scipy.signal

from trajcheck.core.files import atomic_write
from trajcheck.core.robot import urdf_text
from trajcheck.simulate.bullet import pybullet
from trajcheck.simulate.controller import EFFORT_LIMITS
from trajcheck.simulate.gait import GaitParams, GaitPlan, plan_walk
from trajcheck.simulate.world import World

__all__ = ["Nominal", "cache_dir", "nominal", "nominal_pass"]

#: Bump when the plan or the pass changes in a way the key does not capture.
_CACHE_VERSION = 4
#: The nominal pass's lateral spring on the pelvis: N/m and N s/m (critically damped for the
#: robot's 90 kg, natural frequency about 2.4 Hz, slower than a step's weight transfer).
LATERAL_HOLD_K = 20000.0
LATERAL_HOLD_C = 2700.0


class Nominal:
    """A plan and its feed-forward torques tau_ff (T, J) N m, sampled like the plan."""

    def __init__(self, plan: GaitPlan, tau_ff: np.ndarray) -> None:
        self.plan = plan
        self.tau_ff = tau_ff


def cache_dir() -> Path:
    """Where computed nominal passes live: $TRAJCHECK_CACHE_DIR, else ~/.cache/trajcheck."""
    env = os.environ.get("TRAJCHECK_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "trajcheck"


#: The modules whose code makes the plan and the pass: their bytes key the cache, so a changed
#: walker regenerates its plans by itself.
_WALKER_SOURCES = ("gait.py", "feedforward.py", "world.py", "controller.py", "sensors.py")


def _walker_digest() -> str:
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for name in _WALKER_SOURCES:
        digest.update((here / name).read_bytes())
    return digest.hexdigest()


def _key(params: GaitParams) -> str:
    blob = json.dumps(
        {
            "params": params.as_dict(),
            "urdf": hashlib.sha256(urdf_text().encode()).hexdigest(),
            "pybullet": pybullet.getAPIVersion(),
            "numpy": np.__version__,
            "walker": _walker_digest(),
            "version": _CACHE_VERSION,
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def nominal_pass(plan: GaitPlan, settle_s: float = 1.0, cutoff_hz: float = 15.0) -> np.ndarray:
    """Replay `plan` with position motors; the applied torques (T, J) N m.

    The robot first settles on the ground for settle_s (not recorded), so the contact
    transient is not replayed as feed-forward; the torques are then low-pass filtered
    (zero phase, cutoff_hz) to keep the contact solver's step-to-step noise out.
    """
    sim = World(plan.params.pelvis_height)
    y_ref = plan.base_y
    vy_ref = np.gradient(y_ref, plan.params.dt)
    try:
        sim.reset(plan.q[0], pelvis_position(plan, 0))
        for _ in range(round(settle_s / plan.params.dt)):
            sim.position_control(plan.q[0], plan.qd[0] * 0.0, EFFORT_LIMITS)
            _hold(sim, y_ref[0], 0.0)
            sim.step()
        tau = np.empty_like(plan.q)
        for k in range(len(plan.t)):
            sim.position_control(plan.q[k], plan.qd[k], EFFORT_LIMITS)
            _hold(sim, y_ref[k], vy_ref[k])
            sim.step()
            tau[k] = sim.applied_torques()
    finally:
        sim.close()
    b, a = scipy.signal.butter(2, cutoff_hz * 2 * plan.params.dt)
    return scipy.signal.filtfilt(b, a, tau, axis=0)


def pelvis_position(plan: GaitPlan, k: int) -> np.ndarray:
    """The planned pelvis position (3,) m at plan sample k."""
    return np.array([plan.base[k, 0], plan.base_y[k], plan.base[k, 1]])


def _hold(sim: World, y_ref: float, vy_ref: float) -> None:
    """The pass's lateral spring: a force along y on the pelvis toward the plan's y."""
    pos, _, vel, _ = sim.base()
    force = LATERAL_HOLD_K * (y_ref - pos[1]) + LATERAL_HOLD_C * (vy_ref - vel[1])
    sim.push(np.array([0.0, force, 0.0]))


_FIELDS = ("t", "q", "qd", "base", "com", "zmp", "stance", "swing", "feet", "step_starts",
           "base_y", "zmp_y", "legs")  # fmt: skip


def _save(path: Path, nom: Nominal) -> None:
    arrays = {name: getattr(nom.plan, name) for name in _FIELDS}

    def write(tmp: Path) -> None:
        with tmp.open("wb") as fh:  # a file object: np.savez would append .npz to a name
            np.savez(fh, tau_ff=nom.tau_ff, **arrays)

    atomic_write(path, write)  # parallel workers never see half a file


def _load(path: Path, params: GaitParams) -> Nominal | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in _FIELDS}
            tau_ff = data["tau_ff"]
    except (OSError, KeyError, ValueError):
        return None  # missing or damaged: recompute
    return Nominal(GaitPlan(params, **arrays), tau_ff)


@functools.lru_cache(maxsize=8)
def nominal(params: GaitParams) -> Nominal:
    """The plan and feed-forward for `params`: from memory, the disk cache, or computed."""
    path = cache_dir() / f"nominal-{_key(params)}.npz"
    cached = _load(path, params)
    if cached is not None:
        return cached
    plan = plan_walk(params)
    nom = Nominal(plan, nominal_pass(plan))
    with contextlib.suppress(OSError):  # a read-only home: recompute next time
        _save(path, nom)
    return nom
