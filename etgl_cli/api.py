"""The Python API: a trained agent from a run folder, and training from a config.

    import etgl_cli as etgl

    agent = etgl.load("runs/umaze-etgl-model-s0-20261216-120000")
    env = agent.make_env()
    obs, _ = env.reset(seed=0)
    action = agent.act(obs)            # the greedy action for a dict observation
    actions = agent.act(batch)         # or for a batch: dict of [B, ...] arrays

    config = etgl.make_config(env="umaze", frames=50_000, eval_every=5_000)
    result = etgl.train(config, "runs/mine")  # warm-up 20k, then updates

Loading never takes a run's lock and writes nothing: a run still training can be loaded (its
newest checkpoint that verifies). The run's config.toml must be the config its checkpoint was
made with (the check ``etgl train --resume`` makes): an agent is never rebuilt from an edited
config. Mistakes raise ``UserError`` subclasses with the CLI's one-paragraph messages:
``ArgumentError`` (a ``TypeError``) for an argument the API does not take, ``ObservationError``
(a ``ValueError``) for an observation ``act`` cannot act on.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from etgl_cli.config import RunConfig
from etgl_cli.errors import ArgumentError, ObservationError, UserError, did_you_mean
from etgl_cli.wording import etgl_program, plural

OBS_KEYS = ("observation", "desired_goal")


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
    observation_dim: int | None = None  # the env's observation and goal sizes (``act`` checks)
    goal_dim: int | None = None
    passed_over: list[str] = field(default_factory=list)  # newer checkpoints that failed (why)

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        """The greedy action for one observation dict, or [B, act] for a dict of batches;
        ``ObservationError`` for anything else."""
        observation, goal = self._inputs(obs)
        if observation.ndim == 1:
            return np.asarray(self.policy({"observation": observation, "desired_goal": goal}))
        return np.stack(
            [
                np.asarray(self.policy({"observation": o, "desired_goal": g}), dtype=np.float32)
                for o, g in zip(observation, goal, strict=True)
            ]
        )

    def expected(self) -> str:
        """What ``act`` takes, in words."""
        o = self.observation_dim if self.observation_dim is not None else "o"
        g = self.goal_dim if self.goal_dim is not None else "g"
        return (
            f"a dict of 'observation' [{o}] and 'desired_goal' [{g}] arrays (one observation, "
            f"as the env returns it), or of [B, {o}] and [B, {g}] (a batch of B >= 1)"
        )

    def _inputs(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        """The observation and goal as float32 arrays, checked against the agent's env."""
        if not isinstance(obs, Mapping):
            raise ObservationError(
                f"agent.act takes {self.expected()}; it was given {type(obs).__name__}."
            )
        missing = [key for key in OBS_KEYS if key not in obs]
        if missing:
            raise ObservationError(
                f"agent.act's observation has no {' and no '.join(map(repr, missing))} (its "
                f"keys: {', '.join(map(repr, list(obs)[:6])) or 'none'}); it takes "
                f"{self.expected()}."
            )
        arrays = []
        for key in OBS_KEYS:
            try:
                arrays.append(np.asarray(obs[key], dtype=np.float32))
            except (TypeError, ValueError) as err:
                raise ObservationError(
                    f"agent.act: obs[{key!r}] is not an array of numbers ({err}); it takes "
                    f"{self.expected()}."
                ) from None
        observation, goal = arrays
        if not self._fits(observation, goal):
            raise ObservationError(
                f"agent.act was given obs['observation'] of shape {list(observation.shape)} "
                f"and obs['desired_goal'] of shape {list(goal.shape)}; it takes "
                f"{self.expected()}."
            )
        for key, array in zip(OBS_KEYS, arrays, strict=True):
            if not np.isfinite(array).all():
                raise ObservationError(
                    f"agent.act: obs[{key!r}] holds NaN or inf, for which the networks give no "
                    "meaningful action; give finite values."
                )
        return observation, goal

    def _fits(self, observation: np.ndarray, goal: np.ndarray) -> bool:
        if observation.ndim not in (1, 2) or goal.ndim != observation.ndim:
            return False
        if observation.ndim == 2 and not (observation.shape[0] == goal.shape[0] >= 1):
            return False
        return all(
            want is None or array.shape[-1] == want
            for array, want in ((observation, self.observation_dim), (goal, self.goal_dim))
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
    return load_agent(_path_argument(run_dir, "run_dir"), actor, checkpoint, "load")


def load_agent(run_dir: Path, actor: str | None, checkpoint: str, purpose: str) -> Agent:
    """``load`` for ``purpose`` (``load``, ``evaluate``, ``export``: the verb its messages
    use)."""
    from etgl_cli.build import build_components
    from etgl_cli.runfolder.run_config import check_unchanged

    config = run_folder_config(run_dir, purpose)
    actor = actor or config.schedule.eval_actor
    if actor not in ("online", "target"):
        raise UserError(f"actor '{actor}' is not an actor; use online or target.")
    if checkpoint not in ("last", "best"):
        raise UserError(f"checkpoint '{checkpoint}' is not one; use last or best.")
    name, frames, state, passed_over = _agent_state(run_dir, checkpoint, purpose)
    check_unchanged(run_dir, config, state.get("config"), purpose=purpose, checkpoint=name)
    comps = build_components(config)
    try:
        comps.algo.load_state_dict(state["algo"])
    except (RuntimeError, KeyError, ValueError) as err:  # torch's size mismatch, a lost key
        raise UserError(
            f"The networks in '{run_dir / name}' do not fit the run's config.toml "
            f"({str(err).strip().splitlines()[-1][:200]}): config.toml was edited after that "
            "checkpoint was written. Undo the edit, or train a new run with the new settings."
        ) from None
    algo = comps.algo
    if actor == "target" and not hasattr(algo, "target_policy"):
        raise UserError(
            f"The run's algorithm ({config.algo['name']}) has no target actor; use the online one."
        )
    policy = algo.target_policy() if actor == "target" else algo.policy()
    module = algo.actor_target if actor == "target" else algo.actor
    dims = (comps.ctx.obs_dim, comps.ctx.goal_dim)
    return Agent(config, policy, actor, name, frames, run_dir, module, *dims, passed_over)


def run_folder_config(run_dir: Path, purpose: str) -> RunConfig:
    """A run folder's config; a sweep folder is refused, naming its runs (one at a time)."""
    from etgl_cli.experiments.sweep import PLAN_FILE
    from etgl_cli.experiments.sweep_trials import TRIALS_DIR
    from etgl_cli.runfolder.files import holds_run
    from etgl_cli.runfolder.run_config import load_run_config

    if not (run_dir / PLAN_FILE).is_file():
        return load_run_config(run_dir)
    trials = run_dir / TRIALS_DIR
    runs = sorted(p for p in trials.iterdir() if holds_run(p)) if trials.is_dir() else []
    if not runs:
        raise UserError(
            f"'{run_dir}' is a sweep folder ({PLAN_FILE}), not a run, and none of its trials "
            "has a run folder yet."
        )
    names = ", ".join(p.name for p in runs[:4]) + (", ..." if len(runs) > 4 else "")
    example = (
        f"etgl_cli.load('{runs[0]}')"
        if purpose == "load"
        else f"{etgl_program()} {purpose} {runs[0]}"
    )
    raise UserError(
        f"'{run_dir}' is a sweep folder ({PLAN_FILE}), not a run: give the folder of one of "
        f"its {plural(len(runs), 'run')}, in '{trials}' ({names}), such as: {example}"
    )


def _agent_state(
    run_dir: Path, checkpoint: str, purpose: str
) -> tuple[str, int, dict[str, Any], list[str]]:
    """(file, frames, state, passed over) of the checkpoint asked for; ``state`` has the
    algorithm's ``algo`` and, where the checkpoint recorded it, the ``config`` it was made
    with; ``passed over``: what was wrong with the newer checkpoints it passed over."""
    import torch

    from etgl_cli.runfolder.checkpoints import BEST, load_checkpoint

    if checkpoint == "last":
        loaded = load_checkpoint(run_dir, purpose=purpose)
        frames = int(loaded.state["loop"]["frames"])
        return loaded.name, frames, loaded.state, loaded.passed_over
    path = run_dir / BEST
    try:
        state = torch.load(path, weights_only=False)
        return BEST, int(state["frames"]), state, []
    except FileNotFoundError:
        raise UserError(
            f"'{run_dir}' has no {BEST} (a run keeps the agent of its best evaluation there "
            "from its first evaluation on; runs made before etgl kept one have none): use "
            "--checkpoint last."
        ) from None
    except Exception as err:  # a damaged file: torch raises many kinds
        raise UserError(f"'{path}' cannot be read ({type(err).__name__}: {err}).") from None


def _path_argument(value: Any, name: str) -> Path:
    if isinstance(value, str | Path):
        return Path(value)
    raise ArgumentError(
        f"{name} takes a path (a str or a pathlib.Path), not {type(value).__name__}."
    )


def make_config(**flags: Any) -> RunConfig:
    """A run config from the ``etgl train`` flags by name (``env``, ``explore``, ``buffer``,
    ``returns``, ``algo``, ``preset``, ``frames``, ``seed``, ``sets=[...]``,
    ``config_file=...``)."""
    from etgl_cli.config import build_config

    known = list(inspect.signature(build_config).parameters)
    for name in flags:
        if name not in known:
            raise ArgumentError(
                f"make_config() takes no argument '{name}'.{did_you_mean(name, known)} It "
                f"takes: {', '.join(known)}."
            )
    if flags.get("config_file") is not None:
        flags["config_file"] = _path_argument(flags["config_file"], "config_file")
    flags["sets"] = _sets_argument(flags.get("sets"))
    return build_config(**flags)


def _sets_argument(sets: Any) -> list[str] | None:
    """``sets`` as a list of settings (a str is one setting, not its characters)."""
    if sets is None or isinstance(sets, str):
        return None if sets is None else [sets]
    if isinstance(sets, list | tuple) and all(isinstance(s, str) for s in sets):
        return list(sets)
    kinds = sorted({type(s).__name__ for s in sets}) if isinstance(sets, list | tuple) else []
    given = type(sets).__name__ + (f" of {', '.join(kinds)}" if kinds else "")
    raise ArgumentError(
        "sets takes a list of 'dotted.key=value' strings, such as "
        f"sets=['schedule.warmup=200'] (it was given: {given})."
    )


def train(config: RunConfig, run_dir: str | Path) -> Any:
    """Train one agent into ``run_dir`` (a new folder); returns its ``TrialResult``."""
    from etgl_cli.trial_open import run_trial

    if not isinstance(config, RunConfig):
        raise ArgumentError(
            f"train() takes a RunConfig (from make_config) as config, not {type(config).__name__}."
        )
    return run_trial(config, _path_argument(run_dir, "run_dir"))
