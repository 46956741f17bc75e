"""Which physical fault explains a run's deviation: a small dictionary of fault hypotheses,
each fitted by least squares to the run's signed deviation from normal (docs/method.md §7.2).

Each hypothesis predicts, up to one unknown amplitude theta, how one physical fault moves the
cause channels (the torque residuals `<joint>.residual` and the positions), in raw units:

- `damping` at joint j: residual_j += theta * q-dot_j (theta N m s/rad, >= 0);
- `friction` at joint j: residual_j += theta * sign(q-dot_j) (theta N m, >= 0);
- `effort_gain` at joint j: residual_j += theta * effort_j (theta = gain - 1 over gain);
- `encoder_bias` at joint j: position_j += theta (rad) where joint j's velocity stays within
  its band (a bias moves the reading, not the robot);
- `link_mass` of the link below joint j (its child link): residual_a += theta * tau_a(link)
  at every joint a above the link, tau(link) the torque that link alone needs at the run's
  (q, q-dot, q-ddot) (pinocchio's joint-torque regressor times the link's inertial parameters;
  theta = scale - 1). With the measured foot wrenches in the residuals (§7.1) a heavier link
  shows at the joints between it and the pelvis, and nowhere else.

Divided by the normal band (the local standard deviation of each channel about the model's
mean, `deviation`), a hypothesis's signature s and the run's deviation d give the amplitude
theta = <s, d> / <s, s> and the explained sum of squares <s, d>^2 / <s, s>: how much of the
deviation (in squared standard deviations) this one cause accounts for. A joint's score is the
largest explained sum of squares of its hypotheses.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

if TYPE_CHECKING:
    from trajcheck.eval.detect.scoring import ScoringModel

__all__ = ["Explanation", "deviation", "explain", "link_torques", "signatures"]

#: Velocity (rad/s) over which the Coulomb friction's sign turns (tanh(q-dot / this)).
FRICTION_VELOCITY = 0.01
#: An encoder bias is fitted on the rows where the joint's velocity is within this many normal
#: standard deviations of its mean (a bias leaves the motion as it is).
BIAS_VELOCITY_BAND = 2.0
#: An encoder bias is constant: it must account for at least this share of its position
#: channel's squared deviation on the rows fitted (a joint the controller moves in reaction
#: is offset too, but by an amount that changes through the gait; measured: a bias 1.00, the
#: reactions to a heavier link 0.1-0.8, docs/method.md §7.2).
BIAS_MIN_SHARE = 0.9
#: The physically plausible amplitude of each kind (module docstring's units): link masses
#: 0.2-5 times nominal, sensor gains 0.2-5 (theta = 1 - 1 / gain), damping and friction as
#: the simulator's fault ranges, biases up to 0.2 rad. Fitted amplitudes are clipped to them
#: (constrained least squares), so a tiny link cannot explain a deviation by a 70-fold mass.
AMPLITUDE_RANGE = {
    "link_mass": (-0.8, 4.0),
    "effort_gain": (-4.0, 0.8),
    "damping": (0.0, 200.0),
    "friction": (0.0, 400.0),
    "encoder_bias": (-0.2, 0.2),
}


@dataclass(frozen=True)
class Explanation:
    """One hypothesis fitted to one run.

    kind: damping | friction | effort_gain | encoder_bias | link_mass; joint: the joint named
    (a link's parent joint); explained: explained sum of squares (squared normal standard
    deviations summed over rows and channels); amplitude: theta in the kind's units (module
    docstring); share: explained / the run's total squared deviation on the same channels.
    """

    kind: str
    joint: str
    explained: float
    amplitude: float
    share: float


def deviation(
    model: ScoringModel, t: np.ndarray, y: np.ndarray, offset_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """The run's signed deviation from the normal mean and the normal band, per channel.

    t: (N,) s; y: (N, C) raw values (NaN = missing); offset_s: the run's registration offset,
    seconds (model time = t + offset_s: the scorer's, `RunScores.offset_s`). Returns d: (N, C)
    (value - normal mean) / local standard deviation at the run's registered model time
    (§5.7; not projected per group as scoring does, §5.3: a projection in time would absorb
    part of a fault's signature into a time shift); band: (N, C) one local standard deviation
    in the channel's raw units. NaN where unknown.
    """
    cpu = model.to("cpu") if model.mean.device.type != "cpu" else model
    st = cpu.stats
    tt = torch.as_tensor(t, dtype=torch.float64)
    z = (torch.as_tensor(y, dtype=torch.float64) - cpu.mean) / cpu.scale
    tm = tt + offset_s
    value = cpu.curve.evaluate(tm)[0]  # (N, C) the normal mean curve
    node, inside = st.node(tm)
    cols, mask = cpu.columns.numpy(), cpu.mask.numpy()
    G = cols.shape[0]
    mean = st.mean[node].numpy()  # (N, G, d) the local mean about the curve
    sd = torch.diagonal(st.cov[node], dim1=-2, dim2=-1).sqrt().numpy()  # (N, G, d)
    N, C = y.shape
    d, band = np.full((N, C), np.nan), np.full((N, C), np.nan)
    scale = cpu.scale.numpy()
    zv = z.numpy() - value.numpy()
    for g in range(G):
        for i in np.flatnonzero(mask[g]):
            c = cols[g, i]
            d[:, c] = (zv[:, c] - mean[:, g, i]) / sd[:, g, i]
            band[:, c] = sd[:, g, i] * scale[c]
    d[~inside.numpy()] = np.nan
    return d, band


@functools.cache
def _fixed_base() -> tuple[Any, tuple[str, ...], np.ndarray]:
    """The shipped robot description with the pelvis fixed: (pinocchio model, joint names in
    its velocity order, (J, 10) each joint's child-link inertial parameters)."""
    import pinocchio as pin

    from trajcheck.core.robot import urdf_text

    model = pin.buildModelFromXML(urdf_text())
    names = tuple(model.names[1:])
    params = np.stack([model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)])
    return model, names, params


def link_torques(
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    joint_names: tuple[str, ...],
    at: np.ndarray | None = None,
) -> np.ndarray | None:
    """(N, J, J) torque (N m) at joint a (axis 1) that the child link of joint b (axis 2) alone
    needs at the run's motion, pelvis fixed upright (its motion is neglected: it pitches by
    ~1 degree and accelerates by ~0.3 m/s^2 in a walk, against g); None without pinocchio.

    t: (N,) s; q, qd: (N, J) rad, rad/s in `joint_names` order (the robot description's
    joints; missing ones are held at 0); q-ddot is the derivative of q-dot, smoothed over 25 ms;
    at: (N,) bool, the rows to compute (None: all; the others are NaN, as are rows with
    missing values).
    """
    try:
        import pinocchio as pin
    except ImportError:
        return None
    model, names, params = _fixed_base()
    N, nv = len(t), model.nv
    idx = [joint_names.index(n) if n in joint_names else -1 for n in names]
    qf, vf = np.zeros((N, nv)), np.zeros((N, nv))
    for k, i in enumerate(idx):
        if i >= 0:
            qf[:, k], vf[:, k] = q[:, i], qd[:, i]
    ok = np.isfinite(qf).all(1) & np.isfinite(vf).all(1)
    af = np.zeros((N, nv))
    if ok.sum() >= 3:
        af[ok] = _smoothed_rate(t[ok], vf[ok])
    data = model.createData()
    out = np.full((N, len(joint_names), len(joint_names)), np.nan)
    sel = [k for k, i in enumerate(idx) if i >= 0]
    dst = [idx[k] for k in sel]
    for n in np.flatnonzero(ok if at is None else ok & at):
        reg = pin.computeJointTorqueRegressor(model, data, qf[n], vf[n], af[n])
        per = np.einsum("vjp,jp->vj", reg.reshape(nv, nv, 10), params)  # (a, b)
        out[n][np.ix_(dst, dst)] = per[np.ix_(sel, sel)]
    return out


def _smoothed_rate(t: np.ndarray, v: np.ndarray, window_s: float = 0.025) -> np.ndarray:
    """(N, V) time derivative of v (N, V) by central differences, then a moving mean over
    window_s (the velocity reading's noise would otherwise dominate)."""
    a = np.gradient(v, t, axis=0)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    w = max(round(window_s / max(dt, 1e-9)), 1)
    if w <= 1:
        return a
    kernel = np.ones(w) / w
    pad = np.pad(a, ((w // 2, w - 1 - w // 2), (0, 0)), mode="edge")
    return np.stack([np.convolve(pad[:, c], kernel, mode="valid") for c in range(a.shape[1])], 1)


@dataclass(frozen=True)
class _Spec:
    kind: str
    joint: str
    #: channel index -> (N,) raw-unit signature (NaN = unknown)
    parts: dict[int, np.ndarray]
    #: (N,) rows the hypothesis may be fitted on, or None for all
    gate: np.ndarray | None = None


def signatures(
    channels: list[str],
    t: np.ndarray,
    y: np.ndarray,
    d: np.ndarray,
    at: np.ndarray | None = None,
) -> list[_Spec]:
    """The fault hypotheses the model's channels allow (module docstring), as raw-unit
    signatures. channels: (C,) names; t: (N,) s; y: (N, C) raw values; d: (N, C) `deviation`;
    at: (N,) bool, the rows the link masses' signatures are computed at (None: all)."""
    col = {c: i for i, c in enumerate(channels)}
    joints = [c.rpartition(".")[0] for c in channels if c.endswith(".residual")]
    specs: list[_Spec] = []
    for j in joints:
        r = col[f"{j}.residual"]
        v = col.get(f"{j}.velocity")
        e = col.get(f"{j}.effort")
        if v is not None:
            qd = y[:, v]
            specs.append(_Spec("damping", j, {r: qd}))
            specs.append(_Spec("friction", j, {r: np.tanh(qd / FRICTION_VELOCITY)}))
        if e is not None:
            specs.append(_Spec("effort_gain", j, {r: y[:, e]}))
    for c, i in col.items():
        j, _, kind = c.rpartition(".")
        if kind == "position":
            v = col.get(f"{j}.velocity")
            gate = (
                None
                if v is None
                else np.abs(np.nan_to_num(d[:, v], nan=np.inf)) <= BIAS_VELOCITY_BAND
            )
            specs.append(_Spec("encoder_bias", j, {i: np.ones(len(t))}, gate))
    specs += _mass_specs(col, joints, t, y, at)
    return specs


def _mass_specs(
    col: dict[str, int], joints: list[str], t: np.ndarray, y: np.ndarray, at: np.ndarray | None
) -> list[_Spec]:
    """A heavier child link of every joint with a residual whose chain the model's positions and
    velocities cover (`link_torques`); none without pinocchio."""
    names = tuple(j for j in joints if f"{j}.position" in col and f"{j}.velocity" in col)
    if not names:
        return []
    q = y[:, [col[f"{j}.position"] for j in names]]
    qd = y[:, [col[f"{j}.velocity"] for j in names]]
    tau = link_torques(t, q, qd, names, at)
    if tau is None:
        return []
    out = []
    for b, jb in enumerate(names):
        load = tau[:, :, b]  # (N, J) at every joint
        rms = np.sqrt(np.nanmean(load**2, axis=0))
        parts = {col[f"{ja}.residual"]: load[:, a] for a, ja in enumerate(names)
                 if rms[a] > 1e-6 * max(rms.max(), 1e-12)}  # fmt: skip
        if parts:
            out.append(_Spec("link_mass", jb, parts))
    return out


def explain(
    d: np.ndarray, band: np.ndarray, specs: list[_Spec], rows: np.ndarray
) -> list[Explanation]:
    """Each hypothesis fitted to the run's deviation on `rows` (N,) bool, best first.

    d, band: (N, C) from `deviation`; specs: from `signatures`. The amplitude is clipped to
    `AMPLITUDE_RANGE` (the explained sum of squares is then 2 theta <s, d> - theta^2 <s, s>);
    an encoder bias that explains less than `BIAS_MIN_SHARE` of its channel explains nothing.
    """
    out = []
    for sp in specs:
        keep = rows if sp.gate is None else rows & sp.gate
        sd = ss = dd = 0.0
        for c, sig in sp.parts.items():
            s = sig[keep] / band[keep, c]
            x = d[keep, c]
            ok = np.isfinite(s) & np.isfinite(x)
            sd += float(s[ok] @ x[ok])
            ss += float(s[ok] @ s[ok])
            dd += float(x[ok] @ x[ok])
        if ss <= 0:
            continue
        lo, hi = AMPLITUDE_RANGE[sp.kind]
        theta = min(max(sd / ss, lo), hi)
        gain = max(2 * theta * sd - theta * theta * ss, 0.0)
        share = gain / dd if dd > 0 else 0.0
        if sp.kind == "encoder_bias" and share < BIAS_MIN_SHARE:
            gain = 0.0
        out.append(Explanation(sp.kind, sp.joint, gain, theta, share))
    out.sort(key=lambda e: -e.explained)
    return out
