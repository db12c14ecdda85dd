"""A run folder's config: the one it was started with (``config.toml``), the refusal of an edit
since its checkpoint, a new total of frames, and the folder name a config gets by default."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path
from typing import Any

from etgl_cli.config import (
    CHANGEABLE_ON_RESUME,
    RunConfig,
    changes_since_saved,
    differences_text,
    load_config_file,
    validate_config,
)
from etgl_cli.errors import UserError
from etgl_cli.runfolder.files import holds_run
from etgl_cli.wording import etgl_program


def load_run_config(run_dir: Path) -> RunConfig:
    """The config a run folder was started with (its ``config.toml``)."""
    path = run_dir / "config.toml"
    if not run_dir.exists():
        raise UserError(
            f"'{run_dir}' does not exist; give the folder of a run (the folder etgl train "
            "wrote, holding its config.toml and checkpoints)."
        )
    if not run_dir.is_dir():
        holder = run_dir.parent
        hint = (
            f": '{holder}', the run folder this file is in"
            if holds_run(holder)
            else " (the folder etgl train wrote, holding its config.toml and checkpoints)"
        )
        raise UserError(f"'{run_dir}' is a file, not a run folder; give the folder of a run{hint}.")
    if not path.is_file():
        raise UserError(f"'{run_dir}' holds no config.toml, so it is not an etgl run folder.")
    data = load_config_file(path)
    try:
        return validate_config(data)
    except UserError as err:  # an edit, or a strategy that is no longer installed
        raise UserError(f"'{path}' no longer validates: {err}") from None


def default_run_dir(config: RunConfig, root: Path = Path("runs")) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    env = config.env["name"].replace(":", "-").replace("/", "-")
    return root / f"{env}-{config.preset}-s{config.seed}-{stamp}"


def with_frames(config: RunConfig, frames: int) -> RunConfig:
    schedule = config.schedule.model_copy(update={"frames": frames})
    return config.model_copy(update={"schedule": schedule})


def check_unchanged(
    run_dir: Path,
    config: RunConfig,
    saved: dict[str, Any] | None,
    purpose: str = "resume",
    checkpoint: str = "the run's last checkpoint",
) -> None:
    """Refuse a config.toml edited since the checkpoint, to resume it or to ``purpose`` its
    agent (evaluate, export, load: one check for all). Checkpoints from before this check
    carry no config: nothing to compare (``identity.changes_since_saved``)."""
    if saved is None:
        return
    changed = changes_since_saved(saved, config, CHANGEABLE_ON_RESUME)
    if not changed:
        return
    shown = differences_text(changed)
    file = run_dir / "config.toml"
    new_run = f"{etgl_program()} train --config {file} --out NEW_FOLDER"
    if purpose == "resume":
        raise UserError(
            f"'{file}' was changed since the run's last checkpoint: {shown}. A resumed run "
            "continues the run it was, so it refuses another config (only --frames and --track "
            f"may change on resume). Undo the edit, or start a new run with the new settings: "
            f"{new_run}."
        )
    raise UserError(
        f"'{file}' was changed since {checkpoint} was written: {shown}. The agent in it was "
        f"trained with the config it records, so etgl {purpose}s it with that config only. "
        f"Undo the edit, or train a new run with the new settings: {new_run}."
    )
