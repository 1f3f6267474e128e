"""The PyBullet module and its clients, made quietly: the one place the package imports PyBullet from.

PyBullet's C code prints its build time on stderr when it is imported and `argv[0]=` on stdout when a client
connects; neither is for the user (a command's answer to bad input is one line). Every module takes `pb` and
`new_client` from here.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys

try:
    _LIBC = ctypes.CDLL(None)
except (OSError, TypeError):  # no C library to load this way (Windows)
    _LIBC = None


def _flush_c_stdio() -> None:
    if _LIBC is not None:
        _LIBC.fflush(None)


@contextlib.contextmanager
def quiet_fd(fd: int):
    """Send what C code writes to file descriptor `fd` (1: stdout, 2: stderr) to the null device meanwhile.

    PyBullet's C code prints `argv[0]=` on stdout when a client connects and its build time on stderr when it is
    imported; neither is for the user. C stdio buffers are flushed before the descriptor is put back, so nothing
    buffered meanwhile comes out later.
    """
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        saved = os.dup(fd)
    except OSError:  # no such descriptor (a detached process): nothing to keep quiet
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    _flush_c_stdio()
    os.dup2(null, fd)
    try:
        yield
    finally:
        _flush_c_stdio()
        os.dup2(saved, fd)
        os.close(saved)
        os.close(null)


with quiet_fd(2):
    import pybullet as pb  # noqa: E402  (imported quietly)
    from pybullet_utils import bullet_client  # noqa: E402


class _Client(bullet_client.BulletClient):
    """A BulletClient that a Ctrl-C during its connect leaves safe to collect: BulletClient.__del__ reads
    `_client`, which its __init__ sets only once connected (else 'Exception ignored in __del__' and a traceback
    are printed at exit)."""

    def __init__(self, connection_mode):
        self._client = -1
        super().__init__(connection_mode)


def new_client():
    """A headless PyBullet world (a DIRECT `BulletClient`): every client of the package is made here, quietly."""
    with quiet_fd(1):
        return _Client(pb.DIRECT)
