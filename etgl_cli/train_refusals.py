"""The flags of ``etgl train`` that do not go together: each refusal one paragraph naming the
flags and what would work."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from etgl_cli.errors import UserError


def refuse_seed_beside_seeds(text: str, seed: int | None) -> None:
    if seed is not None:
        raise UserError(f"--seeds {text} and --seed {seed}: give one of them.")


def refuse_single_device(device: str | None) -> None:
    if device is not None:
        raise UserError(
            f"--device {device} places a population's stacked update (--seeds); a single "
            "run's update stays on the CPU, where one small network's update is fastest. "
            "Give --seeds, or leave --device out."
        )


def refuse_beside_resume(*flags: tuple[str, Any]) -> None:
    given = [flag for flag, value in flags if value]
    if given:
        raise UserError(
            f"--resume continues a run with the config saved in its folder, so "
            f"{', '.join(given)} cannot be combined with it; only --frames (a new, larger "
            "total), --track (the trackers from now on) and --quiet can. Start a new run to "
            "change settings."
        )


def refuse_track_beside_population(folder: Path, track: str | None) -> None:
    if track is not None:
        raise UserError(
            f"--track with --resume of the population folder '{folder}': its members resume "
            "with their own trackers; to change them, set track in each member's config.toml "
            "(track = [] for none; a resume takes that edit), or resume members one by one."
        )
