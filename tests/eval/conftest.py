"""Make the eval tests' input builders (`lake_inputs`) importable by the test modules."""

from __future__ import annotations

import sys
from pathlib import Path

# The suite runs with --import-mode=importlib, which puts no test folder on sys.path.
sys.path.insert(0, str(Path(__file__).parent))
