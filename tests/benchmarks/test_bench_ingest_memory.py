"""Peak memory of ingesting long-layout Parquet at two sizes (issue 11 item 10).

Each ingest runs in a fresh process, which reports its own peak resident set size
(VmHWM in /proc/self/status, Linux), so the import of torch and pyarrow is in both numbers and
the difference is what the file's size adds. The file: one run of a 30-joint robot at 1 kHz,
one row per joint and sample, in time order, written with pyarrow's default row groups.
Goal: the larger file (4x the rows) adds less than 20 % to the peak (reading the whole file,
before issue 11, peaked at 622 MiB and 1978 MiB: 3.2x). Run with `make bench`.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from trajcheck.core.robot import JOINT_NAMES

SIZES = (50_000, 200_000)  # samples; x30 joints = 1.5 M and 6 M rows

# VmHWM, not ru_maxrss: ru_maxrss survives exec and would count the parent's pages at fork.
CHILD = """
import sys
from trajcheck.ingest import ingest_paths
report = ingest_paths([sys.argv[1]], sys.argv[2], com=False)
assert report.ok and report.added, report.results
hwm = next(line for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print(report.results[0].n_samples, hwm.split()[1])
"""


def write_long(path: Path, n: int) -> Path:
    """n samples of every joint in JOINT_NAMES: run, t_ns, joint, position, velocity, effort."""
    J = len(JOINT_NAMES)
    sample = np.repeat(np.arange(n, dtype=np.int64), J)
    joint = np.tile(np.arange(J, dtype=np.int32), n)
    phase = sample * 1e-3 + joint
    table = pa.table(
        {
            "run": pa.DictionaryArray.from_arrays(np.zeros(n * J, np.int32), pa.array(["a"])),
            "t_ns": 1_700_000_000_000_000_000 + sample * 1_000_000,
            "joint": pa.DictionaryArray.from_arrays(joint, pa.array(JOINT_NAMES)),
            "position": 0.2 * np.sin(phase),
            "velocity": 0.2 * np.cos(phase),
            "effort": 10 * np.sin(3 * phase),
        }
    )
    pq.write_table(table, path)
    return path


def test_bench_long_parquet_peak_memory(tmp_path: Path) -> None:
    peaks = {}
    for n in SIZES:
        path = write_long(tmp_path / f"long{n}.parquet", n)
        start = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(path), str(tmp_path / f"lake{n}")],
            capture_output=True,
            text=True,
            check=True,
        )
        wall = time.perf_counter() - start
        samples, rss_kib = (int(x) for x in out.stdout.split())
        assert samples == n
        peaks[n] = rss_kib / 1024
        mib = path.stat().st_size / 2**20
        print(f"\n{n} samples ({mib:.0f} MiB file): peak RSS {peaks[n]:.0f} MiB, {wall:.1f} s")
    small, large = (peaks[n] for n in SIZES)
    print(f"peak grows {large / small:.2f}x for {SIZES[1] / SIZES[0]:.0f}x the rows; goal < 1.20x")
