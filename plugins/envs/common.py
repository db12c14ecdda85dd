"""What every built-in environment's constructor does the same way."""

from __future__ import annotations

from typing import Any, TypeVar

from pydantic import BaseModel

ConfigT = TypeVar("ConfigT", bound=BaseModel)


def env_config(
    model: type[ConfigT], config: BaseModel | dict[str, Any] | None, overrides: dict[str, Any]
) -> ConfigT:
    """The env's config from a model, a dict or nothing, with keyword overrides on top.

    So ``Env(Config(...))``, ``Env({...})`` and ``gymnasium.make(id, max_steps=50)`` all work.
    """
    if config is None:
        return model(**overrides)
    data = config.model_dump() if isinstance(config, BaseModel) else dict(config)
    return model.model_validate({**data, **overrides})


def check_render_mode(metadata: dict[str, Any], render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in metadata["render_modes"]:
        raise ValueError(f"render_mode {render_mode!r} is not one of {metadata['render_modes']}")
