"""Scoring on a local Ray against the local engine, on the same lake (`make bench`).

A lake of N gait-like runs with the real channel layout (28 joints x position/velocity/effort
+ 6 CoM channels) is written in the lake's layout. In one process:

- the peer: `local_engine.score_lake` over the lake, in this process with torch's default
  threads, and again with torch on one thread (what each Ray actor gets);
- Ray's start-up: `ray.init` of a local Ray on this machine's CPUs (what `--engine ray`
  without --address pays once), and the fixed cost of one pipeline (actors starting, loading
  the model), measured on a one-run selection;
- `engine_ray.score_lake_ray` over the same lake on that warm Ray;

and prints the times and the ratio Ray / local (with and without the start-up). Both write
SCORES; the benchmark checks that they are byte-identical.

TRAJCHECK_BENCH_RUNS (default 100) sets N; TRAJCHECK_BENCH_SECONDS (default 10) and
TRAJCHECK_BENCH_RATE (default 1000) each run's length and rate.
"""

from __future__ import annotations

import filecmp
import json
import os
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

pytest.importorskip("ray", reason="the Ray engine needs the extra trajcheck[ray]")

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.engines.local import fit_lake, score_lake
from trajcheck.eval.engines.ray import plan_actors, ray_session, score_lake_ray
from trajcheck.ingest import LAKE_SCHEMA_VERSION, RUNS_SCHEMA
from trajcheck.simulate import JOINT_NAMES

N_RUNS = int(os.environ.get("TRAJCHECK_BENCH_RUNS", "100"))
DURATION = float(os.environ.get("TRAJCHECK_BENCH_SECONDS", "10"))
RATE = float(os.environ.get("TRAJCHECK_BENCH_RATE", "1000"))
CHANNELS = [f"{j}.{k}" for j in JOINT_NAMES for k in ("position", "velocity", "effort")] + [
    "com.x", "com.y", "com.z", "com.vx", "com.vy", "com.vz"
]  # fmt: skip


def _run_table(rng: np.random.Generator, shape: np.ndarray, t0_ns: int) -> pa.Table:
    """One run: channel c is sum_k A[c,k] sin(2 pi k f b + P[c,k]), run-to-run variation."""
    n = int(DURATION * RATE)
    t = np.sort(np.arange(n) / RATE + rng.normal(0, 0.05 / RATE, n))
    t -= t[0]
    b = t + rng.uniform(0, 0.2)
    k = np.arange(1, 4)
    phase = 2 * np.pi * 0.5 * b[:, None, None] * k[None, None, :] + shape[None, :, 3:]
    y = (1 + rng.normal(0, 0.02)) * (shape[None, :, :3] * np.sin(phase)).sum(-1)
    y += rng.normal(0, 0.01, y.shape)
    t_ns = t0_ns + np.round(t * 1e9).astype(np.int64)
    cols = {"t_ns": t_ns, "t": (t_ns - t_ns[0]) * 1e-9}
    cols.update({c: y[:, i] for i, c in enumerate(CHANNELS)})
    return pa.table(cols)


def _write_lake(lake: Path, n_runs: int, scenario: str, seed: int) -> None:
    """Runs straight in the lake's layout (ingest is not what is measured here)."""
    rng = np.random.default_rng(seed)
    shape = np.random.default_rng(0).uniform(0, 1, (len(CHANNELS), 6)) * [1, 0.5, 0.25, 6, 6, 6]
    (lake / "runs").mkdir(parents=True, exist_ok=True)
    for r in range(n_runs):
        rid = f"b{seed}x{r:04d}"
        part = lake / "samples" / f"run_id={rid}"
        part.mkdir(parents=True, exist_ok=True)
        table = _run_table(rng, shape, 1_700_000_000_000_000_000 + r * 10**12)
        pq.write_table(table, part / "part-00000.parquet")
        row = {name: [None] for name in RUNS_SCHEMA.names}
        row.update(
            run_id=[rid], robot=["atlas_like"], behavior=["walk"], scenario=[scenario],
            channels=[json.dumps(CHANNELS)], schema_version=[LAKE_SCHEMA_VERSION],
            source_sha256=[f"{seed}-{r}"], n_samples=[table.num_rows],
        )  # fmt: skip
        pq.write_table(
            pa.Table.from_pydict(row, schema=RUNS_SCHEMA), lake / "runs" / f"{rid}.parquet"
        )


