"""A run folder's checkpoints: the last two kept, each verified by a checksum on resume.

``checkpoint.pt`` is the latest, ``checkpoint.prev.pt`` the one before; ``checkpoints.json``
lists the SHA-256 of the checkpoints written whole (the last few). Writing: the bytes go to a
temporary file (fsynced), their checksum into the ledger, then the latest becomes the previous
and the new file the latest, each by an atomic rename; a crash or a full disk at any point
leaves at least one checkpoint that verifies. Reading takes the latest that verifies and loads,
saying what was wrong with any it passed over. A damaged ledger is not trusted (it would
condemn good checkpoints): the checkpoints are verified by loading them, with a warning, and a
resume writes the ledger anew.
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

from etgl_cli.errors import UserError, warn
from etgl_cli.runfolder.files import atomic_write, fsync_dir

CHECKPOINT = "checkpoint.pt"
PREVIOUS = "checkpoint.prev.pt"
LEDGER = "checkpoints.json"
KEEP_DIGESTS = 4
BEST = "best.pt"  # the agent of the best evaluation so far (``etgl evaluate --checkpoint best``)


def has_checkpoint(run_dir: Path) -> bool:
    return (run_dir / CHECKPOINT).is_file() or (run_dir / PREVIOUS).is_file()


def _digest(data: bytes | memoryview) -> str:
    return hashlib.sha256(data).hexdigest()


def _ledger(run_dir: Path) -> tuple[list[str] | None, str | None]:
    """The recorded checksums (None where there are none to trust: a run written before they
    were kept, or a damaged ledger), and what is wrong with a damaged one."""
    path = run_dir / LEDGER
    try:
        digests = json.loads(path.read_text())["sha256"]
    except FileNotFoundError:
        return None, None
    except (OSError, ValueError, KeyError, TypeError) as err:
        return None, f"{type(err).__name__}: {str(err)[:80]}"
    if not isinstance(digests, list) or not all(isinstance(d, str) for d in digests):
        return None, "its sha256 entry is not a list of checksums"
    return digests, None


def _write_ledger(run_dir: Path, digests: list[str]) -> None:
    atomic_write(run_dir / LEDGER, json.dumps({"sha256": digests[-KEEP_DIGESTS:]}, indent=1))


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
        _write_ledger(run_dir, [*(_ledger(run_dir)[0] or []), _digest(data)])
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


def _verified(
    run_dir: Path, name: str, ledger: list[str] | None
) -> tuple[dict[str, Any], str] | str:
    """The checkpoint ``name`` as a state and its checksum, or what is wrong with it."""
    path = run_dir / name
    if not path.is_file():
        return f"{name} is missing"
    data = path.read_bytes()
    if not data:
        return f"{name} is empty (0 bytes)"
    digest = _digest(data)
    if ledger is not None and digest not in ledger:
        return (
            f"{name} ({len(data):,} bytes) does not match the checksum recorded when it "
            "was written: it was cut short or changed"
        )
    try:
        state = torch.load(io.BytesIO(data), weights_only=False)
        if not isinstance(state, dict) or "loop" not in state:
            raise ValueError("not an etgl checkpoint")
    except Exception as err:  # torch raises many kinds for a damaged file
        return f"{name} cannot be read ({type(err).__name__}: {str(err)[:120]})"
    return state, digest


def _rebuild_ledger(run_dir: Path, loaded: str, digest: str) -> None:
    """A ledger from the checkpoints that load: the one a resume goes on from, and the
    previous one when it loads too (so either can still be verified later)."""
    digests = [digest]
    if loaded == CHECKPOINT and (run_dir / PREVIOUS).is_file():
        previous = _verified(run_dir, PREVIOUS, None)
        if not isinstance(previous, str):
            digests.insert(0, previous[1])
    _write_ledger(run_dir, digests)


def load_checkpoint(run_dir: Path, purpose: str = "resume") -> LoadedCheckpoint:
    """The newest checkpoint that verifies and loads; ``UserError`` if none does (its advice
    for ``purpose``: ``resume`` a run, or ``evaluate``, ``export`` or ``load`` its agent).

    A ledger that is missing or damaged vouches for nothing and condemns nothing: the
    checkpoints are verified by loading them, and a resume (which holds the folder's lock)
    writes the ledger anew from those that load."""
    ledger, damage = _ledger(run_dir)
    problems: list[str] = []
    for name in (CHECKPOINT, PREVIOUS):
        found = _verified(run_dir, name, ledger)
        if isinstance(found, str):
            if name == CHECKPOINT or (run_dir / name).is_file():
                problems.append(found)
            continue
        if ledger is None and purpose == "resume":
            _rebuild_ledger(run_dir, name, found[1])
        if damage is not None:
            rebuilt = "written anew" if purpose == "resume" else "left as it is"
            warn(
                f"{LEDGER} in '{run_dir}' (the checkpoints' checksums) is damaged ({damage}), "
                f"so it was not trusted: {name} was verified by loading it instead, and the "
                f"ledger is {rebuilt}."
            )
        return LoadedCheckpoint(found[0], name, problems)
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
