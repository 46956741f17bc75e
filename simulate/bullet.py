"""PyBullet, imported and connected without the banners its C code prints to stdout.

pybullet writes "pybullet build time: ..." on import (to file descriptor 2 in the builds
measured, 1 in others) and "argv[0]=" on every connect to descriptor 1, so they land in the
middle of CLI tables, JSON output and the demo's log. This module silences those descriptors
around those two calls only.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def native_stdout_silenced(*, stderr: bool = False) -> Iterator[None]:
    """Point file descriptor 1 (and 2 with `stderr`) at /dev/null for the block (C-level
    prints), then restore them."""
    with contextlib.ExitStack() as stack:
        for stream in (sys.stdout, sys.stderr) if stderr else (sys.stdout,):
            stack.enter_context(_silenced(stream))
        yield


@contextlib.contextmanager
def _silenced(stream: object) -> Iterator[None]:
    """Point the file descriptor under `stream` at /dev/null for the block, then restore it."""
    try:
        fd = stream.fileno()  # type: ignore[attr-defined]
    except (AttributeError, OSError, ValueError):  # no real descriptor (captured, closed)
        yield
        return
    stream.flush()  # type: ignore[attr-defined]
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        _flush_c_stdio()  # C's stdio is buffered: flush it while it still points at /dev/null
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


def _flush_c_stdio() -> None:
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


with native_stdout_silenced(stderr=True):
    import pybullet
    from pybullet_utils import bullet_client


def direct_client() -> bullet_client.BulletClient:
    """A new PyBullet physics client in DIRECT mode (no GUI), connected quietly."""
    with native_stdout_silenced():
        return bullet_client.BulletClient(connection_mode=pybullet.DIRECT)


__all__ = ["bullet_client", "direct_client", "native_stdout_silenced", "pybullet"]
