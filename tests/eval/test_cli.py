"""The `trajcheck` command's surface: subcommands, help text, exit codes.

The command functions are also called directly (no CliRunner): each is a plain function of
its module, raising the stages' errors, which `user_errors` maps to `Error: ...` and exit 1.
"""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
import warnings
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from trajcheck.core.errors import CoreError
from trajcheck.eval.cli import EXIT_NOT_AVAILABLE, app
from trajcheck.eval.cli.compare import compare, parse_methods
from trajcheck.eval.cli.demo import demo, wants_model_only
from trajcheck.eval.cli.detect import (
    Engine,
    fit,
    fit_summary,
    parse_where,
    run_rule_summary,
    score,
    score_summary,
)
from trajcheck.eval.cli.simulate import simulate
from trajcheck.eval.cli.support import (
    USER_ERRORS,
    FailOn,
    echo_failing,
    quiet,
    user_error_types,
    user_errors,
)
from trajcheck.eval.detect.calibration import RunCalibration
from trajcheck.eval.engines import ScoreReport
from trajcheck.eval.errors import DetectorFileError, EvalError, RecipeError
from trajcheck.ingest.errors import IngestError
from trajcheck.model.errors import ModelError
from trajcheck.simulate.errors import ScenarioError, SimulateError

PLANNED = (
    "simulate",
    "ingest",
    "fit",
    "score",
    "calibrate",
    "report",
    "plot",
    "export",
    "run",
    "info",
    "demo",
    "robots",
)
runner = CliRunner()


def test_help_lists_every_planned_subcommand() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for name in PLANNED:
        assert name in result.output


@pytest.mark.parametrize("name", PLANNED)
def test_every_subcommand_has_help_text(name: str) -> None:
    result = runner.invoke(app, [name, "--help"])
    assert result.exit_code == 0
    assert "Usage" in result.output
    assert len(result.output.splitlines()) > 3


def test_python_notes_after_form_feed_stay_out_of_the_help() -> None:
    # The docstrings' Python notes sit after "\f": neither the list nor a command's help shows them.
    assert "typer.Exit" not in runner.invoke(app, ["--help"]).output
    for name in PLANNED:
        assert "trajcheck` turns" not in runner.invoke(app, [name, "--help"]).output


def test_unbuilt_subcommand_says_so_and_exits_2() -> None:
    from trajcheck.eval.cli.support import not_available

    with pytest.raises(typer.Exit) as info:
        not_available("report")
    assert info.value.exit_code == EXIT_NOT_AVAILABLE


def test_version_prints_the_installed_version() -> None:
    from trajcheck.core.version import tool_version

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.stdout == f"trajcheck {tool_version()}\n"
    assert tool_version() == importlib.metadata.version("trajcheck")


def test_importing_the_command_loads_no_stage() -> None:
    # `trajcheck --help` stays fast: the error types load on first use, not at import.
    code = "import sys, trajcheck.eval.cli; print(sorted({'torch', 'pandas'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# -- support: the one error -> "Error: ..." mapping --------------------------------------------


def test_user_error_types_are_the_five_package_bases() -> None:
    assert user_error_types() == (CoreError, SimulateError, IngestError, ModelError, EvalError)
    assert user_error_types() == USER_ERRORS


@pytest.mark.parametrize("error", [CoreError, SimulateError, IngestError, ModelError, EvalError])
def test_user_errors_turn_each_package_error_into_one_line_and_exit_1(
    error: type[Exception], capsys: pytest.CaptureFixture[str]
) -> None:
    def command(x: int) -> None:
        raise error(f"bad x={x}")

    with pytest.raises(typer.Exit) as info:
        user_errors(command)(3)
    assert info.value.exit_code == 1
    captured = capsys.readouterr()
    assert (captured.out, captured.err) == ("", "Error: bad x=3\n")


def test_user_errors_pass_bugs_and_results_through() -> None:
    def bug() -> None:
        raise KeyError("a bug keeps its traceback")

    with pytest.raises(KeyError, match="a bug keeps"):
        user_errors(bug)()
    assert user_errors(lambda a, b=2: a * b)(21) == 42


# -- quiet by default ----------------------------------------------------------------------------


