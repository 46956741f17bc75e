"""Scoring throughput and memory against a plain pyarrow read of the same lake (`make bench`).

A lake of gait-like runs with the real channel layout (28 joints x position/velocity/effort +
6 CoM channels), 10 s at 1 kHz each, is written in the lake's layout. In one process we time
`pyarrow.dataset(LAKE/samples).to_table()` (the peer) and `score_lake` over the same runs
(read, register, project, score, write SCORES), and print the ratio (goal: <= 3 on CPU).
Peak memory: scoring N runs and 10 N runs in fresh subprocesses (goal: within 1.2x).

TRAJCHECK_BENCH_RUNS (default 100) sets N, TRAJCHECK_BENCH_SECONDS (default 10) the run length,
TRAJCHECK_BENCH_DEVICE (default cpu) the device.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.engines.local import fit_lake, score_lake
from trajcheck.ingest import LAKE_SCHEMA_VERSION, RUNS_SCHEMA
from trajcheck.simulate import JOINT_NAMES

N_RUNS = int(os.environ.get("TRAJCHECK_BENCH_RUNS", "100"))
DEVICE = os.environ.get("TRAJCHECK_BENCH_DEVICE", "cpu")
RATE = 1000.0
DURATION = float(os.environ.get("TRAJCHECK_BENCH_SECONDS", "10"))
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


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bench")
    write_lake(root / "train", 6, lambda r: "normal", seed=1)
    t0 = time.perf_counter()
    det = fit_lake(root / "train", where={"scenario": "normal"}, device=DEVICE)
    print(f"\nfit: 6 runs x {DURATION:.0f} s at {RATE:.0f} Hz, {len(CHANNELS)} channels: "
          f"{time.perf_counter() - t0:.1f} s")  # fmt: skip
    det.save(root / "model.safetensors")
    # The first N runs are "small", all 10 N are the big lake.
    write_lake(root / "lake", N_RUNS, lambda r: "small" if r < N_RUNS // 10 else "big", seed=2)
    return {"root": root, "lake": root / "lake", "model": root / "model.safetensors"}


def test_score_vs_plain_read(bench: dict[str, Path]) -> None:
    det = Detector.load(bench["model"], device=DEVICE)
    lake = bench["lake"]
    t0 = time.perf_counter()
    table = ds.dataset(lake / "samples", format="parquet", partitioning="hive").to_table()
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    report = score_lake(det, lake, bench["root"] / "scores", force=True)
    t_score = time.perf_counter() - t0
    assert len(report.scored) == N_RUNS
    print(f"\nlake: {N_RUNS} runs, {table.num_rows} samples, {table.num_columns} columns")
    print(f"plain pyarrow read: {t_read:.2f} s; score_lake ({DEVICE}): {t_score:.2f} s; "
          f"ratio {t_score / t_read:.1f}x (goal <= 3x)")  # fmt: skip
    print(
        f"per run: {t_score / N_RUNS * 1e3:.0f} ms scoring vs {t_read / N_RUNS * 1e3:.0f} ms read"
    )


_CHILD = """
import resource, sys
from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.engines.local import score_lake
det = Detector.load(sys.argv[1], device=sys.argv[4])
where = None if sys.argv[3] == "all" else {"scenario": sys.argv[3]}
score_lake(det, sys.argv[2], sys.argv[5], where=where, force=True)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def test_peak_memory_is_flat_in_the_lake_size(bench: dict[str, Path]) -> None:
    peaks = {}
    for sel in ("small", "all"):
        out = subprocess.run(
            [sys.executable, "-c", _CHILD, str(bench["model"]), str(bench["lake"]), sel, DEVICE,
             str(bench["root"] / f"scores-{sel}")],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
        peaks[sel] = int(out.stdout.split()[-1]) / 1024  # MiB (Linux reports KiB)
    n_small = max(N_RUNS // 10, 1)
    ratio = peaks["all"] / peaks["small"]
    print(f"\npeak RSS scoring {n_small} runs: {peaks['small']:.0f} MiB; {N_RUNS} runs: "
          f"{peaks['all']:.0f} MiB; ratio {ratio:.2f} (goal <= 1.2)")  # fmt: skip