def test_bench_ray_against_the_local_engine(tmp_path: Path) -> None:
    import ray

    _write_lake(tmp_path / "train", 6, "normal", seed=1)
    _write_lake(tmp_path / "lake", N_RUNS, "test", seed=2)
    # Fixed rho and knots: the fit is not what is measured.
    fit_lake(
        tmp_path / "train", device="cpu", rho=1e-3, knots=int(DURATION * 20),
        out=tmp_path / "model.safetensors",
    )  # fmt: skip
    det = Detector.load(tmp_path / "model.safetensors", device="cpu")
    n_samples = N_RUNS * int(DURATION * RATE)
    print(f"\nlake: {N_RUNS} runs x {DURATION:g} s at {RATE:g} Hz, {len(CHANNELS)} channels "
          f"({n_samples} samples); {os.cpu_count()} CPUs")  # fmt: skip

    t0 = time.perf_counter()
    local = score_lake(det, tmp_path / "lake", tmp_path / "local")
    t_local = time.perf_counter() - t0
    threads = torch.get_num_threads()
    print(f"local engine ({threads} torch threads): {t_local:.1f} s "
          f"({t_local / N_RUNS * 1e3:.0f} ms per run)")  # fmt: skip
    # The actors run torch on one thread each (Ray sets OMP_NUM_THREADS to their CPU share);
    # the local engine on one thread separates that from Ray's parallelism.
    torch.set_num_threads(1)
    try:
        t0 = time.perf_counter()
        score_lake(det, tmp_path / "lake", tmp_path / "local1", force=True)
        t_local1 = time.perf_counter() - t0
    finally:
        torch.set_num_threads(threads)
    per_run = t_local1 / N_RUNS * 1e3
    print(f"local engine (1 torch thread): {t_local1:.1f} s ({per_run:.0f} ms per run)")

    t0 = time.perf_counter()
    with ray_session(num_cpus=os.cpu_count()) as started:
        assert started, "the benchmark measures Ray's start-up: run it without a Ray running"
        t_init = time.perf_counter() - t0
        plan = plan_actors(ray.cluster_resources(), N_RUNS)
        print(f"ray.init (local, {os.cpu_count()} CPUs): {t_init:.1f} s; {plan.n_actors} "
              f"actors x {plan.num_cpus:g} CPU on {plan.device}")  # fmt: skip
        t0 = time.perf_counter()
        one = tmp_path / "one"
        score_lake_ray(det, tmp_path / "lake", one, where={"run_id": "b2x0000"})
        t_fixed = time.perf_counter() - t0
        print(f"one pipeline over 1 run (actors start, model loads, 1 run scored): "
              f"{t_fixed:.1f} s")  # fmt: skip
        t0 = time.perf_counter()
        on_ray = score_lake_ray(det, tmp_path / "lake", tmp_path / "ray")
        t_ray = time.perf_counter() - t0
    print(f"ray engine, warm Ray: {t_ray:.1f} s ({t_ray / N_RUNS * 1e3:.0f} ms per run)")
    for name, peer in ((f"local ({threads} threads)", t_local), ("local (1 thread)", t_local1)):
        cold = (t_ray + t_init) / peer
        print(f"ratio ray / {name}: {t_ray / peer:.2f}x on a warm Ray; "
              f"{cold:.2f}x with ray.init (as --engine ray pays it)")  # fmt: skip
    print(f"Ray's start-up: {t_init:.1f} s ray.init once, ~{t_fixed:.1f} s per pipeline "
          f"(a 1-run pipeline, scoring included)")  # fmt: skip

    assert on_ray.scored == local.scored
    for f in sorted((tmp_path / "local" / "samples").iterdir()):
        assert filecmp.cmp(f, tmp_path / "ray" / "samples" / f.name, shallow=False), f.name
    assert filecmp.cmp(tmp_path / "local/runs.parquet", tmp_path / "ray/runs.parquet", False)
