"""Attribution end to end on simulated walks (docs/method.md §7): ingested with the torque
residuals, the fault hypotheses name the joint at fault first in SCORES' top_joints.

Six normal training walks (the fewest leave-one-run-out allows), three steps, recorded at
200 Hz, the leg and back channels with their residuals; the full study (10 training runs, 14
faults x 5 runs) is tests/benchmarks/test_bench_attribution.py.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from trajcheck.simulate import load_scenario, simulate
from trajcheck.simulate.scenario import Fault, Scenario

pytest.importorskip("pinocchio", reason="the physics extra (pin) is not installed")
pytestmark = pytest.mark.slow

RATE_HZ = 200.0
STEPS = 3


def _walks(src: Path, scenario: Scenario, runs: int, seed: int) -> None:
    sc = replace(scenario, steps=STEPS, recording=replace(scenario.recording, rate_hz=RATE_HZ))
    simulate(sc, runs, seed, "parquet", src / f"{sc.name}_{seed}")


def test_a_damped_knee_is_named_first(tmp_path: Path) -> None:
    from trajcheck.eval.detect import Detector
    from trajcheck.eval.detect.groups import is_channel
    from trajcheck.ingest import Lake, ingest_paths

    normal = load_scenario("normal")
    _walks(tmp_path / "train", normal, 6, 1501)
    damped = Fault(kind="joint_damping", joint="l_leg_kny", value=20.0)
    knee = Scenario(name="damp_l_kny", steps=STEPS, faults=(damped,))
    _walks(tmp_path / "test", knee, 1, 1502)
    ingest_paths([tmp_path / "train"], tmp_path / "lake_train", strict=True, residuals=True)
    ingest_paths([tmp_path / "test"], tmp_path / "lake_test", strict=True, residuals=True)
    train = Lake(tmp_path / "lake_train")
    frames = [(rid, train.read_run(rid)) for rid in train.run_ids()]
    legs = ("l_leg_", "r_leg_", "back_")
    channels = [c for c in frames[0][1].columns if is_channel(c) and c.startswith(legs)]
    assert "l_leg_kny.residual" in channels
    det = Detector(device="cpu").fit(frames, channels=channels)
    test = Lake(tmp_path / "lake_test")
    (rid,) = test.run_ids()
    _, runs = det.score(test.read_run(rid).assign(run_id=rid))
    row = runs.iloc[0]
    assert row["verdict"] == "anomalous", row.to_dict()
    joints, scores = list(row["top_joints"]), list(row["top_joint_scores"])
    assert joints[0] == "l_leg_kny", joints
    assert scores[0] > 2 * scores[1]  # the damping hypothesis explains far more than any other
