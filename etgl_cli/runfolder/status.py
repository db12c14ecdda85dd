"""A run's status: ``run.json`` (what it is doing, who runs it, how far it got), rewritten
atomically, and ``inspect_run``, which says once what a folder holds."""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from etgl_cli.runfolder.checkpoints import has_checkpoint
from etgl_cli.runfolder.files import atomic_write, holds_run, read_json_object
from etgl_cli.runfolder.lock import lock_holder

STATUSES = ("running", "interrupted", "failed", "finished")


def now_iso() -> str:
    return datetime.now(timezone.utc).astimezone().isoformat(timespec="seconds")


def read_status(run_dir: Path) -> dict[str, Any] | None:
    """The parsed ``run.json`` of a run folder, or None if there is none (or it is unreadable)."""
    return read_json_object(run_dir / "run.json")


def read_summary(run_dir: Path) -> dict[str, Any] | None:
    return read_json_object(run_dir / "summary.json")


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


@dataclass(frozen=True)
class RunFolderState:
    """What a run folder holds, read once: its recorded status, who holds its lock now, its
    summary when it finished, and whether it has a checkpoint to continue from."""

    path: Path
    holds_run: bool
    status: dict[str, Any]  # run.json ({} when there is none or it is unreadable)
    holder: Mapping[str, Any] | None  # the live process holding the lock, if any
    summary: dict[str, Any] | None  # summary.json, read only when run.json says finished
    has_checkpoint: bool

    @property
    def recorded(self) -> str | None:
        """run.json's status as written: running, interrupted, failed, finished (or None)."""
        value = self.status.get("status")
        return str(value) if value is not None else None

    @property
    def finished(self) -> bool:
        return self.recorded == "finished" and self.summary is not None

    @property
    def frames(self) -> int:
        return int(self.status.get("frames") or 0)

    @property
    def checkpoint_frames(self) -> int:
        return int(self.status.get("checkpoint_frames") or 0)


def inspect_run(path: Path) -> RunFolderState:
    status = read_status(path)
    summary = None
    if status is not None and status.get("status") == "finished":
        summary = read_summary(path)
    return RunFolderState(
        path=path,
        holds_run=holds_run(path),
        status=status or {},
        holder=lock_holder(path),
        summary=summary,
        has_checkpoint=has_checkpoint(path),
    )
