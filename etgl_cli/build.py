"""Build a trial's components from its run config through the registry."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from etgl_cli import registry
from etgl_cli.config import SECTIONS, RunConfig
from etgl_cli.errors import UserError
from etgl_cli.protocols import RewardBonus, env_capabilities
from etgl_cli.returns import GoalFunctions
from etgl_cli.seeding import component_rng, component_seed


@dataclass
class BuildContext:
    """What a component may know when it is built: shapes, run-level settings, capabilities.

    Explorers get the env's model through ``model`` (its ``simulate`` never touches the running
    episode) only when the env offers it; they never get the env to step.
    """

    env_name: str
    seed: int
    gamma: float
    obs_dim: int
    goal_dim: int
    act_dim: int
    action_low: np.ndarray
    action_high: np.ndarray
    horizon: int
    total_frames: int
    capabilities: frozenset[str]
    goal_fns: GoalFunctions | None
    model: Any = None
    reversible: Any = None  # env.unwrapped when reversible (real-time trees walk it back)
    coverage: Any = None
    algorithm: Any = None  # built first; RS-DRB reads how much the policy still changes
    batch_size: int = 1  # schedule.batch_size: every buffer storage must hold a batch
    # An explorer that shapes rewards (protocols.RewardBonus: a count-based bonus): the return
    # estimators add it inside their windows. Set when the explorer is built.
    reward_bonus: Callable[[np.ndarray], np.ndarray] | None = None

    def rng(self, name: str) -> np.random.Generator:
        """The generator of the component ``name`` (stable across ablations)."""
        return component_rng(self.seed, name)

    def seed_for(self, name: str) -> int:
        return component_seed(self.seed, name)

    def build(self, kind: str, spec: dict[str, Any]) -> Any:
        """Build a nested strategy (e.g. a density estimator) from ``{name, options}``."""
        data = dict(spec)
        entry = registry.get(kind, data.pop("name"))
        registry.check_capabilities(entry, self.env_name, self.capabilities)
        return entry.obj(entry.config_model.model_validate(data), self)


def make_env(config: RunConfig, render_mode: str | None = None) -> gymnasium.Env:
    """A fresh environment instance from the config (training and evaluation each get one;
    ``render_mode`` for videos)."""
    data = dict(config.env)
    name = data.pop("name")
    entry = registry.get("envs", name)
    options = entry.config_model.model_validate(data)
    extra = {} if render_mode is None else {"render_mode": render_mode}
    member = registry.env_family(name)
    if member is not None:
        return entry.obj(options, env_id=member[1], **extra)
    return entry.obj(options, **extra)


def env_horizon(env: gymnasium.Env) -> int:
    base = env.unwrapped
    for attr in ("max_episode_steps", "max_steps"):
        value = getattr(base, attr, None)
        if isinstance(value, int):
            return value
    config = getattr(base, "config", None)
    if config is not None and isinstance(getattr(config, "max_steps", None), int):
        return config.max_steps
    spec = getattr(env, "spec", None)
    if spec is not None and spec.max_episode_steps:
        return int(spec.max_episode_steps)
    raise UserError(
        f"Environment '{type(base).__name__}' has no time limit; etgl needs a horizon "
        "(set max_episode_steps when registering it)."
    )


@dataclass
class Components:
    env: gymnasium.Env
    eval_env: gymnasium.Env
    ctx: BuildContext
    algo: Any
    explorer: Any
    buffer: Any
    returns: Any
    relabel: Any


def build_components(config: RunConfig) -> Components:
    """Every component of a trial, each with its own random stream; capability checks first."""
    env = make_env(config)
    eval_env = make_env(config)
    ctx = _build_context(config, env)
    built: dict[str, Any] = {}
    for section in ("algo", "explorer", "buffer", "returns", "relabel"):
        data = dict(getattr(config, section))
        entry = registry.get(SECTIONS[section], data.pop("name"))
        registry.check_capabilities(entry, ctx.env_name, ctx.capabilities)
        built[section] = entry.obj(entry.config_model.model_validate(data), ctx)
        if section == "algo":
            ctx.algorithm = built[section]
        if section == "explorer" and isinstance(built[section], RewardBonus):
            ctx.reward_bonus = built[section].reward_bonus
    if config.schedule.eval_actor == "target" and not hasattr(built["algo"], "target_policy"):
        raise UserError(
            "schedule.eval_actor = 'target' needs an algorithm with a target actor "
            f"(target_policy); {config.algo['name']} has none. Use schedule.eval_actor = 'online'."
        )
    return Components(
        env,
        eval_env,
        ctx,
        built["algo"],
        built["explorer"],
        built["buffer"],
        built["returns"],
        built["relabel"],
    )


def _build_context(config: RunConfig, env: gymnasium.Env) -> BuildContext:
    """What every strategy is built from: the env's spaces, capabilities and model handles."""
    base = env.unwrapped
    space = env.observation_space
    if not isinstance(space, gymnasium.spaces.Dict) or not {
        "observation",
        "achieved_goal",
        "desired_goal",
    } <= set(space.spaces):
        raise UserError(
            f"Environment '{config.env['name']}' does not give goal-conditioned dict "
            "observations (observation, achieved_goal, desired_goal); etgl needs them."
        )
    act = env.action_space
    if not isinstance(act, gymnasium.spaces.Box):
        raise UserError(
            f"Environment '{config.env['name']}' has a {type(act).__name__} action space; "
            "DDPG needs a continuous Box."
        )
    caps = env_capabilities(env)
    goal_fns = None
    if "goals" in caps:
        goal_fns = GoalFunctions(base.compute_reward, base.compute_terminated)
    return BuildContext(
        env_name=config.env["name"],
        seed=config.seed,
        gamma=config.gamma,
        obs_dim=int(space["observation"].shape[0]),
        goal_dim=int(space["desired_goal"].shape[0]),
        act_dim=int(act.shape[0]),
        action_low=act.low.astype(np.float32),
        action_high=act.high.astype(np.float32),
        horizon=env_horizon(env),
        total_frames=config.schedule.frames,
        batch_size=config.schedule.batch_size,
        capabilities=caps,
        goal_fns=goal_fns,
        model=base if "model" in caps else None,
        reversible=base if "reversible" in caps else None,
        coverage=base.coverage_spec() if "coverage" in caps else None,
    )
