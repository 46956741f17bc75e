"""Batches of runs: derived seeds, parallel workers, the `trajcheck simulate` command."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.simulate import RecordingError, load_scenario, run_seed, simulate, simulate_one
from trajcheck.simulate.pipeline import expected_paths

runner = CliRunner()


def test_derived_seeds_are_distinct_and_reproducible():
    seeds = [run_seed(0, k) for k in range(10)]
    assert len(set(seeds)) == 10
    assert run_seed(1, 0) not in seeds
    # Pinned: every simulated run's bytes follow from these, across versions and machines.
    assert seeds[:3] == [2968811710, 3964924996, 3141116543]
    assert run_seed(1, 0) == 1835504127


def _write_reduced(tmp_path):
    # The reduced walk of the other tests, so the cached nominal pass is shared.
    path = tmp_path / "short.toml"
    path.write_text(
        'name = "short"\nsteps = 3\n[gait]\nstand_start_s = 1.5\nstand_end_s = 1.5\n'
        "[recording]\nrate_hz = 250.0\n",
        encoding="utf-8",
    )
    return path


@pytest.mark.slow
def test_cli_runs_in_parallel_and_matches_the_api_byte_for_byte(tmp_path):
    scenario = _write_reduced(tmp_path)
    out = tmp_path / "cli"
    args = ["simulate", "--scenario", str(scenario), "--runs", "2", "--seed", "5"]
    result = runner.invoke(app, [*args, "--format", "parquet", "--out", str(out), "--jobs", "2"])
    assert result.exit_code == 0, result.output
    paths = sorted(out.glob("*.parquet"))
    assert len(paths) == 2
    assert sorted(result.stdout.split()) == [str(p) for p in paths]
    # In-process and in order, the first run comes out the same, byte for byte.
    sc = load_scenario(scenario)
    assert expected_paths(sc, 2, 5, "parquet", out) == [out / p.name for p in paths]
    again = simulate_one(sc, run_seed(5, 0), "parquet", tmp_path / "api")
    assert again.read_bytes() == (out / again.name).read_bytes()
    for path in paths:
        truth = json.loads((out / f"{path.name}.truth.json").read_text(encoding="utf-8"))
        assert truth["scenario"] == "short"
        assert truth["recording"]["rate_hz"] == 250.0
        rows = pq.read_table(path).num_rows
        assert 0.8 * 250 * 6.3 * 0.8 < rows < 250 * 6.6  # 250 Hz, shifted and truncated


def test_cli_bad_scenario_is_one_error_line_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[faults]]\nkind = "melt"\n', encoding="utf-8")
    out = tmp_path / "out"
    result = runner.invoke(app, ["simulate", "--scenario", str(bad), "--out", str(out)])
    assert result.exit_code == 1
    assert "Error: " in result.output
    assert "bad.toml: faults[0]: field 'kind' is 'melt'" in result.output
    assert "Traceback" not in result.output
    assert not out.exists()


def test_cli_unknown_format_and_scenario(tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(
        app, ["simulate", "--scenario", "normal", "--format", "csv", "--out", str(out)]
    )
    assert result.exit_code == 1
    assert "Error: format 'csv' is not one of: bag, mcap, db3, parquet" in result.output
    assert not out.exists()
    result = runner.invoke(app, ["simulate", "--scenario", "nope", "--out", str(out)])
    assert result.exit_code == 1
    assert "Error: scenario 'nope': no such file and no shipped scenario" in result.output


def test_api_rejects_bad_counts(tmp_path):
    with pytest.raises(RecordingError, match="runs must be >= 1, got 0"):
        simulate("normal", 0, 0, "parquet", tmp_path)
    with pytest.raises(RecordingError, match="jobs must be >= 1, got 0"):
        simulate("normal", 1, 0, "parquet", tmp_path, jobs=0)
    assert not any(tmp_path.iterdir())
