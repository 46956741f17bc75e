"""Inputs for the eval tests: short simulator-layout Parquet runs of two knees, with truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

JOINTS = ("l_leg_kny", "r_leg_kny")


def write_wide_run(
    path: Path,
    rng: np.random.Generator,
    *,
    scenario: str,
    knee: float = 0.0,
    extra: bool = False,
    null_joint: str | None = None,
) -> None:
    """A 2 s, 100 Hz simulator-layout run of two knees with its truth JSON.

    knee: N m added to the left knee's torque after 1.2 s (a fault). extra: the run also logs a
    neck joint the model does not know (the lake then holds runs of different columns).
    null_joint: a joint whose three columns are all null (a sensor that never reported).
    """
    n = 200
    t = np.sort(np.arange(n) / 100.0 + rng.normal(0, 2e-4, n))
    t -= t[0]
    b = t + rng.uniform(0, 0.1)
    t_ns = (1_700_000_000_000_000_000 + np.round(t * 1e9)).astype(np.int64)
    cols: dict[str, np.ndarray] = {"t_ns": t_ns, "t": t_ns * 1e-9}
    walk = np.clip(b - 0.5, 0.0, 1.0)
    for j, name in enumerate(JOINTS):
        phase = 2 * np.pi * b + np.pi * j
        cols[f"{name}.position"] = 0.5 + 0.4 * walk * np.sin(phase) + rng.normal(0, 2e-3, n)
        cols[f"{name}.velocity"] = 0.8 * np.pi * walk * np.cos(phase) + rng.normal(0, 2e-2, n)
        tau = 30 * walk * np.cos(phase) + (knee * (b > 1.2) if j == 0 else 0.0)
        cols[f"{name}.effort"] = tau + rng.normal(0, 0.5, n)
    if extra:
        for field in ("position", "velocity", "effort"):
            cols[f"neck_ry.{field}"] = rng.normal(0, 1e-3, n)
    arrays = {k: pa.array(v) for k, v in cols.items()}
    if null_joint is not None:
        for field in ("position", "velocity", "effort"):
            arrays[f"{null_joint}.{field}"] = pa.nulls(n, pa.float64())
    truth = {
        "schema": "trajcheck.truth/1",
        "robot": "toy",
        "behavior": "walk",
        "scenario": scenario,
        "seed": 0,
        "steps": 2,
        "faults": [],
        "sim_start_ns": int(t_ns[0]),
        "fault_onset_ns": None,
        "fall_start_ns": None,
        "anomalous_intervals_ns": [],
        "recording": {},
    }
    table = pa.table(arrays).replace_schema_metadata({b"trajcheck.truth": json.dumps(truth)})
    pq.write_table(table, path)
