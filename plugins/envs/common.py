"""What every built-in environment does alike: its config, render-mode check, rendering."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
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


def render_layout(draw: Callable[[Any], None]) -> np.ndarray:
    """``rgb_array`` rendering without OpenGL: ``draw(ax)`` on a small matplotlib canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 4), dpi=64)
    canvas = FigureCanvasAgg(fig)
    draw(fig.add_axes((0.02, 0.02, 0.96, 0.96)))
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def wrapped_rgb_frame(name: str, render_mode: str | None, inner: Any) -> Any:
    """The wrapped env's own ``rgb_array`` frame (the wrapper was made with ``render_mode =
    "rgb_array"``, as ``etgl evaluate --video`` makes it; the size is the inner env's)."""
    if render_mode != "rgb_array":
        raise RuntimeError(f"{name} was made with render_mode={render_mode!r}, not 'rgb_array'")
    return inner.render()


def checked_actions(actions: Any, rows: int, width: int, low: Any, high: Any) -> np.ndarray:
    """A model's actions for ``rows`` states: [rows, width] float64, no NaN, in the box."""
    acts = np.asarray(actions, dtype=np.float64).reshape(-1, width)
    if acts.shape[0] != rows:
        raise ValueError(f"{rows} states but {acts.shape[0]} actions")
    if np.isnan(acts).any():
        raise ValueError("actions contain NaN")
    return np.clip(acts, low, high)