@pytest.mark.parametrize(("verbose", "shown"), [(False, 0), (True, 1)])
def test_warnings_stay_off_stderr_unless_verbose(verbose: bool, shown: int) -> None:
    with warnings.catch_warnings(record=True) as seen:
        quiet(verbose)
        warnings.warn("a third-party warning", UserWarning, stacklevel=1)
    assert len(seen) == shown


def test_importing_and_connecting_pybullet_prints_nothing() -> None:
    # PyBullet's "pybullet build time" banner (stderr) and "argv[0]=" (stdout) stay hidden.
    code = "from trajcheck.simulate.bullet import direct_client; direct_client().disconnect()"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert (out.stdout, out.stderr) == ("", "")


def test_failing_runs_are_named_on_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    rows = [
        {"run_id": "r1", "name": "walk_0412.bag", "verdict": "anomalous"},
        {"run_id": "r2", "name": "r2", "verdict": "unknown"},
    ]
    echo_failing(rows, FailOn.unknown.verdicts())
    assert capsys.readouterr().err == (
        "Failed: 2 run(s) anomalous or unknown (fail_on anomalous or unknown):\n"
        "  anomalous: walk_0412.bag (r1)\n"
        "  unknown: r2\n"
    )


# -- simulate ------------------------------------------------------------------------------------


def test_simulate_raises_the_simulators_error_for_an_unknown_scenario(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="scenario 'no_such': no such file"):
        simulate(scenario="no_such", out=tmp_path / "sim")
    assert not (tmp_path / "sim").exists()


# -- detect: fit and score -----------------------------------------------------------------------


def test_parse_where_splits_at_the_first_equals_and_strips() -> None:
    assert parse_where(None) == {}
    assert parse_where([]) == {}
    assert parse_where([" scenario = normal", "tag=a=b", "empty="]) == {
        "scenario": "normal",
        "tag": "a=b",
        "empty": "",
    }
    for bad in ("scenario", "=normal"):
        with pytest.raises(typer.BadParameter, match="expected COLUMN=VALUE"):
            parse_where([bad])


def test_fit_rejects_a_bad_where_before_reading_the_lake(tmp_path: Path) -> None:
    with pytest.raises(typer.BadParameter, match="--where 'behavior': expected COLUMN=VALUE"):
        fit(lake=tmp_path / "none", out=tmp_path / "m.model", where=["behavior"])
    assert not (tmp_path / "m.model").exists()


def _calibration(**kw: object) -> RunCalibration:
    base = {"rule": "parametric", "nominal": 0.05, "rate": 0.05, "n_runs": 12, "k": 0,
            "level": 0.97, "correlation": 0.6, "normality_p": (0.41, 0.123),
            "thresholds": (3.14159, 27.18281), "margin": 1.0, "runs_for_guarantee": 19}  # fmt: skip
    return RunCalibration(**{**base, **kw})


def test_fit_summary_states_the_rule_and_the_rate_it_delivers() -> None:
    det = SimpleNamespace(
        n_runs_=12, channels_=["a", "b", "c"], groups_=[0, 1], thresholds_=(3.14159, 27.18281),
        calibration_=_calibration(),
    )  # fmt: skip
    assert fit_summary(det, Path("m.model")) == (
        "fitted on 12 runs, 3 channels (2 groups); run thresholds 3.142 (window), "
        "27.18 (whole run); wrote m.model\n"
        "run rule: parametric (log-normal leave-one-out statistics, Gaussian copula; "
        "Shapiro-Wilk p = 0.41, 0.12): false-alarm rate 0.05 if that holds; a guarantee at "
        "0.05 (conformal) needs >= 19 training runs, have 12"
    )
    bad = _calibration(normality_p=(0.41, 0.01), margin=1.5)
    assert run_rule_summary(bad).endswith(
        "have 12; the statistics do not look log-normal (p < 0.05): the rate is not assured; "
        "thresholds x1.5 (loo_margin): the rate is below that"
    )
    ranked = _calibration(rule="conformal", n_runs=20, k=1, rate=1 / 21)
    assert run_rule_summary(ranked) == (
        "run rule: conformal (rank 1 of 21): false-alarm rate <= 0.0476 guaranteed for runs "
        "exchangeable with the training runs (asked 0.05)"
    )


