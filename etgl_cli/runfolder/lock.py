"""One writer per run folder (and per sweep folder): an exclusive ``flock`` on ``<folder>/.lock``,
who holds it, and the one message that says a folder is taken."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from etgl_cli.errors import UserError

LOCK_FILE = ".lock"


def in_use(folder: Path, holder: Mapping[str, Any], what: str = "run folder") -> UserError:
    """The refusal of a folder a live process writes (``holder``: its ``pid`` and ``host``), the
    same whichever path finds it: ``--resume``, a sweep, the Python API, the lock itself."""
    pid = holder.get("pid") or "unknown"
    host = holder.get("host") or "this host"
    return UserError(
        f"The {what} '{folder}' is in use by a live etgl process (pid {pid} on {host}); one "
        f"{what} has one writer. Wait for it to finish, or stop it (kill -INT {pid}: it "
        "checkpoints) and then resume it."
    )


class RunLock:
    """One writer per run folder: an exclusive ``flock`` on ``<run>/.lock`` held for the run.

    The kernel drops the lock when its holder dies, however it dies, so a stale lock (a dead
    pid in the file) is simply taken over.
    """

    def __init__(self, run_dir: Path, what: str = "run folder") -> None:
        self.run_dir = run_dir
        self.what = what  # "run folder" or "sweep folder", for messages
        self.path = run_dir / LOCK_FILE
        self.fd: int | None = None

    def acquire(self) -> RunLock:
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise UserError(
                f"Cannot lock the {self.what} '{self.run_dir}': {err.strerror}."
            ) from None
        try:
            # A few tries: a reader probing the lock (``lock_holder``) holds it for an instant.
            for attempt in range(10):
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if attempt == 9:
                        raise
                    time.sleep(0.01)
        except OSError as err:
            holder = _holder_of(fd)
            os.close(fd)
            if err.errno not in (errno.EWOULDBLOCK, errno.EACCES):
                raise UserError(f"Cannot lock '{self.path}': {err.strerror}.") from None
            raise in_use(self.run_dir, holder, self.what) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self.fd, fcntl.LOCK_UN)
                os.close(self.fd)
            self.fd = None


def _holder_of(fd: int) -> dict[str, Any]:
    """The ``pid`` and ``host`` a lock file names (None where it names none)."""
    words = os.read(fd, 200).decode(errors="replace").split()
    return {"pid": words[0] if words else None, "host": words[1] if len(words) > 1 else None}


def lock_holder(run_dir: Path) -> Mapping[str, Any] | None:
    """Who holds the folder's lock now, or None when nobody does (a dead holder included)."""
    path = run_dir / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        holder = _holder_of(fd)
        os.close(fd)
        return holder
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)
    return None
