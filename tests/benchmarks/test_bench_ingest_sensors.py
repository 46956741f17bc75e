"""Ingest speed with the sensor topics: a 10 s, 1 kHz, 28-joint bag with /l_foot/wrench,
/r_foot/wrench and /imu at the joint-state rate (4x the messages), against rosbags' plain loop
over every message of the same file (the peer of `test_bench_ingest`), and against the same bag
without the sensor topics. Ingest without CoM (the sensor path's own cost). Run with `make bench`.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from trajcheck.ingest import ingest_paths

_here = Path(__file__).parents[1] / "ingest"
for _name in ("ingest_inputs", "sensor_inputs"):  # sensor_inputs imports ingest_inputs
    _spec = importlib.util.spec_from_file_location(_name, _here / f"{_name}.py")
    assert _spec is not None
    assert _spec.loader is not None
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules[_name] = _mod
    _spec.loader.exec_module(_mod)
inputs, sensor_inputs = sys.modules["ingest_inputs"], sys.modules["sensor_inputs"]
_bench = importlib.util.spec_from_file_location(
    "bench_ingest", Path(__file__).with_name("test_bench_ingest.py")
)
assert _bench is not None
assert _bench.loader is not None
bench = importlib.util.module_from_spec(_bench)
_bench.loader.exec_module(bench)

SECONDS, RATE = 10, 1000


@pytest.mark.parametrize("fmt", inputs.FORMATS)
def test_bench_ingest_with_sensors(tmp_path: Path, fmt: str) -> None:
    rec = inputs.make_recording(SECONDS * RATE, float(RATE), base=False)
    sensors = sensor_inputs.make_sensors(rec.t_ns)
    with_s = sensor_inputs.write_sensor_bag(tmp_path / "s", fmt, rec, sensors)
    without = sensor_inputs.write_sensor_bag(tmp_path / "j", fmt, rec, {})
    ingest_paths([with_s], tmp_path / "warm", com=False)
    k = iter(range(10**6))

    def run(bag: Path) -> None:
        report = ingest_paths([bag], tmp_path / f"lake{next(k)}", com=False)
        assert report.ok

    t_plain = bench.best_of(lambda: bench.plain_loop(with_s))
    t_with = bench.best_of(lambda: run(with_s))
    t_without = bench.best_of(lambda: run(without))
    print(
        f"\n{fmt}: 10 s at 1 kHz, 4 topics: plain loop {t_plain:.3f} s, ingest {t_with:.3f} s "
        f"({t_with / t_plain:.2f}x the loop); the joint states alone {t_without:.3f} s "
        f"(sensors add {t_with / t_without:.2f}x)"
    )
