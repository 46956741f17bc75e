"""Scoring on a local Ray against the local engine, on the same lake (`make bench`).

A lake of N gait-like runs with the real channel layout (28 joints x position/velocity/effort
+ 6 CoM channels) is written in the lake's layout. In one process:

- the peer: `engines.local.score_lake` over the lake, in this process with torch's default
  threads, and again with torch on one thread (what each Ray actor gets);
- Ray's start-up: `ray.init` of a local Ray on this machine's CPUs (what `--engine ray`
  without --address pays once), and the fixed cost of one pipeline (actors starting, loading
  the model), measured on a one-run selection;
- `engines.ray.score_lake_ray` over the same lake on that warm Ray;

and prints the times and the ratio Ray / local (with and without the start-up). Both write
SCORES; the benchmark checks that they are byte-identical.

TRAJCHECK_BENCH_RUNS (default 100) sets N; TRAJCHECK_BENCH_SECONDS (default 10) and
TRAJCHECK_BENCH_RATE (default 1000) each run's length and rate.
"""

from __future__ import annotations

import filecmp
import importlib.util
import os
import time
from pathlib import Path
from types import ModuleType

import pytest
import torch

pytest.importorskip("ray", reason="the Ray engine needs the extra trajcheck[ray]")

from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.engines.local import fit_lake, score_lake
from trajcheck.eval.engines.ray import plan_actors, ray_session, score_lake_ray

N_RUNS = int(os.environ.get("TRAJCHECK_BENCH_RUNS", "100"))
DURATION = float(os.environ.get("TRAJCHECK_BENCH_SECONDS", "10"))
RATE = float(os.environ.get("TRAJCHECK_BENCH_RATE", "1000"))


def _load_score_bench() -> ModuleType:
    """synthetic_lake.py, the lake writer (the tests run with --import-mode=importlib,
    which puts no test folder on sys.path)."""
    path = Path(__file__).with_name("synthetic_lake.py")
    spec = importlib.util.spec_from_file_location("trajcheck_bench_score", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


SCORE_BENCH = _load_score_bench()
CHANNELS = SCORE_BENCH.CHANNELS


def _write_lake(lake: Path, n_runs: int, scenario: str, seed: int) -> None:
    """N runs of `scenario` in the lake's layout, DURATION s at RATE Hz each."""
    SCORE_BENCH.write_lake(lake, n_runs, lambda r: scenario, seed, duration=DURATION, rate=RATE)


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
