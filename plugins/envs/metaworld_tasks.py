"""Meta-World v3 tasks as goal-conditioned etgl environments: ``--env metaworld:TASK``.

``MetaWorldTask`` makes ``metaworld.ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[TASK + "-goal-observable"]``
and turns its flat 39-number observation into a goal dict: ``observation`` is the first 36
numbers (hand, gripper, objects, and the previous frame of those), ``desired_goal`` the task's
target (the last 3), ``achieved_goal`` the point the task's success is judged on (the first
object, or the hand for the reach tasks). Which point, which axes and which threshold each task
uses is its ``SuccessRule`` (``metaworld_rules.py``, read from each task's ``evaluate_state``);
``compute_reward`` and ``compute_terminated`` apply it to relabelled goals, broadcast over
leading dimensions. The env's own transitions report the task's own ``success`` flag, and the
rule is checked against the task's ``evaluate_state`` when the env is made.

Tasks: ``goals = "fixed"`` keeps one placement of objects and target, the one Meta-World's
constructor draws from ``task_seed`` (the authors' code: one placement per run, from the run's
seed), shared by the training and the evaluation env; ``"per-episode"`` draws a new one at
every reset from the env's seeded generator.

Model access (``metaworld_model.py``): ``simulate`` is the task's own step without its reward,
on a scratch ``MjData``. States are ``[mjSTATE_INTEGRATION | previous frame (18) | steps taken |
placement]`` so a checkpoint restores a running episode exactly.

Meta-World 3.1.1 pins ``mujoco==3.3.0``: it installs into its own environment
(``make setup-metaworld``; docs/environments.md).
"""

from __future__ import annotations

import contextlib
from typing import Any, ClassVar, Literal

import gymnasium
import numpy as np
from gymnasium import spaces
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.errors import UserError, did_you_mean
from etgl_cli.protocols import CoverageSpec
from etgl_plugins.envs.common import env_config, wrapped_rgb_frame
from etgl_plugins.envs.metaworld_model import FRAME, MetaWorldModel
from etgl_plugins.envs.metaworld_rules import SUCCESS_RULES, UNSUPPORTED, SuccessRule

OBS_DIM = 36
"""Hand (3), gripper (1), objects (14), and the same 18 numbers of the previous frame."""
TASK_LIMIT = 500
"""Meta-World's ``max_path_length``: its ``step`` refuses to go past it."""
HAND_BOXES: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "button-press-topdown-v3": ((-0.4, 0.2, -0.2), (0.4, 1.0, 0.5)),
    "soccer-v3": ((-0.3, 0.3, 0.0), (0.3, 1.0, 0.5)),
    "window-open-v3": ((-0.1, 0.3, -0.1), (0.5, 1.0, 0.5)),
}
"""The authors' ``obs_range`` (``our_method/agent.py``, for the v2 tasks): the box of the hand
(low, high) in which their tree keeps its nodes (``explorer.node_box``)."""
COVERAGE_GRID = ((-0.5, 0.5), (0.0, 1.0), (-0.5, 0.5))
COVERAGE_CELL = 0.02
"""The authors' density grid, ``MetaGraph.Model((-0.5, 0.5), (0, 1), (-0.5, 0.5), 0.02)``
(``our_method/main.py``): coverage counts the hand on it."""
INSTALL_HINT = (
    "Meta-World pins mujoco 3.3.0, so it lives in its own environment: make setup-metaworld "
    "(then run .venv-metaworld/bin/etgl); docs/environments.md says more."
)


class MetaWorldConfig(ConfigModel):
    """Settings of a Meta-World task (the task comes from the name: ``metaworld:TASK``)."""

    max_episode_steps: int = Field(
        TASK_LIMIT,
        ge=1,
        le=TASK_LIMIT,
        description="Time limit (Meta-World's own is 500 steps; the authors' code used 100).",
    )
    goals: Literal["fixed", "per-episode"] = Field(
        "fixed",
        description="fixed: one placement of objects and target for the whole run, drawn from "
        "task_seed (as the authors' code and Meta-World's benchmarks do); per-episode: a new "
        "placement at every reset.",
    )
    task_seed: int = Field(
        0, ge=0, description="Meta-World's seed for the fixed placement (its constructor's)."
    )
    success_reward: float = Field(
        10.0, description="Reward of a step that succeeds (the authors' FetchWrapper: 10)."
    )
    step_reward: float = Field(
        -0.001, description="Reward of every other step (the authors' FetchWrapper: -0.001)."
    )
    end_at_success: bool = Field(
        True,
        description="An episode ends at its first success (the thesis's loop, the authors' "
        "ETGL code). false: it runs on to the time limit, success_reward on every step at "
        "success, as the authors' Stable-Baselines3 baselines ran (their RewardWrapper keeps "
        "Meta-World's terminated, always False); evaluation episodes still end at the first "
        "success (their evaluation callback).",
    )


