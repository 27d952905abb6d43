"""Silencing PyBullet's C-level chatter (build-time banner, ``argv[0]=``, ``b3Warning`` lines)."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_output() -> Iterator[None]:
    """Redirect file descriptors 1 and 2 (C ``printf`` output) to ``/dev/null`` inside the block.

    Python's ``sys.stdout``/``sys.stderr`` are flushed first so nothing written before is lost; Python
    exceptions raised inside still propagate and are printed by whoever catches them. If the descriptors cannot
    be duplicated (an unusual embedded interpreter), the block runs unsilenced.
    """
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(1), os.dup(2)]
    except (OSError, ValueError, AttributeError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _flush_c_stdio()
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


def _flush_c_stdio() -> None:
    """Flush the C library's buffers, so buffered chatter lands in ``/dev/null`` rather than later."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass
