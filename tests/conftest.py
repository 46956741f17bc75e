"""Fixtures shared by the whole suite."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

SEED = 20131221  # one seed for the suite: same data, same scores


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, seeded generator per test, so tests do not depend on their order."""
    return np.random.default_rng(SEED)


def _flip_data_page(path: Path, column: int = 1, n: int = 64) -> None:
    """Invert `n` bytes in the middle of column `column`'s first chunk (inside a data page)."""
    import pyarrow.parquet as pq

    col = pq.read_metadata(path).row_group(0).column(column)
    start = col.dictionary_page_offset if col.has_dictionary_page else col.data_page_offset
    raw = bytearray(path.read_bytes())
    mid = start + col.total_compressed_size // 2
    raw[mid : mid + n] = bytes(b ^ 0xFF for b in raw[mid : mid + n])
    path.write_bytes(raw)


@pytest.fixture
def flip_data_page() -> Callable[..., None]:
    """flip_data_page(path, column=1, n=64): damage a Parquet file inside one data page."""
    return _flip_data_page
