"""The experiment pipeline end to end on small synthetic runs (a stand-in simulator writes the
logs, everything after it is the real thing): lakes, fit, score, report, and reuse."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from trajcheck.eval.experiment import (
    PlannedRun,
    inputs_hash,
    parse_recipe,
    run_experiment,
)

JOINTS = ("l_leg_kny", "l_leg_hpy")
RECIPE = """
name = "tiny"
[ingest]
com = false  # no CoM: the stand-in logs have two joints, and FK costs seconds per run
[detector]
false_alarm_rate = 0.05
knots = 150  # a coarse model keeps the test fast; the demo uses the default
[[groups]]
name = "train"
role = "train"
scenario = "normal"
runs = 8
seed = 100
[[groups]]
name = "normal"
scenario = "normal"
runs = 2
seed = 200
[[groups]]
name = "mass_x3"
scenario = "mass_x3"
runs = 2
seed = 300
"""


def _signal(s: np.ndarray, gain: float, amp: float) -> dict[str, np.ndarray]:
    """Stand 1 s, then a 1 Hz 'gait'; the knee torque scaled by `gain` from s = 2 s."""
    walk = np.clip(s - 1.0, 0.0, 1.0)
    out = {}
    for k, j in enumerate(JOINTS):
        phase = 2 * np.pi * s + np.pi * k
        q = 0.5 + amp * 0.4 * walk * np.sin(phase)
        out[f"{j}.position"] = q
        out[f"{j}.velocity"] = amp * 0.4 * walk * 2 * np.pi * np.cos(phase)
        tau = 30 * walk * np.cos(phase) + 10 * q
        out[f"{j}.effort"] = tau * np.where((s > 2.0) & (j == "l_leg_kny"), gain, 1.0)
    return out


def fake_simulate(run: PlannedRun) -> None:
    """Write a wide simulator-style Parquet run and its truth sidecar, like the simulator."""
    rng = np.random.default_rng(run.seed)
    start_ns = 1_700_000_000_000_000_000 + (run.seed % 100_000) * 10**9
    faulty = bool(run.scenario.faults)
    n = 500  # 5 s at 100 Hz with jitter, started up to 0.2 s late
    t = np.sort(np.arange(n) / 100.0 + rng.normal(0, 5e-4, n))
    t -= t[0]
    s = t + rng.uniform(0.0, 0.2)
    cols = _signal(s, 1.5 if faulty else 1.0, 1 + rng.normal(0, 0.03))
    noise = {"position": 0.002, "velocity": 0.02, "effort": 0.5}
    for name, v in cols.items():
        cols[name] = v + rng.normal(0, noise[name.split(".")[1]], n)
    t_ns = start_ns + np.round(t * 1e9).astype(np.int64)
    onset = start_ns + int(2.0e9)
    truth = {
        "schema": "trajcheck.truth/1",
        "robot": "atlas_like",
        "behavior": "walk",
        "scenario": run.scenario.name,
        "seed": run.seed,
        "steps": 6,
        "faults": [f.as_table() for f in run.scenario.faults],
        "sim_start_ns": start_ns,
        "fault_onset_ns": onset if faulty else None,
        "fall_start_ns": None,
        "anomalous_intervals_ns": [[onset, int(t_ns[-1])]] if faulty else [],
        "recording": {},
    }
    table = pa.table({"t_ns": t_ns, "t": t_ns * 1e-9, **cols})
    table = table.replace_schema_metadata({"trajcheck.truth": json.dumps(truth)})
    pq.write_table(table, run.path)
    Path(f"{run.path}.truth.json").write_text(json.dumps(truth))


@pytest.fixture(scope="module")
def first(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    work = tmp_path_factory.mktemp("work")
    recipe = parse_recipe(RECIPE, "tiny.toml")
    result = run_experiment(recipe, work, show_progress=False, n_boot=50, simulate=fake_simulate)
    return work, result


def test_pipeline_finds_the_faulty_runs_and_reports_them(first: tuple[Path, object]) -> None:
    work, result = first
    assert result.simulated == 12
    assert len(result.train_ids) == 8
    assert len(result.test_ids) == 4
    verdicts = {r["scenario"]: [] for r in result.summary["runs"]}
    for r in result.summary["runs"]:
        verdicts[r["scenario"]].append(r["verdict"])
    assert verdicts["mass_x3"] == ["anomalous", "anomalous"]
    assert "anomalous" not in verdicts["normal"]
    m = result.summary["metrics"]
    assert m["detection_rate"]["value"] == 1.0
    assert m["false_alarm_rate"]["value"] == 0.0
    assert m["top1_attribution"]["value"] == 1.0  # l_lleg's joint is the knee
    page = (work / "report" / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 2  # one figure per flagged run
    assert (work / "scores" / "runs.parquet").is_file()
    assert json.loads((work / "scores" / "meta.json").read_text())["lake"].endswith("test")


def test_second_run_reuses_files_model_and_scores(first: tuple[Path, object]) -> None:
    work, result = first
    model_mtime = (work / "model.trajcheck").stat().st_mtime_ns
    recipe = parse_recipe(RECIPE, "tiny.toml")

    def no_simulation(run: PlannedRun) -> None:
        raise AssertionError(f"simulated {run.path} again")

    again = run_experiment(recipe, work, show_progress=False, n_boot=50, simulate=no_simulation)
    assert again.simulated == 0
    assert again.reused_model
    assert again.scored == 0
    assert (work / "model.trajcheck").stat().st_mtime_ns == model_mtime
    assert again.summary["runs"] == result.summary["runs"]


def test_model_inputs_hash_changes_with_sources_and_parameters() -> None:
    runs = pd.DataFrame({"run_id": ["a", "b"], "source_sha256": ["1", "2"]})
    same = inputs_hash(runs, {"false_alarm_rate": 0.05})
    assert same == inputs_hash(runs.iloc[::-1], {"false_alarm_rate": 0.05})  # order-free
    assert same != inputs_hash(runs, {"false_alarm_rate": 0.1})
    assert same != inputs_hash(runs.assign(source_sha256=["1", "3"]), {"false_alarm_rate": 0.05})


def test_compare_runs_a_baseline_on_the_same_runs_and_reuses_it(
    first: tuple[Path, object],
) -> None:
    pytest.importorskip("pyod")
    from trajcheck.eval.experiment import run_compare

    work, result = first
    recipe = parse_recipe(RECIPE, "tiny.toml")
    out = run_compare(recipe, work, methods=("pyod-lof",), show_progress=False, n_boot=20)
    assert set(out.summaries) == {"trajcheck", "pyod-lof"}
    lof = pd.read_parquet(work / "compare" / "pyod-lof" / "runs.parquet")
    assert sorted(lof["run_id"]) == sorted(result.test_ids)  # exactly the test runs
    text = out.markdown.read_text()
    assert "| trajcheck |" in text
    assert "| pyod-lof |" in text
    stamp = (work / "compare" / "pyod-lof" / "runs.parquet").stat().st_mtime_ns
    run_compare(recipe, work, methods=("pyod-lof",), show_progress=False, n_boot=5)
    assert (work / "compare" / "pyod-lof" / "runs.parquet").stat().st_mtime_ns == stamp


def test_demo_command_runs_the_recipe_and_names_the_report(
    first: tuple[Path, object], tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from trajcheck.eval.cli import app

    work, _ = first
    recipe = tmp_path / "tiny.toml"
    recipe.write_text(RECIPE)
    result = CliRunner().invoke(app, ["demo", "--recipe", str(recipe), "--work", str(work)])
    assert result.exit_code == 0, result.output
    out = " ".join(result.output.split())
    assert "0 runs simulated now" in out  # everything reused
    assert "model reused" in out
    assert "Report:" in out
    assert "report.html" in out
    assert "mass_x3" in out
    missing = CliRunner().invoke(app, ["demo", "--recipe", "nope", "--work", str(work)])
    assert missing.exit_code == 1
    assert "Error: recipe 'nope': no such file" in missing.output
