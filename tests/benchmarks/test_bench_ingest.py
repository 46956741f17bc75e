"""Ingest speed: a 10 s, 1 kHz, 28-joint bag in each format, against rosbags' plain loop.

The peer is what a user would write without trajcheck: `AnyReader.messages()` and
`deserialize` over every message of the same file, in the same process. Ingest includes
decoding, cleaning, the Parquet write and the commit; it is timed with and without the derived
CoM channels. Goals: ingest <= 0.5x the loop without CoM, <= 1.0x with it. The CoM alone is timed
too, per sample: the structure-of-arrays chain (`trajcheck.core.chain`, what ingest runs) against
the pytorch-kinematics path it replaced (`trajcheck.core.kinematics`, position and velocity in
one forward-mode pass, single-threaded as ingest ran it). Run with `make bench`.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from trajcheck.ingest import ingest_paths

_spec = importlib.util.spec_from_file_location(
    "ingest_inputs", Path(__file__).parents[1] / "ingest" / "ingest_inputs.py"
)
assert _spec is not None
assert _spec.loader is not None
inputs = importlib.util.module_from_spec(_spec)
sys.modules["ingest_inputs"] = inputs
_spec.loader.exec_module(inputs)

SECONDS, RATE = 10, 1000


def plain_loop(path: Path) -> int:
    """rosbags' documented way to read every message of a bag."""
    n = 0
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
    return n


def best_of(fn, repeat: int = 5) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


@pytest.mark.parametrize("fmt", inputs.FORMATS)
def test_bench_ingest_vs_plain_loop(tmp_path: Path, fmt: str) -> None:
    rec = inputs.make_recording(SECONDS * RATE, float(RATE))
    bag = inputs.write_bag(tmp_path / "run", fmt, rec)
    ingest_paths([bag], tmp_path / "warm")  # loads torch and the robot model once
    loop = best_of(lambda: plain_loop(bag))
    counter = iter(range(100))

    def run(com: bool) -> None:
        report = ingest_paths([bag], tmp_path / f"lake{next(counter)}", com=com)
        assert report.added
        assert report.results[0].n_samples == SECONDS * RATE

    no_com = best_of(lambda: run(False))
    with_com = best_of(lambda: run(True))
    print(
        f"\n{fmt}: {SECONDS * RATE} JointState + {SECONDS * RATE} Odometry messages; "
        f"plain AnyReader+deserialize loop {loop:.3f} s; ingest without CoM {no_com:.3f} s "
        f"({no_com / loop:.2f}x, goal <= 0.5x); ingest with CoM {with_com:.3f} s "
        f"({with_com / loop:.2f}x, goal <= 1.0x)"
    )


def test_bench_com_per_sample() -> None:
    import torch

    from trajcheck.core.chain import ComChain
    from trajcheck.core.kinematics import CenterOfMass
    from trajcheck.ingest.profiles import atlas_like_profile

    rec = inputs.make_recording(4096, float(RATE))
    q, qd, base = rec.pos, rec.vel, rec.base
    profile = atlas_like_profile()
    chain = ComChain(profile.model(), profile.joint_names, feet=profile.feet)
    chain.world13(q, qd, base)  # compiles (or loads the cached kernel)
    fast = best_of(lambda: chain.world13(q, qd, base, twist_in_child=False))
    oracle = CenterOfMass()
    qt, qdt = torch.from_numpy(q), torch.from_numpy(qd)
    pos, quat = torch.from_numpy(base[:, :3]), torch.from_numpy(base[:, 3:7])
    tangent = (qdt, torch.from_numpy(base[:, 7:10]), torch.zeros_like(quat))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.no_grad():
            slow = best_of(lambda: torch.func.jvp(oracle.position, (qt, pos, quat), tangent))
    finally:
        torch.set_num_threads(threads)
    n = len(q)
    print(
        f"\nCoM and CoM velocity, 28 joints, {n} samples: chain {fast / n * 1e6:.2f} us/sample; "
        f"pytorch-kinematics {slow / n * 1e6:.1f} us/sample ({slow / fast:.0f}x slower)"
    )
