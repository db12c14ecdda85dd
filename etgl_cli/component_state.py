"""What a checkpoint holds of a trial's components: every component's state and the env
streams (``checkpoint_state``), loaded back into freshly built ones (``restore_checkpoint``),
and the check that the networks are still finite before their state is saved."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import torch

from etgl_cli.build import Components
from etgl_cli.trial_stops import NonFiniteError


def checkpoint_state(comps: Components, loop: dict[str, Any]) -> dict[str, Any]:
    """Everything needed to continue: every component's state, the env streams, counters."""
    return {
        "loop": loop,
        "algo": comps.algo.state_dict(),
        "explorer": comps.explorer.state_dict(),
        "buffer": comps.buffer.state_dict(),
        "returns": getattr(comps.returns, "state_dict", dict)(),
        "relabel": comps.relabel.state_dict(),
        "env_rng": comps.env.unwrapped.np_random.bit_generator.state,
        "eval_env_rng": comps.eval_env.unwrapped.np_random.bit_generator.state,
        "env_state": _env_state(comps.env),
    }


def restore_checkpoint(comps: Components, state: dict[str, Any]) -> dict[str, Any]:
    """Load a checkpoint state into freshly built components; returns the loop counters."""
    comps.algo.load_state_dict(state["algo"])
    comps.explorer.load_state_dict(state["explorer"])
    comps.buffer.load_state_dict(state["buffer"])
    if hasattr(comps.returns, "load_state_dict"):
        comps.returns.load_state_dict(state["returns"])
    comps.relabel.load_state_dict(state["relabel"])
    comps.env.unwrapped.np_random.bit_generator.state = state["env_rng"]
    comps.eval_env.unwrapped.np_random.bit_generator.state = state["eval_env_rng"]
    if state.get("env_state") is not None:
        comps.env.unwrapped.set_state(state["env_state"])
    return state["loop"]


def _env_state(env: Any) -> np.ndarray | None:
    base = env.unwrapped
    return base.get_state() if hasattr(base, "get_state") else None


def check_parameters(comps: Components, frames: int, kept: Callable[[], str]) -> None:
    """``NonFiniteError`` naming the first network parameter that became NaN or inf by
    ``frames`` (``kept``: what the run folder keeps, for the message)."""
    for name, tensor in _tensors(comps.algo.state_dict()):
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise NonFiniteError(
                f"The network parameter '{name}' became non-finite (NaN or inf) by frame "
                f"{frames:,}, so the run stopped. {kept()} Lower the "
                "learning rates (algo.actor_lr, algo.critic_lr), then start a new run."
            )


def _tensors(state: Any, prefix: str = "") -> Iterator[tuple[str, torch.Tensor]]:
    if isinstance(state, torch.Tensor):
        yield prefix, state
    elif isinstance(state, dict):
        for key, value in state.items():
            yield from _tensors(value, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(state, list | tuple):
        for i, value in enumerate(state):
            yield from _tensors(value, f"{prefix}[{i}]")
