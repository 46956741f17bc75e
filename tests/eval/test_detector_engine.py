"""The local engine and the CLI over a real lake: fit, score, skip, rescore, bad input."""

from __future__ import annotations

import re
import stat
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from trajcheck.core.files import default_file_mode
from trajcheck.core.toml import parse_toml
from trajcheck.eval.cli import app
from trajcheck.eval.detect.estimator import Detector
from trajcheck.eval.engines import scores
from trajcheck.eval.engines.local import fit_lake, read_scores, score_lake
from trajcheck.eval.engines.ray import RAY_REQUIREMENT, import_ray
from trajcheck.eval.errors import (
    EmptySelectionError,
    IncompatibleModelError,
    MissingChannelsError,
    RayNotInstalledError,
    ReportError,
)
from trajcheck.ingest import LAKE_SCHEMA_VERSION, Lake, ingest_paths

runner = CliRunner()
JOINT = "l_leg_kny"


def _wide_file(path: Path, rng: np.random.Generator, *, fault: bool, scenario: str) -> None:
    """A short simulator-layout Parquet run (one knee, 100 Hz, 2.5 s) with its truth JSON."""
    n = 250
    t = np.sort(np.arange(n) / 100.0 + rng.normal(0, 2e-4, n))
    t -= t[0]
    b = t + rng.uniform(0, 0.1)
    q = 0.6 + 0.3 * np.sin(2 * np.pi * b) * (1 + rng.normal(0, 0.02))
    qd = 0.3 * 2 * np.pi * np.cos(2 * np.pi * b)
    tau = 20 * np.cos(2 * np.pi * b) + 5.0 * fault * (b > 1.2)
    t_ns = (1_700_000_000_000_000_000 + np.round(t * 1e9)).astype(np.int64)
    table = pa.table(
        {
            "t_ns": t_ns,
            "t": t_ns * 1e-9,
            f"{JOINT}.position": q + rng.normal(0, 1e-3, n),
            f"{JOINT}.velocity": qd + rng.normal(0, 1e-2, n),
            f"{JOINT}.effort": tau + rng.normal(0, 0.3, n),
        }
    )
    truth = (
        '{"schema": "trajcheck.truth/1", "robot": "toy", "behavior": "walk", '
        f'"scenario": "{scenario}", "seed": 0, "steps": 2, "faults": [], "sim_start_ns": '
        '1700000000000000000, "fault_onset_ns": null, "fall_start_ns": null, '
        '"anomalous_intervals_ns": [], "recording": {}}'
    )
    table = table.replace_schema_metadata({b"trajcheck.truth": truth.encode()})
    pq.write_table(table, path)


