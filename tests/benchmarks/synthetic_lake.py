"""A synthetic lake writer for the Ray benchmark (test_bench_ray.py): gait-like sinusoids with the
real channel layout (28 joints x position/velocity/effort + 6 CoM channels), written straight in
the lake's layout. Not simulated walks: test_bench_score.py measures scoring on those.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from trajcheck.ingest import LAKE_SCHEMA_VERSION, RUNS_SCHEMA
from trajcheck.simulate import JOINT_NAMES

RATE = 1000.0
DURATION = 10.0
CHANNELS = [f"{j}.{k}" for j in JOINT_NAMES for k in ("position", "velocity", "effort")] + [
    "com.x", "com.y", "com.z", "com.vx", "com.vy", "com.vz"
]  # fmt: skip


def run_table(
    rng: np.random.Generator, shape: np.ndarray, t0_ns: int, *, duration: float, rate: float
) -> pa.Table:
    """One run of `duration` s at `rate` Hz: channel c is sum_k A[c,k] sin(2 pi k f b + P[c,k])
    with run-to-run variation (amplitude, phase, clock jitter, noise)."""
    n = int(duration * rate)
    t = np.sort(np.arange(n) / rate + rng.normal(0, 0.05 / rate, n))
    t -= t[0]
    b = t + rng.uniform(0, 0.2)
    amp = 1 + rng.normal(0, 0.02)
    k = np.arange(1, 4)
    phase = 2 * np.pi * 0.5 * b[:, None, None] * k[None, None, :] + shape[None, :, 3:]
    y = amp * (shape[None, :, :3] * np.sin(phase)).sum(-1) + rng.normal(
        0, 0.01, (n, shape.shape[0])
    )
    t_ns = t0_ns + np.round(t * 1e9).astype(np.int64)
    cols = {"t_ns": t_ns, "t": (t_ns - t_ns[0]) * 1e-9}
    cols.update({c: y[:, i] for i, c in enumerate(CHANNELS)})
    return pa.table(cols)


def write_lake(
    lake: Path,
    n_runs: int,
    scenario_of: Callable[[int], str],
    seed: int,
    *,
    duration: float = DURATION,
    rate: float = RATE,
) -> list[str]:
    """Runs straight in the lake's layout (ingest is not what is measured); their run ids.

    scenario_of(r): the scenario of the r-th run. Also used by test_bench_ray.py.
    """
    rng = np.random.default_rng(seed)
    shape = np.random.default_rng(0).uniform(0, 1, (len(CHANNELS), 6)) * [1, 0.5, 0.25, 6, 6, 6]
    (lake / "runs").mkdir(parents=True, exist_ok=True)
    ids = []
    for r in range(n_runs):
        rid = f"b{seed}x{r:04d}"
        part = lake / "samples" / f"run_id={rid}"
        part.mkdir(parents=True, exist_ok=True)
        t0_ns = 1_700_000_000_000_000_000 + r * 10**12
        table = run_table(rng, shape, t0_ns, duration=duration, rate=rate)
        pq.write_table(table, part / "part-00000.parquet")
        row = {name: [None] for name in RUNS_SCHEMA.names}
        row.update(
            run_id=[rid], robot=["atlas_like"], behavior=["walk"], scenario=[scenario_of(r)],
            channels=[json.dumps(CHANNELS)], schema_version=[LAKE_SCHEMA_VERSION],
            source_sha256=[f"{seed}-{r}"], n_samples=[table.num_rows],
        )  # fmt: skip
        pq.write_table(
            pa.Table.from_pydict(row, schema=RUNS_SCHEMA), lake / "runs" / f"{rid}.parquet"
        )
        ids.append(rid)
    return ids
