"""Fixtures for the model tests."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Run the model tests on one torch thread, restored afterwards.

    The suite shares 2 cores between several pytest processes; torch's OpenMP threads then
    thrash (an eigendecomposition measured 0.6 s on one thread, 10 s on two). Results do not
    depend on the thread count; only the wall time does.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


# The suite runs with --import-mode=importlib, which puts no test folder on sys.path: make the
# oracles (`model_oracles`) importable by the test modules.
sys.path.insert(0, str(Path(__file__).parent))
