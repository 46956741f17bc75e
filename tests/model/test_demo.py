"""The interim `trajcheck demo`: the model stage on synthetic runs, through the CLI."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from trajcheck.eval.cli import app
from trajcheck.eval.experiment.demo import demo_tables, run_demo

runner = CliRunner()


def test_run_demo_recovers_offsets_and_the_truth() -> None:
    result = run_demo(n_runs=4, n_channels=3, seed=1, device="cpu")
    assert np.abs(result.estimated_offsets_s - result.true_offsets_s).max() < 0.002
    assert np.all(result.rms_error < 0.5 * result.noise)
    assert result.rho.shape == (3,)
    assert len(demo_tables(result)) == 3


def test_demo_command_prints_the_tables() -> None:
    result = runner.invoke(
        app, ["demo", "--runs", "3", "--channels", "3", "--device", "cpu", "--threads", "1"]
    )
    assert result.exit_code == 0, result.output
    for text in ("Runs: registration", "chosen rho", "worst offset error", "ch02.effort"):
        assert text in result.output


def test_demo_command_reports_a_bad_device() -> None:
    result = runner.invoke(app, ["demo", "--runs", "2", "--device", "quantum"])
    assert result.exit_code == 1
    assert "Error: device='quantum' is not a torch device" in result.output