def test_fit_summary_warns_when_the_registration_did_not_converge() -> None:
    reg = {"converged": False, "change_s": 3.2e-4, "rounds": 8, "tol_s": 1e-5}
    det = SimpleNamespace(
        n_runs_=12, channels_=["a"], groups_=[0], thresholds_=(3.0, 27.0),
        calibration_=_calibration(), fitted_on_={"registration": reg},
    )  # fmt: skip
    last = fit_summary(det, Path("m.model")).splitlines()[-1]
    assert last == (
        "warning: the registration did not converge (a run's model time still moved "
        "0.00032 s after 8 rounds; tolerance 1e-05 s)"
    )
    det.fitted_on_["registration"] = {**reg, "converged": True}
    assert len(fit_summary(det, Path("m.model")).splitlines()) == 2


def test_score_checks_its_options_before_loading_anything(tmp_path: Path) -> None:
    model = tmp_path / "none.model"
    with pytest.raises(typer.BadParameter, match="--address needs --engine ray"):
        score(model=model, lake=tmp_path, out=tmp_path / "S", address="auto")
    with pytest.raises(typer.BadParameter, match="--jobs is for the local engine"):
        score(model=model, lake=tmp_path, out=tmp_path / "S", engine=Engine("ray"), jobs=2)
    with pytest.raises(DetectorFileError, match=r"none\.model: no such model file"):
        score(model=model, lake=tmp_path, out=tmp_path / "S", engine=Engine("local"))
    bad = CliRunner().invoke(app, ["score", "--model", str(model), "--lake", str(tmp_path),
                                   "--out", str(tmp_path / "S"), "--jobs", "0"])  # fmt: skip
    assert bad.exit_code == 2
    assert "--jobs" in bad.output
    assert not (tmp_path / "S").exists()
    with pytest.raises(typer.Exit) as info:
        user_errors(score)(model=model, lake=tmp_path, out=tmp_path / "S")
    assert info.value.exit_code == 1


def test_score_summary_counts_only_this_calls_runs_by_verdict() -> None:
    runs = pd.DataFrame(
        {
            "run_id": ["r1", "r2", "r3", "r4", "old"],
            "verdict": ["normal", "anomalous", "anomalous", "unknown", "normal"],
        }
    )
    report = ScoreReport(out=Path("S"), scored=["r1", "r2", "r3"], skipped=["r4"], runs=runs)
    assert score_summary(report, Path("S")) == (
        "scored 3 runs, skipped 1 already scored; 2 anomalous, 1 normal, 1 unknown; wrote S"
    )
    assert score_summary(ScoreReport(out=Path("S"), runs=runs), Path("S")) == (
        "scored 0 runs, skipped 0 already scored; no runs; wrote S"
    )


# -- compare -------------------------------------------------------------------------------------


def test_parse_methods_keeps_the_order_and_drops_blanks() -> None:
    assert parse_methods(" pyod-lof, ,dtw-nn,") == ["pyod-lof", "dtw-nn"]
    assert parse_methods("") == []
    with pytest.raises(EvalError, match=r"unknown baseline\(s\) svm, knn; expected some of"):
        parse_methods("svm,pyod-lof,knn")


def test_compare_rejects_unknown_methods_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(EvalError, match=r"--methods: unknown baseline\(s\) svm"):
        compare(recipe="paper", work=tmp_path / "w", methods="svm")
    assert not (tmp_path / "w").exists()


def test_python_m_compare_runs_the_command_on_its_own() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "trajcheck.eval.cli.compare", "--methods", "svm"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 1
    assert "Error: --methods: unknown baseline(s) svm" in out.stderr


# -- demo ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "expected"),
    [
        ({}, False),
        ({"model_only": True}, True),
        ({"runs": 3}, True),
        ({"channels": 1}, True),
        ({"seed": 0}, True),  # seed 0 is given, not absent
        ({"device": "cpu"}, True),
        ({"threads": 1}, True),
    ],
)
def test_model_only_is_implied_by_any_model_option(options: dict, expected: bool) -> None:
    assert wants_model_only(options.pop("model_only", False), **options) is expected


def test_demo_names_a_missing_recipe(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(RecipeError, match="recipe 'no_such': no such file"):
        demo(recipe="no_such", work=tmp_path / "w")
    with pytest.raises(typer.Exit) as info:
        user_errors(demo)(recipe="no_such", work=tmp_path / "w")
    assert info.value.exit_code == 1
    assert capsys.readouterr().err.startswith("Error: recipe 'no_such': no such file")
