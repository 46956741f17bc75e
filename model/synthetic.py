"""Synthetic gait-like runs with known truth: irregular, shifted, truncated, bursty dropouts.

The canonical behaviour (model time s, seconds): stand still, ramp into a periodic gait (with
a second harmonic and a slow drift, so that time shifts are identifiable), walk, ramp out,
stand. Each run sees it on its own clock, `s = scale_r * t + offset_r`, samples it at its own
rate with jitter, starts and stops at its own times and loses bursts of samples.

Used by the tests, the benchmark and `trajcheck demo`; deterministic for a given seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Channel kinds cycle through these: (name, amplitude, offset, noise standard deviation).
_KINDS = (
    ("position", 0.5, 0.3, 0.003),  # rad
    ("velocity", 3.0, 0.0, 0.03),  # rad/s
    ("effort", 40.0, 5.0, 0.8),  # N m
)

#: Gait timing on the model axis, seconds.
STAND_END_S = 1.0
WALK_END_S = 9.0
RAMP_S = 0.8
STEP_HZ = 0.9


@dataclass(frozen=True)
class SyntheticRuns:
    """runs: list of (t (N_r,) s, Y (N_r, C)); offsets, scales: (R,) truth, s = scale t + offset;
    rates_hz: (R,); channel_names: (C,); noise: (C,) standard deviation per channel."""

    runs: list[tuple[np.ndarray, np.ndarray]]
    offsets: np.ndarray
    scales: np.ndarray
    rates_hz: np.ndarray
    channel_names: tuple[str, ...]
    noise: np.ndarray
    phases: np.ndarray = field(repr=False)

    def truth(self, s: np.ndarray) -> np.ndarray:
        """Noise-free channels at model times s (P,) -> (P, C)."""
        return gait_signal(s, self.phases)

    def pooled(self, min_gap_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Every run's samples on the true model time, sorted: s (N,) seconds, Y (N, C).

        min_gap_s: drop each sample that follows the one before it by min_gap_s or less (pooled
        runs put samples nanoseconds apart; exact oracles such as scipy's banded solver lose
        accuracy on such near-ties). None keeps every sample.
        """
        pairs = zip(self.runs, self.offsets, self.scales, strict=True)
        s = np.concatenate([k * t + o for (t, _), o, k in pairs])
        Y = np.concatenate([Y for _, Y in self.runs])
        order = np.argsort(s)
        s, Y = s[order], Y[order]
        if min_gap_s is None:
            return s, Y
        keep = np.r_[True, np.diff(s) > min_gap_s]
        return s[keep], Y[keep]


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def _envelope(s: np.ndarray) -> np.ndarray:
    up = _smoothstep((s - STAND_END_S) / RAMP_S)
    down = 1.0 - _smoothstep((s - WALK_END_S + RAMP_S) / RAMP_S)
    return up * down


