"""Command-line start-up and the nightly job's second night (on demand: `make bench`).

`trajcheck --help` must answer in under 1 s (the command imports no stage); the peer, measured
alongside, is a bare `python -c pass`, so the difference is what trajcheck's imports cost. The
job benchmark runs `trajcheck run` twice over the same toy logs: the first night ingests, fits,
scores and reports; the second finds nothing new and should cost a small fraction of the first.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

TRAJCHECK = Path(sys.executable).with_name("trajcheck")


def _best_wall(cmd: list[str], repeat: int = 5, **kwargs: object) -> float:
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, **kwargs)  # type: ignore[call-overload]
        best = min(best, time.perf_counter() - start)
    return float(best)


def test_bench_help_starts_fast() -> None:
    bare = _best_wall([sys.executable, "-c", "pass"])
    for args in (["--help"], ["score", "--help"], ["--version"]):
        wall = _best_wall([str(TRAJCHECK), *args])
        print(f"trajcheck {' '.join(args)}: {wall:.3f} s (bare python {bare:.3f} s; goal < 1 s)")
    print(f"  load {os.getloadavg()}")


def test_bench_second_night_costs_little(tmp_path: Path) -> None:
    sys.path.insert(0, str(Path(__file__).parent.parent / "eval"))
    from test_job import JOB, work_folder  # the toy logs of the job's tests

    work = work_folder(tmp_path, JOB)
    cmd = [str(TRAJCHECK), "run", str(work / "job.toml"), "--work", str(work)]
    first = _best_wall(cmd, repeat=1)
    second = _best_wall(cmd, repeat=3)
    print(f"trajcheck run, 7 toy runs: first night {first:.2f} s, second night {second:.2f} s "
          f"({second / first:.2f}x); load {os.getloadavg()}")  # fmt: skip
