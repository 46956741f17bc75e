"""`trajcheck calibrate`: the calibration study on a lake of normal runs (docs/method.md §6.5)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.eval.cli.calibrate import (
    RunSelection,
    calibration_study,
    disjoint_sets,
    format_study,
    split_runs,
    summarize_study,
)
from trajcheck.eval.detect.calibration import clopper_pearson
from trajcheck.eval.errors import TrainingDataError
from trajcheck.ingest import ingest_paths

runner = CliRunner()
TRUTH = (
    '{{"schema": "trajcheck.truth/1", "robot": "toy", "behavior": "walk", '
    '"scenario": "{scenario}", "seed": {seed}, "steps": 2, "faults": [], '
    '"sim_start_ns": 1700000000000000000, '
    '"fault_onset_ns": null, "fall_start_ns": null, "anomalous_intervals_ns": [], '
    '"recording": {{}}}}'
)


def _normal_run(path: Path, seed: int, scenario: str = "normal", gain: float = 1.0) -> None:
    """A 2 s, 100 Hz two-joint walk in the simulator's Parquet layout, with its truth; `gain`
    scales the first joint's effort (a fault where != 1)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(seed)
    t = np.arange(200) / 100.0
    phase = 2 * np.pi * (t + rng.uniform(0, 0.05))
    cols = {"t_ns": (1_700_000_000_000_000_000 + np.round(t * 1e9)).astype(np.int64)}
    for k, joint in enumerate(("l_leg_kny", "r_leg_kny")):
        amp = 0.3 * (1 + rng.normal(0, 0.03))
        cols[f"{joint}.position"] = amp * np.sin(phase + k) + rng.normal(0, 2e-3, t.size)
        cols[f"{joint}.velocity"] = amp * 2 * np.pi * np.cos(phase + k) + rng.normal(0, 0.02, 200)
        effort = 15 * np.cos(phase + k) * (gain if k == 0 else 1.0)
        cols[f"{joint}.effort"] = effort + rng.normal(0, 0.3, t.size)
    table = pa.Table.from_pandas(pd.DataFrame(cols), preserve_index=False)
    meta = {b"trajcheck.truth": TRUTH.format(seed=seed, scenario=scenario).encode()}
    pq.write_table(table.replace_schema_metadata(meta), path)


@pytest.fixture(scope="module")
def lake(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for i in range(9):
        _normal_run(src / f"normal{i}.parquet", 100 + i)
    path = tmp_path_factory.mktemp("lake") / "lake"
    ingest_paths([src], path, strict=True)
    return path


def test_split_is_seeded_and_holds_out_the_rest() -> None:
    ids = [f"r{i}" for i in range(9)]
    train, test = split_runs(ids, 6, 0)
    assert len(train) == 6
    assert sorted(train + test) == ids
    assert split_runs(ids, 6, 0) == (train, test)
    assert split_runs(ids, 6, 1) != (train, test)


def test_study_counts_every_held_out_run_and_sample(lake: Path) -> None:
    fits = calibration_study(lake, where={"scenario": "normal"}, sizes=(6,), seeds=2,
                             params={"device": "cpu"})  # fmt: skip
    assert [(f.n_train, f.seed, len(f.train), len(f.test)) for f in fits] == [
        (6, 0, 6, 3),
        (6, 1, 6, 3),
    ]
    for f in fits:
        assert f.groups == ["l_leg_kny", "r_leg_kny"]
        assert f.exceed.shape == (2, 2)
        assert (f.known > 0).all()
        assert (f.exceed[1] <= f.exceed[0]).all()  # p < 0.001 is also p < 0.01
        assert f.calibration["rule"] == "parametric"
    summary = summarize_study(fits, (0.01, 0.001))["6"]
    k = sum(f.flagged for f in fits)
    assert (summary["flagged"], summary["held_out"]) == (k, 6)
    assert summary["interval"] == list(clopper_pearson(k, 6))
    pooled = (fits[0].exceed[0] + fits[1].exceed[0]) / (fits[0].known + fits[1].known)
    assert summary["samples"]["0.01"]["groups"]["l_leg_kny"] == pytest.approx(pooled[0])
    text = format_study({"6": summary})
    assert f"| 6 | 2 | parametric | 5.0% | {k} of 6 |" in text


def test_calibrate_command_prints_and_writes_the_study(lake: Path, tmp_path: Path) -> None:
    out = tmp_path / "study.json"
    result = runner.invoke(
        app, ["calibrate", "--lake", str(lake), "--where", "scenario=normal", "--runs", "6",
              "--seeds", "1", "--alpha", "0.01", "--out", str(out), "--device", "cpu"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "| R | fits | rule | stated rate | false alarms | rate [95 % CP] |" in result.output
    record = json.loads(out.read_text())
    assert record["summary"]["6"]["held_out"] == 3
    assert len(record["fits"]) == 1


def test_calibrate_with_too_few_runs_is_one_error_line(lake: Path) -> None:
    result = runner.invoke(app, ["calibrate", "--lake", str(lake), "--runs", "9"])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1].startswith("Error: ")
    assert "9 selected runs; a study with R = 9 training runs needs more" in result.output


@pytest.fixture(scope="module")
def other_lakes(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A lake of 3 new normal runs and one of 2 runs whose first joint's effort is x3."""
    out = []
    for name, runs in (("held", [(200, "normal", 1.0), (201, "normal", 1.0), (202, "normal", 1.0)]),
                       ("faults", [(300, "effort_x3", 3.0), (301, "effort_x3", 3.0)])):  # fmt: skip
        src = tmp_path_factory.mktemp(f"src_{name}")
        for seed, scenario, gain in runs:
            _normal_run(src / f"{scenario}{seed}.parquet", seed, scenario, gain)
        path = tmp_path_factory.mktemp(name) / "lake"
        ingest_paths([src], path, strict=True)
        out.append(path)
    return out[0], out[1]


def test_disjoint_sets_are_blocks_of_one_permutation() -> None:
    ids = [f"r{i:02d}" for i in range(41)]
    tens = disjoint_sets(ids, 10, 4)
    assert [len(s) for s in tens] == [10] * 4
    assert len(set().union(*tens)) == 40  # pairwise disjoint
    twenties = disjoint_sets(ids, 20, 2)
    assert twenties == [sorted(tens[0] + tens[1]), sorted(tens[2] + tens[3])]
    with pytest.raises(TrainingDataError, match="41 selected runs make 2 disjoint training sets"):
        disjoint_sets(ids, 20, 3)


def test_study_scores_a_held_out_lake_and_counts_faults_per_kind(
    lake: Path, other_lakes: tuple[Path, Path]
) -> None:
    held, faults = other_lakes
    fits = calibration_study(
        lake, sizes=(6,), seeds=1, disjoint=True, params={"device": "cpu"},
        held_out=RunSelection(held), faults=RunSelection(faults, by="scenario"),
    )  # fmt: skip
    (fit,) = fits
    assert len(fit.train) == 6
    assert len(fit.test) == 3  # every run of the held-out lake, none of the training lake's
    assert fit.faults == {"effort_x3": [2, 2]}  # three times the effort: flagged in both runs
    s = summarize_study(fits, (0.01,))["6"]
    assert s["faults"] == {"effort_x3": [[2, 2]]}
    assert (s["per_fit"][0]["flagged"], s["per_fit"][0]["held_out"]) == (fit.flagged, 3)
    assert s["held_out"] == 3
    assert "| 6 | effort_x3 | 2/2 |" in format_study({"6": s})