def gait_signal(s: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """Noise-free gait-like channels: s (P,) model seconds, phases (C,) rad -> (P, C).

    Channel c has the kind `_KINDS[c % 3]`: a phase-shifted step cycle with a second harmonic,
    switched on and off smoothly, plus a slow drift; velocity channels are ~the derivative of a
    position-like signal in scale, efforts are large (N m) so that channels need their own rho.
    """
    s = np.asarray(s, dtype=np.float64)[:, None]
    C = phases.shape[0]
    kinds = np.arange(C) % len(_KINDS)
    amp = np.array([_KINDS[k][1] for k in kinds])
    base = np.array([_KINDS[k][2] for k in kinds])
    w = 2.0 * np.pi * STEP_HZ
    cycle = np.sin(w * (s - STAND_END_S) + phases) + 0.35 * np.sin(2.0 * w * s + 2.0 * phases)
    drift = 0.15 * np.tanh((s - 5.0) / 2.0) + 0.1 * _smoothstep((s - STAND_END_S) / 2.0)
    return base + amp * (_envelope(s) * cycle + drift)


def _bursty_keep(n: int, dropout: float, burst: float, rng: np.random.Generator) -> np.ndarray:
    """Boolean keep mask (n,) with a fraction `dropout` lost in bursts of mean length `burst`."""
    if dropout <= 0.0:
        return np.ones(n, dtype=bool)
    mean_keep = burst * (1.0 - dropout) / dropout
    keep = np.empty(n, dtype=bool)
    pos, keeping = 0, bool(rng.random() > dropout)
    while pos < n:
        length = 1 + int(rng.geometric(1.0 / (mean_keep if keeping else burst)))
        keep[pos : pos + length] = keeping
        pos += length
        keeping = not keeping
    return keep


def make_runs(
    n_runs: int = 10,
    *,
    n_channels: int = 6,
    duration_s: float = 10.0,  # of each run's clock, before truncation
    rates_hz: tuple[float, float] = (200.0, 1000.0),
    max_offset_s: float = 0.5,  # offsets uniform in [0, max_offset_s]
    dropout: float = 0.3,  # fraction of samples lost, in bursts
    burst_samples: float = 25.0,  # mean burst length
    truncate_s: float = 1.0,  # a run starts up to this late and stops up to this early
    time_scale: float = 0.0,  # scales uniform in [1 - time_scale, 1 + time_scale]
    jitter: float = 0.2,  # sample-time jitter, in sample periods
    restart_clock: bool = False,
    seed: int = 0,
) -> SyntheticRuns:
    """Make `n_runs` runs of a gait-like behaviour, each (t (N_r,) s, Y (N_r, C)).

    Run r has s = scale_r t + offset_r, a rate uniform in rates_hz (Hz), its sample times
    jittered by `jitter` of a period, and starts up to truncate_s (s) late and stops up to
    truncate_s early on its own clock; `dropout` of the samples are lost in bursts of
    ~burst_samples. Each run keeps its own clock through truncation (t = (s - offset) / scale),
    unless restart_clock, where t starts at the run's first sample and the offsets grow by the
    late starts.
    """
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0.0, 2.0 * np.pi, n_channels)
    kinds = np.arange(n_channels) % len(_KINDS)
    noise = np.array([_KINDS[k][3] for k in kinds])
    names = tuple(f"ch{c:02d}.{_KINDS[k][0]}" for c, k in enumerate(kinds))
    offsets = rng.uniform(0.0, max_offset_s, n_runs)
    scales = rng.uniform(1.0 - time_scale, 1.0 + time_scale, n_runs)
    rates = rng.uniform(rates_hz[0], rates_hz[1], n_runs)
    runs = []
    for r in range(n_runs):
        start = rng.uniform(0.0, truncate_s)
        stop = duration_s - rng.uniform(0.0, truncate_s)
        period = 1.0 / rates[r]
        local = np.arange(start, stop, period)
        local = local + rng.uniform(-jitter, jitter, local.shape) * period
        local = local[_bursty_keep(local.shape[0], dropout, burst_samples, rng)]
        s = scales[r] * local + offsets[r]
        Y = gait_signal(s, phases) + noise * rng.standard_normal((local.shape[0], n_channels))
        if restart_clock:
            # The run's clock starts at its first sample: the offset absorbs the late start.
            offsets[r] = offsets[r] + scales[r] * local[0]
            local = local - local[0]
        runs.append((local, Y))
    return SyntheticRuns(runs, offsets, scales, rates, names, noise, phases)


def irregular_times(
    rng: np.random.Generator, n: int, span: float = 5.0, burstiness: float = 5.0
) -> np.ndarray:
    """Distinct, non-uniform times, unsorted: (n,) s over `span` from a random start.

    Gaps are 0.2 + exponential, one in ten `burstiness` times longer (gaps between bursts).
    """
    gaps = 0.2 + rng.exponential(1.0, n) * np.where(rng.random(n) < 0.1, burstiness, 1.0)
    t = np.cumsum(gaps)
    t = span * (t - t[0]) / (t[-1] - t[0]) + rng.uniform(-3.0, 3.0)
    return rng.permutation(t)


def wiggle(t: np.ndarray) -> np.ndarray:
    """A smooth test signal, (N,) -> (N,)."""
    return np.sin(2.0 * t) + 0.3 * np.cos(5.0 * t + 0.4) + 0.1 * t