@pytest.fixture(scope="module")
def lake(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(2)
    src = tmp_path_factory.mktemp("src")
    for i in range(7):
        _wide_file(src / f"normal{i}.parquet", rng, fault=False, scenario="normal")
    for i in range(2):
        _wide_file(src / f"fault{i}.parquet", rng, fault=True, scenario="fault")
    path = tmp_path_factory.mktemp("lake") / "lake"
    ingest_paths([src], path, strict=True)
    return path


@pytest.fixture(scope="module")
def model(lake: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("model") / "walk.safetensors"
    result = runner.invoke(
        app, ["fit", "--lake", str(lake), "--where", "scenario=normal", "--out", str(out),
              "--device", "cpu"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "fitted on 7 runs, 3 channels (1 groups)" in result.output
    return out


def test_fit_records_the_lake_selection(model: Path, lake: Path) -> None:
    det = Detector.load(model)
    normal = Lake(lake).runs({"scenario": "normal"})
    assert sorted(det.run_ids_) == sorted(normal["run_id"])
    assert det.lake_schema_version_ == LAKE_SCHEMA_VERSION
    assert det.robot_ == str(normal["robot"].iloc[0])
    assert det.fitted_on_["where"] == {"scenario": "normal"}
    assert det.fitted_on_["source"] == str(lake)


def test_score_writes_scores_and_skips_runs_already_scored(
    model: Path, lake: Path, tmp_path: Path
) -> None:
    out = tmp_path / "scores"
    args = ["score", "--model", str(model), "--lake", str(lake), "--out", str(out)]
    result = runner.invoke(app, [*args, "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert "scored 9 runs, skipped 0 already scored" in result.output
    runs = pd.read_parquet(out / "runs.parquet")
    samples = pd.read_parquet(out / "samples")
    assert list(runs.columns[:6]) == [
        "run_id", "verdict", "statistic", "threshold", "first_anomaly_s", "top_channels"
    ]  # fmt: skip
    assert len(runs) == 9
    assert set(samples["run_id"]) == set(runs["run_id"])
    assert {"t_ns", "t", "score", "label", f"{JOINT}.score"} <= set(samples.columns)
    # Lean: per-group labels are derived from the scores when SCORES is read.
    assert f"{JOINT}.label" not in samples.columns
    assert f"{JOINT}.label" in scores.read_scores_folder(out).samples.columns
    lake_runs = Lake(lake).runs().set_index("run_id")
    faulty = lake_runs.index[lake_runs["scenario"] == "fault"]
    by_id = runs.set_index("run_id")
    assert (by_id.loc[faulty, "verdict"] == "anomalous").all()
    assert next(iter(by_id.loc[faulty[0], "top_channels"])) == f"{JOINT}.effort"
    # The same model again: nothing to do. --force rescans.
    result = runner.invoke(app, [*args, "--device", "cpu"])
    assert "scored 0 runs, skipped 9 already scored" in result.output
    result = runner.invoke(app, [*args, "--device", "cpu", "--force"])
    assert "scored 9 runs, skipped 0 already scored" in result.output
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), runs)


def test_scoring_a_growing_lake_does_only_the_new_runs(
    model: Path, lake: Path, tmp_path: Path
) -> None:
    det = Detector.load(model, device="cpu")
    out = tmp_path / "scores"
    first = score_lake(det, lake, out, where={"scenario": "fault"})
    assert len(first.scored) == 2
    second = score_lake(det, lake, out)
    assert sorted(second.skipped) == sorted(first.scored)
    assert len(second.scored) == 7
    assert len(read_scores(out)) == 9
    assert not list((out / "samples").glob(".*"))  # no temporary files left behind


def test_scores_folder_reads_back_as_written(model: Path, lake: Path, tmp_path: Path) -> None:
    det = Detector.load(model, device="cpu")
    out = tmp_path / "scores"
    report = score_lake(det, lake, out)
    scores.write_meta(out, {"lake": lake, "model": str(model)})
    got = scores.read_scores_folder(out)
    pd.testing.assert_frame_equal(got.runs, read_scores(out))
    pd.testing.assert_frame_equal(got.runs, report.runs)
    assert got.meta == {"lake": str(lake), "model": str(model)}
    assert sorted(set(got.samples["run_id"])) == sorted(got.runs["run_id"])
    assert len(got.samples) == got.runs["n_samples"].sum()
    assert scores.read_scores_folder(out, samples=False).samples.empty
    # Every file the engine and the model writer leave is mode 0666 less the umask, as open()'s.
    written = [model, out / scores.RUNS_FILE, *(out / scores.SAMPLES_DIR).iterdir()]
    assert {stat.S_IMODE(p.stat().st_mode) for p in written} == {default_file_mode()}
    (out / scores.RUNS_FILE).write_bytes(b"not parquet")
    with pytest.raises(ReportError, match=r"runs\.parquet: not a SCORES runs table"):
        read_scores(out)
    with pytest.raises(ReportError, match="cannot read the SCORES Parquet files"):
        scores.read_scores_folder(out)


def test_ray_hint_names_the_ray_extra_of_pyproject(monkeypatch: pytest.MonkeyPatch) -> None:
    pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
    extras = parse_toml(pyproject.read_text(), str(pyproject), ValueError)["project"][
        "optional-dependencies"
    ]
    assert extras["ray"] == [RAY_REQUIREMENT]
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if not installed
    with pytest.raises(RayNotInstalledError, match=re.escape(RAY_REQUIREMENT)):
        import_ray()


def test_bad_input_is_refused_and_nothing_is_written(
    model: Path, lake: Path, tmp_path: Path
) -> None:
    det = Detector.load(model, device="cpu")
    out = tmp_path / "scores"
    with pytest.raises(EmptySelectionError, match=r"no runs match scenario=nothing"):
        score_lake(det, lake, out, where={"scenario": "nothing"})
    with pytest.raises(EmptySelectionError, match="no such lake"):
        score_lake(det, tmp_path / "nolake", out)
    other = Detector.load(model, device="cpu")
    other.robot_ = "other_robot"
    with pytest.raises(IncompatibleModelError, match=r"fitted for robot 'other_robot'"):
        score_lake(other, lake, out)
    other = Detector.load(model, device="cpu")
    other.lake_schema_version_ = 99
    with pytest.raises(IncompatibleModelError, match="lake schema version 99"):
        score_lake(other, lake, out)
    other = Detector.load(model, device="cpu")
    other.channels_ = [*other.channels_[:2], "l_leg_kny.temperature"]
    with pytest.raises(MissingChannelsError, match=r"lacks 1 channel\(s\).*l_leg_kny\.temperature"):
        score_lake(other, lake, out)
    assert not out.exists()
    with pytest.raises(EmptySelectionError, match="no runs match scenario=nothing"):
        fit_lake(lake, where={"scenario": "nothing"}, out=tmp_path / "m.safetensors")
    assert not (tmp_path / "m.safetensors").exists()


def test_cli_errors_are_one_line_and_exit_1(model: Path, lake: Path, tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["score", "--model", str(tmp_path / "none"), "--lake", str(lake), "--out",
              str(tmp_path / "s")],
    )  # fmt: skip
    assert result.exit_code == 1
    assert "Error: " in result.output
    assert "no such model file" in result.output
    result = runner.invoke(
        app, ["fit", "--lake", str(lake), "--where", "scenario=none", "--out",
              str(tmp_path / "m")],
    )  # fmt: skip
    assert result.exit_code == 1
    assert "no runs match scenario=none" in result.output
    result = runner.invoke(
        app, ["fit", "--lake", str(lake), "--where", "scenario", "--out", str(tmp_path / "m")]
    )
    assert result.exit_code == 2
    assert "expected COLUMN=VALUE" in result.output
    assert not (tmp_path / "m").exists()
