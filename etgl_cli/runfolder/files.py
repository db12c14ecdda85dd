"""A run folder's files: which files make a folder a run's, its creation, and atomic, durable
writes.

A run folder is the unit everything else reads (``--resume``, sweeps, reports), so every file
in it is either complete or absent: writes go to a temporary file that is fsynced and renamed,
and the temporary file is removed whatever goes wrong (a full disk included).
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any

from etgl_cli.errors import UserError
from etgl_cli.wording import etgl_program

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


def holds_run(path: Path) -> bool:
    return path.is_dir() and any((path / name).exists() for name in RUN_FILES)


def population_members(folder: Path) -> list[Path]:
    """The member folders of a population folder (``--seeds ... --out DIR``): DIR holds no run
    itself, its ``s<seed>`` folders do. Empty for anything else."""
    if not folder.is_dir() or holds_run(folder):
        return []
    return sorted(
        (d for d in folder.iterdir() if d.is_dir() and holds_run(d)),
        key=lambda d: (len(d.name), d.name),
    )


NEW_FOLDER_HINT = "pick a new folder, or leave --out off for a fresh one under runs/"


def check_new_run_dir(path: Path) -> Path:
    """Refuse a file, or a folder that already holds run data (nothing is created); the
    message names the command that continues what the folder holds."""
    if path.exists() and not path.is_dir():
        raise UserError(f"--out '{path}' is a file; give a folder for the run (it is created).")
    if holds_run(path):
        raise UserError(
            f"--out '{path}' already holds a run; etgl never overwrites run data. Continue it "
            f"with `{etgl_program()} train --resume {path}`, {NEW_FOLDER_HINT}."
        )
    members = population_members(path)
    if members:
        raise UserError(
            f"--out '{path}' holds run folders ({folder_names(members)}), as a population's "
            f"folder does (etgl train --seeds ... --out {path}); a run's folder holds nothing "
            f"else. Continue the population with `{etgl_program()} train --resume {path}`, "
            f"{NEW_FOLDER_HINT}."
        )
    return path


def check_new_population_dir(folder: Path, member_dirs: list[Path]) -> None:
    """``etgl train --seeds ... --out DIR``: refuse DIR if it holds a run, or if one of these
    members' folders does (nothing is created); the message names the command that
    continues what DIR holds: a population folder resumes as one with ``--resume DIR``."""
    if folder.exists() and not folder.is_dir():
        raise UserError(f"--out '{folder}' is a file; give a folder for the population.")
    if holds_run(folder):  # a single run: its own --resume
        check_new_run_dir(folder)
    held = population_members(folder)
    if held and set(held) != set(member_dirs):
        # its population.csv lists one population: other seeds would rewrite it
        raise UserError(_other_population(folder, held, member_dirs))
    if held:  # these very seeds: the same population, to resume rather than start again
        raise UserError(
            f"--out '{folder}' already holds these seeds' run folders ({folder_names(held)}); "
            "etgl never overwrites run data. Continue the population with "
            f"`{etgl_program()} train --resume {folder}` (its members train on as one population), "
            f"{NEW_FOLDER_HINT}."
        )


def _other_population(folder: Path, held: list[Path], asked: list[Path]) -> str:
    """Why --seeds cannot go into a folder that holds a population of other seeds: which the
    folder holds, which were asked for, which differ, and the command that continues it."""
    new = [d for d in asked if d not in held]
    left_out = [d for d in held if d not in asked]
    differ = []
    if new:
        differ.append(f"{folder_names(new)} {'is' if len(new) == 1 else 'are'} not in it")
    if left_out:
        differ.append(f"{folder_names(left_out)} would be left out")
    return (
        f"--out '{folder}' holds a population of {folder_names(held)}, and --seeds asks for "
        f"{folder_names(asked)}: {' and '.join(differ)}. A population's folder holds one "
        "population, trained and resumed as one (its population.csv lists its members), and etgl "
        f"never overwrites run data. Continue the one there ({folder_names(held)}) with "
        f"`{etgl_program()} train --resume {folder}`; for a population of {folder_names(asked)}, "
        f"{NEW_FOLDER_HINT}."
    )


def folder_names(folders: list[Path], most: int = 4) -> str:
    """``s0, s1, s2, s3, ...``: the first ``most`` folders' names."""
    names = ", ".join(f.name for f in folders[:most])
    return names + (", ..." if len(folders) > most else "")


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


def read_json_object(path: Path) -> dict[str, Any] | None:
    """A JSON object file, or None if there is none (or it is unreadable, or not an object)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def clear_run_files(run_dir: Path) -> None:
    """Empty a folder of its run files (a restart in place, under its lock)."""
    import shutil

    for name in RUN_FILES:
        path = run_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
