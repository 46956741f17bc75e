"""Module paths of earlier releases import the modules at their new homes."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("trajcheck.eval.detector", "trajcheck.eval.detect.estimator"),
        ("trajcheck.eval.local_engine", "trajcheck.eval.engines.local"),
        ("trajcheck.eval.scoring", "trajcheck.eval.detect.scoring"),
        ("trajcheck.eval.metrics", "trajcheck.eval.report.metrics"),
        ("trajcheck.eval.engine_ray", "trajcheck.eval.engines.ray"),
        ("trajcheck.simulate.robot", "trajcheck.core.robot"),
    ],
)
def test_old_path_is_the_same_module(old: str, new: str) -> None:
    assert importlib.import_module(old) is importlib.import_module(new)


def test_old_names_import_from_old_paths() -> None:
    from trajcheck.eval.detect import Detector as NewDetector
    from trajcheck.eval.detector import Detector
    from trajcheck.eval.engines import fit_lake as f
    from trajcheck.eval.engines import score_lake as s
    from trajcheck.eval.local_engine import fit_lake, score_lake
    from trajcheck.simulate.robot import JOINT_NAMES

    assert (Detector, fit_lake, score_lake) == (NewDetector, f, s)
    assert len(JOINT_NAMES) == 28


def test_unknown_old_name_is_still_an_import_error() -> None:
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("trajcheck.eval.no_such_module")


def test_python_dash_m_runs_an_old_path() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "trajcheck.eval.cli_compare", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert "--methods" in out.stdout