def task_names() -> list[str]:
    """The installed Meta-World's v3 tasks (``button-press-v3``, ...), sorted."""
    catalogue = _catalogue()
    return sorted(key.removesuffix("-goal-observable") for key in catalogue)


def _catalogue() -> dict[str, Any]:
    try:
        import metaworld
    except ImportError:
        raise UserError(f"Meta-World is not installed here. {INSTALL_HINT}") from None
    return dict(metaworld.ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE)


class MetaWorldTask(gymnasium.Env):
    """A Meta-World v3 task as a goal-conditioned env (metaworld:TASK); see the module doc.

    ``MetaWorldTask(config, env_id="button-press-v3")``. Instances whose ``simulate`` was
    shown to replay the task exactly are ``MetaWorldTaskWithModel``.
    """

    Config: ClassVar[type[MetaWorldConfig]] = MetaWorldConfig
    source: ClassVar[str] = "metaworld.ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE; etgl goal adapter"
    reversible: ClassVar[bool] = False
    family: ClassVar[str] = (
        "Meta-World v3 manipulation tasks, metaworld:TASK (their own venv: make setup-metaworld)"
    )
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(
        self,
        config: MetaWorldConfig | dict[str, Any] | None = None,
        env_id: str = "",
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        config = env_config(self.Config, config, overrides)
        self.config = config
        self.env_id = env_id
        self.render_mode = render_mode
        self.rule = _rule(env_id)
        self._env = _make(env_id, config, render_mode)
        self.max_episode_steps = int(config.max_episode_steps)
        self.goal_dim = 3
        self.source = (
            f"Meta-World {env_id} ({type(self._env).__mro__[1].__name__}); etgl goal adapter, "
            f"success {self.rule.text} ({self.rule.source})"
        )
        self._elapsed = 0
        self._needs_reset = True
        self._started = False  # get_state works from the first reset on, episode ended or not
        inf = np.full(OBS_DIM, np.inf)
        goal_space = self._env.goal_space
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-inf, inf, dtype=np.float64),
                "achieved_goal": spaces.Box(-np.inf, np.inf, (3,), dtype=np.float64),
                "desired_goal": spaces.Box(
                    np.asarray(goal_space.low, np.float64),
                    np.asarray(goal_space.high, np.float64),
                    dtype=np.float64,
                ),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)
        try:
            self._check_rule()
            self.model_access_note = MetaWorldModel.establish(self)
        except BaseException:
            self._env.close()
            raise
        if isinstance(getattr(self, "_model", None), MetaWorldModel):
            self.__class__ = MetaWorldTaskWithModel

    # ----------------------------------------------------------------- gymnasium API

    @property
    def np_random(self) -> np.random.Generator:
        """The task's generator (per-episode placements draw from it; checkpoints save it)."""
        return self._env.np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._env.np_random = value

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if seed is not None:
            self._env.seed(int(seed))  # Meta-World's own seeding; its reset ignores seed=
        flat, _ = self._env.reset()
        self._elapsed = 0
        self._needs_reset = False
        self._started = True
        return self._goal_obs(flat), {"is_success": False}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("Call reset() before step().")
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(4), -1.0, 1.0)
        flat, _, _, inner_truncated, info = self._env.step(action)
        self._elapsed += 1
        success = bool(info["success"])
        ends = success and self.config.end_at_success
        truncated = not ends and (inner_truncated or self._elapsed >= self.max_episode_steps)
        self._needs_reset = ends or truncated  # (Meta-World's step raises past 500 steps)
        reward = self.config.success_reward if success else self.config.step_reward
        info = dict(info)
        info["is_success"] = success
        return self._goal_obs(flat), float(reward), ends, truncated, info

    def _goal_obs(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        flat = np.asarray(flat, dtype=np.float64)
        return {
            "observation": flat[:OBS_DIM].copy(),
            "achieved_goal": self._achieved(flat),
            "desired_goal": flat[OBS_DIM:].copy(),
        }

    def _achieved(self, flat: np.ndarray) -> np.ndarray:
        tcp = self._env.tcp_center if self.rule.point == "tcp" else None
        return self.rule.achieved(flat, tcp)

    # Coverage of the hand on the authors' density grid (general/MetaGraph.py); they measure
    # no coverage on Meta-World, so K is etgl's: a 0.02 m cube counts once the hand was in it.
    coverage_threshold: ClassVar[int] = 1
    coverage_threshold_source: ClassVar[str] = (
        "etgl: a cell counts once visited (the authors measure no Meta-World coverage)"
    )

    def coverage_spec(self) -> CoverageSpec:
        """The hand (the observation's first 3 numbers) on the authors' grid of 0.02 m cubes
        over x [-0.5, 0.5], y [0, 1], z [-0.5, 0.5]; free are the cubes that meet the box the
        task clips the hand's target to (its ``mocap_low``..``mocap_high``)."""
        (x0, x1), (y0, y1), (z0, z1) = COVERAGE_GRID
        low = np.array([x0, y0, z0])
        counts = np.rint((np.array([x1, y1, z1]) - low) / COVERAGE_CELL).astype(int)
        edges = [low[axis] + COVERAGE_CELL * np.arange(counts[axis] + 1) for axis in range(3)]
        box_low = np.asarray(self._env.mocap_low, dtype=np.float64)
        box_high = np.asarray(self._env.mocap_high, dtype=np.float64)
        eps = 1e-9  # a cube that only touches the box's face does not meet it
        meets = [
            (edge[1:] > box_low[axis] + eps) & (edge[:-1] < box_high[axis] - eps)
            for axis, edge in enumerate(edges)
        ]
        free = meets[0][:, None, None] & meets[1][None, :, None] & meets[2][None, None, :]
        return CoverageSpec(
            bounds=(x0, x1, y0, y1, z0, z1), cell=COVERAGE_CELL, free=free, point="observation"
        )

    def render(self) -> Any:
        return self._env.render()

    def render_rgb(self, width: int = 480, height: int = 480) -> Any:
        """Meta-World's own ``rgb_array`` frame (made with ``render_mode="rgb_array"``)."""
        return wrapped_rgb_frame(self.env_id, self.render_mode, self._env)

    def close(self) -> None:
        self._env.close()

    # ----------------------------------------------------------------- goals

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """The task's success rule on (achieved, desired) pairs, broadcast (bool); all False
        where episodes run past success (``end_at_success = false``)."""
        success = np.asarray(self.rule.success(achieved_goal, desired_goal), dtype=bool)
        return success if self.config.end_at_success else np.zeros_like(success)

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """``success_reward`` where the rule holds, else ``step_reward`` (float64)."""
        success = self.rule.success(achieved_goal, desired_goal)
        return np.where(success, self.config.success_reward, self.config.step_reward)

    @property
    def episodes_end_at_success(self) -> bool:
        """Whether a success ends the episode (``end_at_success``); a tree's goal stop needs it."""
        return bool(self.config.end_at_success)

    # Meta-World's success rate counts an episode that succeeded at any step, and the
    # authors' evaluation stops an episode at its first success: past end_at_success, an
    # episode is a success from its first successful step, in training and evaluation alike.
    success_at_any_step: ClassVar[bool] = True

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        shape = np.broadcast_shapes(np.shape(achieved_goal), np.shape(desired_goal))[:-1]
        return np.zeros(shape, dtype=bool)

    def _check_rule(self) -> None:
        """The rule must give the task's own verdict: its ``evaluate_state`` on observations
        whose achieved point sits at distances around the threshold from the target."""
        if not self.rule.reads_obs:  # its evaluate_state reads the point from MuJoCo's data
            return
        inner = self._env
        flat, _ = inner.reset()
        target = flat[OBS_DIM:].copy()
        for achieved in self.rule.probe_points(target):
            obs = self.rule.with_achieved(flat, achieved)
            _, info = inner.evaluate_state(obs, np.zeros(4, dtype=np.float32))
            expected = bool(info["success"])
            if bool(self.rule.success(achieved, target)) != expected:
                raise UserError(
                    f"Meta-World task '{self.env_id}': its success rule ({self.rule.text}) "
                    f"disagrees with the task's own evaluate_state at achieved point "
                    f"{np.round(achieved, 4).tolist()}, target {np.round(target, 4).tolist()}. "
                    "The installed Meta-World may judge success differently from 3.1.1; use "
                    "the version the lock names (make setup-metaworld)."
                )


class MetaWorldTaskWithModel(MetaWorldTask):
    """A Meta-World task whose ``simulate`` replays its step exactly (a perfect model)."""

    _model: MetaWorldModel

    def get_state(self) -> np.ndarray:
        """``[MuJoCo integration state | previous frame | steps | placement]`` (float64)."""
        if not self._started:
            raise gymnasium.error.ResetNeeded("Call reset() before get_state().")
        return self._model.get()

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from ``get_state`` (a checkpoint's running episode)."""
        self._model.set(state)
        self._elapsed = int(state[self._model.size + FRAME])
        self._needs_reset = False
        self._started = True

    def simulate(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Step states [N, S] by actions [N, 4]; returns (next states, achieved goals [N, 3]).
        MuJoCo is deterministic, so ``rng`` is not drawn from."""
        return self._model.simulate(states, actions)

    density_point_dim: ClassVar[int] = 3

    @property
    def density_point_box(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """The hand's box for epsilon_t-greedy's nodes (the authors' three tasks), or None."""
        return HAND_BOXES.get(self.env_id)

    def density_points(self, states: np.ndarray) -> np.ndarray:
        """The hand's position in each state [N, S] -> [N, 3]: what the authors' code counts
        for epsilon_t-greedy's density on Meta-World (``--set explorer.density_on=model``)."""
        rows = np.asarray(states, dtype=np.float64).reshape(-1, self._model.width)
        return rows[:, self._model.size : self._model.size + 3].copy()

    def observation_points(self, observations: np.ndarray) -> np.ndarray:
        """The hand's position in each observation [N, 39] -> [N, 3] (its first three
        numbers): what B_M groups on and phi counts with ``--set explorer.group_on=point``."""
        rows = np.asarray(observations, dtype=np.float64)
        return rows.reshape(-1, rows.shape[-1])[:, :3].copy()


# --------------------------------------------------------------------------- making the env


def _rule(env_id: str) -> SuccessRule:
    if not env_id:
        raise UserError(
            "A Meta-World env needs its task: name it metaworld:TASK, TASK one of "
            f"{', '.join(sorted(SUCCESS_RULES))}."
        )
    rule = SUCCESS_RULES.get(env_id)
    if env_id in UNSUPPORTED:
        raise UserError(
            f"Meta-World's {env_id} is not offered as a goal env: its {UNSUPPORTED[env_id]}, "
            "so relabelled goals could not be judged. Pick a task whose success is a distance "
            f"to its target: {', '.join(sorted(SUCCESS_RULES))}."
        )
    if rule is None:
        raise UserError(
            f"Meta-World has no v3 task '{env_id}' that etgl knows the success rule of."
            f"{did_you_mean(env_id, SUCCESS_RULES)} Tasks: {', '.join(sorted(SUCCESS_RULES))}."
        )
    return rule


def _make(env_id: str, config: MetaWorldConfig, render_mode: str | None) -> Any:
    catalogue = _catalogue()
    key = f"{env_id}-goal-observable"
    if key not in catalogue:
        raise UserError(
            f"The installed Meta-World has no task '{env_id}' ({key}); etgl's rules are for "
            f"Meta-World 3.1.1. {INSTALL_HINT}"
        )
    with _global_numpy_stream_kept():
        env = catalogue[key](seed=config.task_seed, render_mode=render_mode)
    if config.goals == "per-episode":  # draw each reset's placement from the seeded generator
        env._freeze_rand_vec = False
        env.seeded_rand_vec = True
    return env


@contextlib.contextmanager
def _global_numpy_stream_kept() -> Any:
    """Meta-World's constructor seeds numpy's global generator to draw the placement and puts
    it back; this keeps that promise even if the constructor fails half way."""
    saved = np.random.get_state()
    try:
        yield
    finally:
        np.random.set_state(saved)
