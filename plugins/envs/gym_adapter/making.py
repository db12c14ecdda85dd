"""Making the inner env: ``gymnasium.make(ID)`` (registering Gymnasium-Robotics' envs when the
id is not registered yet), with one paragraph that says what to do where it fails."""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
from collections.abc import Iterator
from typing import Any

import gymnasium

from etgl_cli.errors import UserError, cut_for_message, did_you_mean
from etgl_plugins.envs.gym_adapter.config import GymGoalEnvConfig

ROBOTICS_HINT = (
    "Gymnasium-Robotics ids (PointMaze_*, AntMaze_*, Fetch*, HandManipulate*, ...) need that "
    "package: pip install -e '.[robotics]'."
)


def make_inner(env_id: str, config: GymGoalEnvConfig, render_mode: str | None) -> gymnasium.Env:
    if not env_id:
        raise UserError(
            "The Gymnasium adapter needs an id: name the environment gym:ID "
            "(e.g. gym:PointMaze_UMaze-v3)."
        )
    robotics_note, shown = "", cut_for_message(env_id)
    if env_id not in gymnasium.registry:
        robotics_note = _import_robotics(env_id)
    if env_id not in gymnasium.registry and ":" not in env_id:  # module:ID imports itself
        hint = did_you_mean(env_id, gymnasium.registry.keys())
        if not hint:  # a case slip: the same id in another case, named as registered
            same = [k for k in gymnasium.registry if k.lower() == env_id.lower()]
            hint = f" Did you mean '{same[0]}'?" if same else ""
        listing = robotics_note or (
            "List the registered ids with: "
            "python -c 'import gymnasium; gymnasium.pprint_registry()'."
        )
        raise UserError(
            f"Gymnasium has no environment '{shown}' (asked for as 'gym:{shown}').{hint} {listing}"
        )
    options: dict[str, Any] = dict(config.kwargs)
    if render_mode is not None:  # not every env takes the argument
        options["render_mode"] = render_mode
    if config.max_episode_steps is not None:
        options["max_episode_steps"] = config.max_episode_steps
    try:
        with _private_tempdir():
            return gymnasium.make(env_id, **options)
    except gymnasium.error.Error as err:
        raise UserError(
            f"gymnasium.make('{shown}') failed: {err}. {robotics_note}".rstrip()
        ) from None
    except TypeError as err:
        given = ", ".join(sorted(config.kwargs)) or "none"
        raise UserError(
            f"gymnasium.make('{shown}') rejected its arguments ({err}); the kwargs given were: "
            f"{given}. Fix or drop them (--set env.kwargs.NAME=VALUE)."
        ) from None
    except Exception as err:  # anything the env's own constructor raises
        raise UserError(build_failure(env_id, f"gymnasium.make('{shown}')", err)) from None


@contextlib.contextmanager
def _private_tempdir() -> Iterator[None]:
    """Build inside a temporary folder of our own: Gymnasium-Robotics' mazes write their model
    XML next to a TemporaryDirectory (in the system temp folder) and never delete it, one file
    per env made; the model is loaded in the constructor, so the folder can go after it."""
    with tempfile.TemporaryDirectory(prefix="etgl-gym-") as own:
        before, tempfile.tempdir = tempfile.tempdir, own
        try:
            yield
        finally:
            tempfile.tempdir = before


def build_failure(env_id: str, stage: str, err: Exception) -> str:
    """One paragraph for an env that fails inside its own code: what, where, what to try."""
    import traceback

    cause = type(err).__name__ + (f": {err}" if str(err) else "")
    frames = traceback.extract_tb(err.__traceback__)
    where = ""
    if frames:
        last = frames[-1]
        path = last.filename.replace("\\", "/")
        path = path.split("site-packages/")[-1]
        where = f" at {path}:{last.lineno} in {last.name}"
    versions = ", ".join(f"{name} {version}" for name, version in _versions().items())
    advice = _robot_env_advice(env_id) or (
        f"The env, or the package that provides it, may not work with the installed versions "
        f"({versions}); pick another env (see `etgl envs`) or install versions it supports."
    )
    return (
        f"Environment 'gym:{cut_for_message(env_id)}' could not be built: {stage} raised "
        f"{cause}{where}. {advice}"
    )


ROBOT_ENTRY_POINTS = (
    "gymnasium_robotics.envs.fetch",
    "gymnasium_robotics.envs.shadow_dexterous_hand",
)
"""Gymnasium-Robotics' robot envs (Fetch, the Shadow hand): they fail under MuJoCo 4."""


def _robot_env_advice(env_id: str) -> str:
    """Where a Gymnasium-Robotics robot env runs, when it failed under MuJoCo 4 (its
    ``set_joint_qpos`` assertion, docs/environments.md): ``.venv-metaworld`` and MuJoCo 3.3;
    empty for any other env or MuJoCo."""
    spec = gymnasium.registry.get(env_id)
    if not str(getattr(spec, "entry_point", "")).startswith(ROBOT_ENTRY_POINTS):
        return ""
    mujoco = _versions().get("mujoco", "")
    if not mujoco.split(".")[0].isdigit() or int(mujoco.split(".")[0]) < 4:
        return ""
    return (
        f"Gymnasium-Robotics' Fetch and Shadow-hand envs do not run under MuJoCo {mujoco}, "
        "the version this venv keeps for etgl's own envs; they run in .venv-metaworld, which "
        "pins MuJoCo 3.3.0: make setup-metaworld, then .venv-metaworld/bin/etgl train --env "
        f"gym:{env_id} ... (docs/environments.md, 'Meta-World and Fetch')."
    )


def _versions() -> dict[str, str]:
    from importlib import metadata

    found = {}
    for name in ("gymnasium", "gymnasium-robotics", "mujoco"):
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return found


def _import_robotics(env_id: str) -> str:
    """Register Gymnasium-Robotics' envs; returns a hint when the package is missing.

    The package prints a notice about its Adroit envs on import (via farama-notifications);
    it is shown only when an Adroit env is asked for.
    """
    notice = io.StringIO()
    try:
        with contextlib.redirect_stderr(notice):
            import gymnasium_robotics
    except ImportError:
        return ROBOTICS_HINT
    if notice.getvalue() and env_id.startswith("Adroit"):
        sys.stderr.write(notice.getvalue())
    gymnasium.register_envs(gymnasium_robotics)
    return ""
