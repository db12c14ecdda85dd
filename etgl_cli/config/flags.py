"""``etgl train``'s flags as a run config: the flags assembled into the last source of
``resolve`` (after the preset, ``--config FILE`` and ``--set``), and ``--track``'s names."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from etgl_cli.config.files import load_config_file
from etgl_cli.config.resolve import resolve
from etgl_cli.config.schema import RunConfig
from etgl_cli.config.values import parse_set
from etgl_cli.errors import UserError, cut_for_message


def parse_track(text: str, resuming: bool = False) -> list[str]:
    """``--track wandb,mlflow,tensorboard`` -> the names, each known, none twice. No name at
    all (``--track ""``) means untracked: refused on a new run (leave --track out), taken by
    ``--resume`` (continue without the run's trackers)."""
    known = ("tensorboard", "wandb", "mlflow")
    names = [part.strip().lower() for part in text.split(",") if part.strip()]
    if not names and not resuming:
        raise UserError(
            f"--track '{cut_for_message(text)}' names no tracker; leave --track out to train "
            "without one, or name them (e.g. --track wandb,mlflow). With --resume, --track '' "
            "continues a tracked run without its trackers."
        )
    for name in names:
        if name not in known:
            raise UserError(
                f"--track '{cut_for_message(text)}': '{cut_for_message(name)}' is not a "
                f"tracker; use any of {', '.join(known)}, "
                "comma-separated (e.g. --track wandb,mlflow)."
            )
    return list(dict.fromkeys(names))


def build_config(
    *,
    env: str | None = None,
    explore: str | None = None,
    buffer: str | None = None,
    returns: str | None = None,
    algo: str | None = None,
    preset: str | None = None,
    frames: int | None = None,
    seed: int | None = None,
    eval_every: int | None = None,
    checkpoint_every: int | None = None,
    tensorboard: bool = False,
    sets: list[str] | None = None,
    config_file: Path | None = None,
    track: str | None = None,
) -> RunConfig:
    """The run config from ``etgl train``'s flags: preset, file, ``--set`` and the flags, in
    that order (the flags win)."""
    file_data = load_config_file(config_file) if config_file else {}
    set_data = parse_set(sets or [])
    flags: dict[str, Any] = {}
    for section, name in (
        ("env", env),
        ("explorer", explore),
        ("buffer", buffer),
        ("returns", returns),
        ("algo", algo),
    ):
        if name is not None:
            flags[section] = {"name": name}
    if preset is not None:
        flags["preset"] = preset
    if seed is not None:
        flags["seed"] = seed
    if tensorboard:
        flags["tensorboard"] = True
    if track is not None:
        names = parse_track(track)
        flags["tensorboard"] = flags.get("tensorboard", False) or "tensorboard" in names
        flags["track"] = [n for n in names if n != "tensorboard"]
    schedule = {
        k: v
        for k, v in (
            ("frames", frames),
            ("eval_every", eval_every),
            ("checkpoint_every", checkpoint_every),
        )
        if v is not None
    }
    if schedule:
        flags["schedule"] = schedule
    return resolve(file_data=file_data, set_data=set_data, flag_data=flags)
