"""Atomic writes: all or nothing, the umask's mode, nothing left behind."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from trajcheck.core.files import atomic_write, write_bytes_atomic, write_text_atomic


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    yield
    os.umask(old)


def test_new_file_gets_the_mode_open_would_give(tmp_path: Path, umask_027: None) -> None:
    path = write_text_atomic(tmp_path / "sub" / "a.json", "{}\n")
    assert path.read_text() == "{}\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o640  # 0666 & ~0027, not mkstemp's 0600
    plain = tmp_path / "plain"
    plain.write_text("x")
    assert stat.S_IMODE(plain.stat().st_mode) == stat.S_IMODE(path.stat().st_mode)


def test_failed_write_keeps_the_old_content_and_leaves_no_temp(tmp_path: Path) -> None:
    path = write_bytes_atomic(tmp_path / "m.bin", b"old")

    def half_then_fail(tmp: Path) -> None:
        tmp.write_bytes(b"new but half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, half_then_fail)
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.bin"]


def test_replace_is_whole(tmp_path: Path) -> None:
    path = tmp_path / "r.txt"
    for text in ("first", "second, longer", "3"):
        write_text_atomic(path, text)
        assert path.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.txt"]
