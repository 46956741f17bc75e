"""Scoring throughput and memory against a plain pyarrow read of the same lake (`make bench`).

The data are simulated normal walks (the PyBullet walker, full size: 1 kHz, ~10 s, 90 channels),
ingested into a lake; a detector is fitted on 10 other walks. In one process, after a warm-up
(numba compilation, the tail table), best of 3 each, we time

    peer:       pyarrow.dataset(LAKE/samples).to_table()
    trajcheck:  score_lake(detector, LAKE, SCORES, force=True)   (read, score, write SCORES)

and print the ratio (goal: <= 3 on CPU). The tool: the torch path (`torch_scoring.group_scores`,
tail table) eager and through torch.compile (inductor, CPU) against the numba kernel on one run,
CPU time, one torch thread (`test_torch_compile_vs_numba_kernel`; compiling takes ~10 min
here). Peak memory: in one process, after a warm-up, the peak RSS above the RSS before scoring,
for N / 10 and N runs (goal: within 1.2x). Today's torch scorer
(scipy tails, the oracle) is timed on one run for scale.

    TRAJCHECK_BENCH_SCORE_DIR=/path   # cache: DIR/train, DIR/lake (lakes), DIR/model.safetensors
    TRAJCHECK_BENCH_RUNS=20           # walks to score (simulated into DIR/lake if missing)
    TRAJCHECK_BENCH_DEVICE=cpu        # device of the detector
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.dataset as ds
import pytest

N_RUNS = int(os.environ.get("TRAJCHECK_BENCH_RUNS", "20"))
DEVICE = os.environ.get("TRAJCHECK_BENCH_DEVICE", "cpu")
N_TRAIN = 10


def _walks(lake: Path, runs: int, seed: int) -> Path:
    """`runs` simulated normal walks ingested into `lake` (kept if it already holds them)."""
    from trajcheck.ingest import Lake, ingest_paths
    from trajcheck.simulate import simulate

    if lake.is_dir() and len(Lake(lake).run_ids()) >= runs:
        return lake
    t0 = time.perf_counter()
    simulate("normal", runs, seed, "parquet", lake.parent / f"{lake.name}_src", jobs=2)
    ingest_paths([lake.parent / f"{lake.name}_src"], lake, strict=True)
    print(f"\nsimulated and ingested {runs} walks in {time.perf_counter() - t0:.0f} s")
    return lake


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from trajcheck.eval.engines.local import fit_lake

    given = os.environ.get("TRAJCHECK_BENCH_SCORE_DIR")
    root = Path(given) if given else tmp_path_factory.mktemp("bench_score")
    root.mkdir(parents=True, exist_ok=True)
    lake = _walks(root / "lake", N_RUNS, seed=16002)
    model = root / "model.safetensors"
    if not model.exists():
        train = _walks(root / "train", N_TRAIN, seed=16001)
        t0 = time.perf_counter()
        fit_lake(train, where={"scenario": "normal"}, out=model, device=DEVICE)
        print(f"\nfit on {N_TRAIN} walks: {time.perf_counter() - t0:.0f} s")
    work = tmp_path_factory.mktemp("bench_score_out")
    return {"lake": lake, "model": model, "work": work}


def _machine() -> str:
    load = os.getloadavg()
    return (f"{platform.processor() or platform.machine()}, {len(os.sched_getaffinity(0))} "
            f"CPUs, load average {load[0]:.1f} (shared machine)")  # fmt: skip


def _best(fn: object, repeat: int = 3, clock: object = time.perf_counter) -> float:
    """The least of `repeat` timings of fn() on `clock` (wall time; time.thread_time: CPU)."""
    times = []
    for _ in range(repeat):
        t0 = clock()  # type: ignore[operator]
        fn()  # type: ignore[operator]
        times.append(clock() - t0)  # type: ignore[operator]
    return min(times)


def test_score_vs_plain_read(bench: dict[str, Path]) -> None:
    import numpy as np
    import torch

    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.detect.scoring import score_run
    from trajcheck.eval.engines.local import score_lake
    from trajcheck.ingest import Lake

    det = Detector.load(bench["model"], device=DEVICE)
    lake, out = bench["lake"], bench["work"] / "scores"
    ids = Lake(lake).run_ids()

    def read() -> object:
        return ds.dataset(lake / "samples", format="parquet", partitioning="hive").to_table()

    table = read()
    score_lake(det, lake, out, force=True)  # warm-up: numba's compilation, the tail table
    t_read = _best(read)
    t_score = _best(lambda: score_lake(det, lake, out, force=True))
    print(f"\nmachine: {_machine()}; device {DEVICE}")
    print(f"lake: {len(ids)} simulated walks, {table.num_rows} samples, {table.num_columns} "
          f"columns")  # fmt: skip
    print(f"pyarrow.dataset(LAKE/samples).to_table(): {t_read:.3f} s (best of 3)")
    print(f"score_lake (read + score + write SCORES, {len(os.sched_getaffinity(0))} threads): "
          f"{t_score:.3f} s (best of 3)")  # fmt: skip
    per_run, per_read = t_score / len(ids) * 1e3, t_read / len(ids) * 1e3
    print(f"ratio {t_score / t_read:.1f}x the read (goal <= 3x); per run {per_run:.0f} ms "
          f"scoring vs {per_read:.0f} ms read")  # fmt: skip
    df = Lake(lake).read_run(ids[0], det.channels_)
    t = torch.tensor(df["t"].to_numpy())
    y = torch.tensor(df[det.channels_].to_numpy(np.float64, na_value=np.nan))
    m = det.scoring_model_
    t_ref = _best(lambda: score_run(m, t, y, path="reference"), repeat=1)
    t_ker = _best(lambda: score_run(m, t, y, path="kernel"))
    print(f"one run, score_run alone: torch path with scipy tails (the oracle) {t_ref:.2f} s, "
          f"fused kernel {t_ker:.3f} s ({t_ref / t_ker:.0f}x)")  # fmt: skip
    assert len(ids) >= 20


def test_torch_compile_vs_numba_kernel(bench: dict[str, Path]) -> None:
    import numpy as np
    import torch

    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.detect.scoring import kernel_pieces
    from trajcheck.eval.detect.torch_scoring import group_scores
    from trajcheck.ingest import Lake

    det = Detector.load(bench["model"], device="cpu")
    m = det.scoring_model_
    lake = Lake(bench["lake"])
    df = lake.read_run(lake.run_ids()[0], det.channels_)
    t = torch.tensor(df["t"].to_numpy())
    y = torch.tensor(df[det.channels_].to_numpy(np.float64, na_value=np.nan))
    z = (y - m.mean) / m.scale
    compiled = torch.compile(group_scores, dynamic=True)
    t0 = time.perf_counter()
    got = compiled(m, t, z, tails="table")
    t_compile = time.perf_counter() - t0
    ref = group_scores(m, t, z, tails="table")
    diff = float(np.nanmax(np.abs(got[2] - ref[2])))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        fns = {
            "torch eager": lambda: group_scores(m, t, z, tails="table"),
            "torch.compile": lambda: compiled(m, t, z, tails="table"),
            "numba kernel": lambda: kernel_pieces(m, t, z),
        }
        for fn in fns.values():
            fn()  # warm-up
        cpu = {name: _best(fn, clock=time.thread_time) for name, fn in fns.items()}
    finally:
        torch.set_num_threads(threads)
    print(f"\nmachine: {_machine()}; one run ({len(t)} samples), CPU time, 1 torch thread, "
          f"best of 3 after a warm-up")  # fmt: skip
    print(f"torch.compile: first call (compiling) {t_compile:.0f} s; scores equal eager's to "
          f"{diff:.1e}")  # fmt: skip
    print("; ".join(f"{name} {v * 1e3:.0f} ms" for name, v in cpu.items()))
    assert diff <= 1e-9


_CHILD = """
import os, shutil, sys
from pathlib import Path
from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.engines.local import score_lake
from trajcheck.ingest import Lake

