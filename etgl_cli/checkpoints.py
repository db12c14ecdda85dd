"""A run folder's checkpoints: the last two kept, each verified by a checksum on resume.

``checkpoint.pt`` is the latest, ``checkpoint.prev.pt`` the one before; ``checkpoints.json``
lists the SHA-256 of the checkpoints written whole (the last few). Writing: the bytes go to a
temporary file (fsynced), their checksum into the ledger, then the latest becomes the previous
and the new file the latest, each by an atomic rename; a crash or a full disk at any point
leaves at least one checkpoint that verifies. Reading takes the latest that verifies and loads,
saying what was wrong with any it passed over.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from etgl_cli.errors import UserError
from etgl_cli.rundir import atomic_write, fsync_dir

CHECKPOINT = "checkpoint.pt"
PREVIOUS = "checkpoint.prev.pt"
LEDGER = "checkpoints.json"
KEEP_DIGESTS = 4


def has_checkpoint(run_dir: Path) -> bool:
    return (run_dir / CHECKPOINT).is_file() or (run_dir / PREVIOUS).is_file()


def _digest(data: bytes | memoryview) -> str:
    return hashlib.sha256(data).hexdigest()


def _ledger(run_dir: Path) -> list[str] | None:
    """The verified checksums, or None for a run written before checksums were kept."""
    path = run_dir / LEDGER
    try:
        return list(json.loads(path.read_text())["sha256"])
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError):
        return []  # a damaged ledger vouches for nothing


def write_checkpoint(run_dir: Path, state: dict[str, Any]) -> None:
    buffer = io.BytesIO()
    torch.save(state, buffer)  # in memory first: a full disk fails in plain file writes
    data = buffer.getbuffer()
    tmp = run_dir / f"{CHECKPOINT}.{os.getpid()}.tmp"
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        digests = [*(_ledger(run_dir) or []), _digest(data)][-KEEP_DIGESTS:]
        atomic_write(run_dir / LEDGER, json.dumps({"sha256": digests}, indent=1))
        if (run_dir / CHECKPOINT).exists():
            os.replace(run_dir / CHECKPOINT, run_dir / PREVIOUS)
        os.replace(tmp, run_dir / CHECKPOINT)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(run_dir)


@dataclass
class LoadedCheckpoint:
    state: dict[str, Any]
    name: str  # which file it came from
    passed_over: list[str]  # what was wrong with the newer ones, if any


def load_checkpoint(run_dir: Path, purpose: str = "resume") -> LoadedCheckpoint:
    """The newest checkpoint that verifies and loads; ``UserError`` if none does (its advice
    for ``purpose``: ``resume`` a run, or ``evaluate``, ``export`` or ``load`` its agent)."""
    ledger = _ledger(run_dir)
    problems: list[str] = []
    for name in (CHECKPOINT, PREVIOUS):
        path = run_dir / name
        if not path.is_file():
            if name == CHECKPOINT:
                problems.append(f"{name} is missing")
            continue
        data = path.read_bytes()
        if not data:
            problems.append(f"{name} is empty (0 bytes)")
            continue
        if ledger is not None and _digest(data) not in ledger:
            problems.append(
                f"{name} ({len(data):,} bytes) does not match the checksum recorded when it "
                "was written: it was cut short or changed"
            )
            continue
        try:
            state = torch.load(io.BytesIO(data), weights_only=False)
            if not isinstance(state, dict) or "loop" not in state:
                raise ValueError("not an etgl checkpoint")
        except Exception as err:  # torch raises many kinds for a damaged file
            problems.append(f"{name} cannot be read ({type(err).__name__}: {str(err)[:120]})")
            continue
        return LoadedCheckpoint(state, name, problems)
    if purpose != "resume":
        raise UserError(
            f"The run in '{run_dir}' has no checkpoint to {purpose}: {'; '.join(problems)}, "
            f"and no earlier checkpoint ({PREVIOUS}) verifies. A run writes one every "
            f"schedule.checkpoint_every frames and at its end; {purpose} it after that."
        )
    raise UserError(
        f"The run in '{run_dir}' cannot be resumed: {'; '.join(problems)}, and no earlier "
        f"checkpoint ({PREVIOUS}) verifies. Its CSV files are intact up to that checkpoint, "
        "but training cannot continue without one: start the run again (remove the folder, or "
        "train into another --out; in a sweep, remove the trial's folder and rerun the sweep "
        "command, which reruns that trial)."
    )
