"""What a population says when it does not end with its table: interrupted (each member's
frames, the command that resumes it), failed, or already finished on a resume."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from etgl_cli.runfolder.status import read_status
from etgl_cli.signals import stop_reason
from etgl_cli.trial_stops import TrialFailed, TrialInterrupted
from etgl_cli.wording import etgl_program


def members_frames(members: list[Path]) -> str:
    """``s0 at 52,233 frames, s1 at 52,905``: where each member's run.json says it stopped."""
    parts = []
    for member in members:
        frames = (read_status(member) or {}).get("frames")
        if isinstance(frames, int):
            parts.append(f"{member.name} at {frames:,}" + (" frames" if not parts else ""))
    return ", ".join(parts)


def say_interrupted(
    stop: TrialInterrupted, out: Path | None, err_console: Any, members: list[Path]
) -> int:
    """The stop in one line (the members' frames, how each resumes); its exit code."""
    if out is None:  # the members' folders are apart: each resumes alone
        how = (
            "every member checkpointed"
            if stop.checkpointed
            else "every member stopped at once, from its last checkpoint"
        )
        message = f"{stop} ({how}; each resumes alone the same way)"
    else:
        where = members_frames(members) or f"{stop.run_dir.name} at {stop.frames:,} frames"
        when = (
            f", every member checkpointed ({where})"
            if stop.checkpointed
            else " at once, before the next checkpoint: each member resumes from its last one "
            "and trains the frames since again"
        )
        message = (
            f"interrupted ({stop_reason(stop.signum)}){when}; resume the population with: "
            f"{etgl_program()} train --resume {out}"
        )
    err_console.print(message, markup=False, highlight=False, soft_wrap=True)
    return stop.exit_code


def say_failed(failure: TrialFailed, err_console: Any) -> int:
    err_console.print(f"error: {failure}", markup=False, highlight=False, soft_wrap=True)
    return 1


def say_if_finished(folder: Path, members: list[Path], frames: int | None, console: Any) -> bool:
    """``--resume`` of a population whose every member has finished (at ``frames`` or more,
    when given): said, as a single run's resume says it; True if so (nothing to train)."""
    statuses = [read_status(member) or {} for member in members]
    done = [s.get("frames") for s in statuses if s.get("status") == "finished"]
    if len(done) != len(members) or not all(isinstance(f, int) for f in done):
        return False
    if frames is not None and any(frames > f for f in done):
        return False
    most = max(done)
    console.print(
        f"{folder}: every member already finished ({members_frames(members)}); nothing to "
        f"do. Give --frames N (N > {most:,}) to extend them.",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return True
