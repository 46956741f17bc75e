"""Make the eval tests' input builders (`lake_inputs`) importable by the test modules."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# The suite runs with --import-mode=importlib, which puts no test folder on sys.path.
sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="session")
def scored(tmp_path_factory: pytest.TempPathFactory):  # -> scored_inputs.Scored
    """A small lake, fitted and scored once per session (`scored_inputs.make_scored`)."""
    from scored_inputs import make_scored

    return make_scored(tmp_path_factory.mktemp("scored"))
