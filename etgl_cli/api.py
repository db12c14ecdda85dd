"""The Python API: a trained agent from a run folder, and training from a config.

    import etgl_cli as etgl

    agent = etgl.load("runs/umaze-etgl-model-s0-20261216-120000")
    env = agent.make_env()
    obs, _ = env.reset(seed=0)
    action = agent.act(obs)            # the greedy action for a dict observation
    actions = agent.act(batch)         # or for a batch: dict of [B, ...] arrays

    result = etgl.train(etgl.make_config(env="umaze", frames=20_000), "runs/mine")

Loading never takes a run's lock and writes nothing: a run still training can be loaded (its
newest checkpoint that verifies).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from etgl_cli.config import RunConfig
from etgl_cli.errors import UserError


@dataclass
class Agent:
    """A trained deterministic policy and the config it was trained with."""

    config: RunConfig
    policy: Any  # the numpy deterministic policy (online or target actor): obs -> action
    actor: str  # "online" or "target"
    checkpoint: str  # the checkpoint file it came from
    checkpoint_frames: int
    run_dir: Path
    actor_module: Any = None  # the torch actor the policy was copied from (``export``)
    passed_over: list[str] = field(default_factory=list)  # newer checkpoints that failed (why)

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        """The greedy action for one observation dict, or [B, act] for a dict of batches."""
        observation = np.asarray(obs["observation"], dtype=np.float32)
        goal = np.asarray(obs["desired_goal"], dtype=np.float32)
        if observation.ndim == 1:
            return np.asarray(self.policy({"observation": observation, "desired_goal": goal}))
        return np.stack(
            [
                np.asarray(self.policy({"observation": o, "desired_goal": g}), dtype=np.float32)
                for o, g in zip(observation, goal, strict=True)
            ]
        )

    def make_env(self, render_mode: str | None = None) -> Any:
        """A fresh instance of the env the agent was trained on (with the run's env options;
        ``render_mode="rgb_array"`` for frames)."""
        from etgl_cli.build import make_env

        return make_env(self.config, render_mode)


def load(run_dir: str | Path, actor: str | None = None, checkpoint: str = "last") -> Agent:
    """The agent of a run folder: ``checkpoint="last"``, its newest checkpoint that verifies;
    ``"best"``, the agent of its best evaluation so far (``best.pt``). ``actor``: ``online``
    or ``target``; default the one the run evaluated with (``schedule.eval_actor``)."""
    from etgl_cli.build import build_components
    from etgl_cli.run_folder import load_run_config

    run_dir = Path(run_dir)
    config = load_run_config(run_dir)
    actor = actor or config.schedule.eval_actor
    if actor not in ("online", "target"):
        raise UserError(f"actor '{actor}' is not an actor; use online or target.")
    if checkpoint not in ("last", "best"):
        raise UserError(f"checkpoint '{checkpoint}' is not one; use last or best.")
    name, frames, algo_state, passed_over = _agent_state(run_dir, checkpoint)
    comps = build_components(config)
    comps.algo.load_state_dict(algo_state)
    algo = comps.algo
    if actor == "target" and not hasattr(algo, "target_policy"):
        raise UserError(
            f"The run's algorithm ({config.algo['name']}) has no target actor; use the online one."
        )
    policy = algo.target_policy() if actor == "target" else algo.policy()
    module = algo.actor_target if actor == "target" else algo.actor
    return Agent(config, policy, actor, name, frames, run_dir, module, passed_over=passed_over)


def _agent_state(run_dir: Path, checkpoint: str) -> tuple[str, int, dict[str, Any], list[str]]:
    """(file, frames, the algorithm's state, what was wrong with newer checkpoints it passed
    over) of the checkpoint asked for."""
    import torch

    from etgl_cli.checkpoints import load_checkpoint
    from etgl_cli.run_folder import BEST

    if checkpoint == "last":
        loaded = load_checkpoint(run_dir, purpose="evaluate")
        frames = int(loaded.state["loop"]["frames"])
        return loaded.name, frames, loaded.state["algo"], loaded.passed_over
    path = run_dir / BEST
    try:
        state = torch.load(path, weights_only=False)
        return BEST, int(state["frames"]), state["algo"], []
    except FileNotFoundError:
        raise UserError(
            f"'{run_dir}' has no {BEST} (a run keeps the agent of its best evaluation there "
            "from its first evaluation on; runs made before etgl kept one have none): use "
            "--checkpoint last."
        ) from None
    except Exception as err:  # a damaged file: torch raises many kinds
        raise UserError(f"'{path}' cannot be read ({type(err).__name__}: {err}).") from None


def make_config(**flags: Any) -> RunConfig:
    """A run config from the ``etgl train`` flags by name (``env``, ``explore``, ``buffer``,
    ``returns``, ``algo``, ``preset``, ``frames``, ``seed``, ``sets=[...]``,
    ``config_file=...``)."""
    from etgl_cli.config import build_config

    return build_config(**flags)


def train(config: RunConfig, run_dir: str | Path) -> Any:
    """Train one agent into ``run_dir`` (a new folder); returns its ``TrialResult``."""
    from etgl_cli.trial import run_trial

    return run_trial(config, Path(run_dir))
