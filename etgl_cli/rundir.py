"""The run folder: its creation, the one-writer lock, ``run.json`` and atomic, durable writes.

A run folder is the unit everything else reads (``--resume``, sweeps, reports), so every file
in it is either complete or absent: writes go to a temporary file that is fsynced and renamed,
and the temporary file is removed whatever goes wrong (a full disk included).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import time
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from etgl_cli.errors import UserError

# Files (and folders) that mark a folder as holding a run: ``etgl train --out`` never reuses one.
RUN_FILES = (
    "config.toml",
    "metrics.csv",
    "episodes.csv",
    "checkpoint.pt",
    "checkpoint.prev.pt",
    "checkpoints.json",
    "best.pt",
    "summary.json",
    "run.json",
    "tensorboard",
    "tracking.json",
    "wandb",
    "mlruns",
    "videos",
    "visits.npy",
)
VIDEOS = "videos"  # schedule.video_every's recordings
LOCK_FILE = ".lock"
STATUSES = ("running", "interrupted", "failed", "finished")


def now_iso() -> str:
    return datetime.now(timezone.utc).astimezone().isoformat(timespec="seconds")


def holds_run(path: Path) -> bool:
    return path.is_dir() and any((path / name).exists() for name in RUN_FILES)


def check_new_run_dir(path: Path) -> Path:
    """Refuse a file, or a folder that already holds run data (nothing is created)."""
    if path.exists() and not path.is_dir():
        raise UserError(f"--out '{path}' is a file; give a folder for the run (it is created).")
    if holds_run(path):
        raise UserError(
            f"--out '{path}' already holds a run; etgl never overwrites run data. Continue it "
            f"with `etgl train --resume {path}`, pick a new folder, or leave --out off for a "
            "fresh one under runs/."
        )
    return path


def create_run_dir(path: Path, *, unique: bool) -> Path:
    """Create the run folder; with ``unique`` (no ``--out``) add ``-2``, ``-3``... if taken.

    ``mkdir`` without ``exist_ok`` is atomic, so two runs started in the same second never
    share a folder.
    """
    candidate = path
    for n in range(2, 10_000):
        try:
            candidate.mkdir(parents=True, exist_ok=not unique)
            if not unique:
                check_new_run_dir(candidate)  # it may have been taken since the first check
            return candidate
        except FileExistsError:
            candidate = path.with_name(f"{path.name}-{n}")
        except OSError as err:
            raise UserError(
                f"Cannot create the run folder '{candidate}': {err.strerror}."
            ) from None
    raise UserError(f"Cannot find a free run folder name next to '{path}'.")


# --------------------------------------------------------------------------- durable writes


def fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write(path: Path, data: bytes | str) -> None:
    """Write ``path`` so that it is either the old file or the whole new one, never a part."""
    payload = data.encode() if isinstance(data, str) else data
    atomic_write_with(path, lambda f: f.write(payload))


def atomic_write_with(path: Path, write: Any) -> None:
    """``write(file)`` into a temporary file beside ``path``, fsync, rename; no ``.tmp`` left."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(path.parent)


def remove_stale_temporaries(run_dir: Path) -> None:
    """Temporary files left by a process killed mid-write (SIGKILL cannot clean up)."""
    for tmp in run_dir.glob("*.tmp"):
        with contextlib.suppress(OSError):
            tmp.unlink()


def truncate_csv(path: Path, rows: int) -> None:
    """Keep the header and the first ``rows`` rows of a CSV written by a checkpointed run."""
    lines = path.read_bytes().splitlines(keepends=True) if path.exists() else []
    complete = [line for line in lines if line.endswith(b"\n")]
    if len(complete) < rows + 1:
        raise UserError(
            f"'{path}' has {max(len(complete) - 1, 0)} complete rows but the checkpoint "
            f"recorded {rows}; the folder was changed by hand, so it cannot be resumed."
        )
    atomic_write(path, b"".join(complete[: rows + 1]))


# --------------------------------------------------------------------------- status


def read_json_object(path: Path) -> dict[str, Any] | None:
    """A JSON object file, or None if there is none (or it is unreadable, or not an object)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def read_status(run_dir: Path) -> dict[str, Any] | None:
    """The parsed ``run.json`` of a run folder, or None if there is none (or it is unreadable)."""
    return read_json_object(run_dir / "run.json")


def pid_alive(pid: Any, host: Any) -> bool:
    """Whether ``pid`` still runs (only knowable on this host; elsewhere assume it does)."""
    if not isinstance(pid, int):
        return False
    if host != socket.gethostname():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunStatus:
    """``run.json``: status plus who runs it and how far it got, rewritten atomically."""

    def __init__(self, run_dir: Path, total_frames: int, started: str | None = None) -> None:
        self.path = run_dir / "run.json"
        self.data: dict[str, Any] = {
            "status": "running",
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": started or now_iso(),
            "frames": 0,
            "total_frames": total_frames,
            "eval_success": None,
        }

    def update(self, status: str | None = None, **fields: Any) -> None:
        if status is not None:
            assert status in STATUSES, status
            self.data["status"] = status
        self.data.update(fields)
        self.data["updated"] = now_iso()
        atomic_write(self.path, json.dumps(self.data, indent=2))

    def try_update(self, status: str, **fields: Any) -> bool:
        """Best effort (the disk may be full or the folder gone): says whether it was written."""
        try:
            self.update(status, **fields)
        except OSError:
            return False
        return True


# --------------------------------------------------------------------------- lock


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
            holder = os.read(fd, 200).decode(errors="replace").split()
            os.close(fd)
            if err.errno not in (errno.EWOULDBLOCK, errno.EACCES):
                raise UserError(f"Cannot lock '{self.path}': {err.strerror}.") from None
            pid = holder[0] if holder else "unknown"
            host = holder[1] if len(holder) > 1 else "this host"
            raise UserError(
                f"The {self.what} '{self.run_dir}' is in use by a live etgl process (pid {pid} "
                f"on {host}); one {self.what} has one writer. Wait for it to finish, or stop it "
                f"(kill -INT {pid}: it checkpoints) and then resume it."
            ) from None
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
        words = os.read(fd, 200).decode(errors="replace").split()
        os.close(fd)
        return {"pid": words[0] if words else None, "host": words[1] if len(words) > 1 else None}
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)
    return None