def rss(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) / 1024  # MiB

def sublake(src, dst, ids):
    for rid in ids:
        (dst / "runs").mkdir(parents=True, exist_ok=True)
        os.link(src / "runs" / f"{rid}.parquet", dst / "runs" / f"{rid}.parquet")
        shutil.copytree(src / "samples" / f"run_id={rid}", dst / "samples" / f"run_id={rid}",
                        copy_function=os.link)
    return dst

det = Detector.load(sys.argv[1], device=sys.argv[3])
src, work, n = Path(sys.argv[2]), Path(sys.argv[4]), int(sys.argv[5])
ids = Lake(src).run_ids()[:n]
small = sublake(src, work / "small", ids[: max(n // 10, 1)])
big = sublake(src, work / "big", ids)
score_lake(det, small, work / "warm", force=True)  # warm-up
out = []
for name, lake in (("small", small), ("big", big)):
    base = rss("VmRSS")
    open("/proc/self/clear_refs", "w").write("5")  # reset the peak (VmHWM) to now
    score_lake(det, lake, work / f"scores-{name}", force=True)
    out.append(f"{name} {base:.1f} {rss('VmHWM'):.1f}")
print(";".join(out))
"""


def test_peak_memory_is_flat_in_the_lake_size(bench: dict[str, Path]) -> None:
    got = subprocess.run(
        [sys.executable, "-c", _CHILD, str(bench["model"]), str(bench["lake"]), DEVICE,
         str(bench["work"] / "memory"), str(N_RUNS)],
        check=True, capture_output=True, text=True,
    ).stdout.strip().splitlines()[-1]  # fmt: skip
    peaks = {}
    for part in got.split(";"):
        name, base, peak = part.split()
        peaks[name] = (float(base), float(peak))
    n_small = max(N_RUNS // 10, 1)
    grow = {k: peak - base for k, (base, peak) in peaks.items()}
    print(f"\npeak RSS scoring {n_small} runs: {peaks['small'][1]:.0f} MiB "
          f"(+{grow['small']:.0f} over {peaks['small'][0]:.0f} before); {N_RUNS} runs: "
          f"{peaks['big'][1]:.0f} MiB (+{grow['big']:.0f} over {peaks['big'][0]:.0f}); "
          f"ratio of peaks {peaks['big'][1] / peaks['small'][1]:.2f}, of the growth "
          f"{grow['big'] / max(grow['small'], 1e-9):.2f} (goal: 10x the runs, 1.2x)")  # fmt: skip
