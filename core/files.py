"""Atomic file writes: the one way trajcheck writes a file that it or a user reads back.

A file is written to a temporary name in its target folder, flushed to disk (fsync) and renamed
over the target, so a reader sees the old file or the new one, never half of one, and a kill at
any moment leaves at most a hidden `.NAME.*.tmp` behind. The file gets the mode `open()` would
give a new file (0666 less the umask, so 0644 under the usual umask 022), not mkstemp's 0600.
"""

from __future__ import annotations

import os
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write", "default_file_mode", "write_bytes_atomic", "write_text_atomic"]

_UMASK_LOCK = threading.Lock()


def default_file_mode() -> int:
    """0666 less the process umask: the mode a plain `open(path, "w")` gives a new file."""
    with _UMASK_LOCK:  # os.umask can only be read by setting it
        mask = os.umask(0o022)
        os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Create or replace `path` all or nothing; `write(tmp)` writes the content to `tmp`.

    The parent folder is created if needed. On any error (or interrupt) the temporary file is
    removed and `path` keeps its previous content. Returns `path` as a Path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, default_file_mode())
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Create or replace `path` with `data`, atomically (see `atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Create or replace `path` with UTF-8 `text`, atomically (see `atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
