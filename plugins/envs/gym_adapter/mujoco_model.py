"""Model access for a MuJoCo env (a ``MujocoEnv``, or the physics env a maze holds): its
``mjSTATE_INTEGRATION`` states and ``simulate`` on a scratch ``MjData``, offered only where a
replay of real steps agrees exactly."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np

from etgl_cli.errors import UserError
from etgl_plugins.envs.common import checked_actions

if TYPE_CHECKING:
    from etgl_plugins.envs.gym_adapter.env import GymGoalEnv

PROBE_STEPS = 8
"""Random actions replayed at construction to confirm that ``simulate`` is exact."""
POINT_VELOCITY_LIMIT = 5.0
"""Gymnasium-Robotics ``PointEnv._clip_velocity`` clips qvel to this before each step."""


def find_mujoco(base: Any) -> tuple[Any, Any, Any] | None:
    """``(physics_env, model, data)``: MuJoCo model/data on ``base`` or an env it holds.

    The physics env is the one whose ``step`` advances ``data`` (it has ``frame_skip``):
    ``base`` itself for a plain ``MujocoEnv``, ``point_env``/``ant_env`` for the mazes.
    """
    try:
        import mujoco
    except ImportError:
        return None
    candidates = [base]
    for value in list(vars(base).values()):
        if isinstance(value, gymnasium.Env) and value is not base:
            candidates.append(value.unwrapped)
    for env in candidates:
        model = getattr(env, "model", None)
        data = getattr(env, "data", None)
        if not (isinstance(model, mujoco.MjModel) and isinstance(data, mujoco.MjData)):
            continue
        for physics in (*candidates[1:], env):
            if getattr(physics, "data", None) is data and isinstance(
                getattr(physics, "frame_skip", None), int
            ):
                return physics, model, data
    return None


class MujocoModel:
    """The perfect model of a MuJoCo env: integration states, a scratch MjData, the recipe."""

    def __init__(self, physics: Any, model: Any, data: Any, goal_idx: list[int], act: Any):
        import mujoco

        self.mujoco = mujoco
        self.model = model
        self.data = data
        self.scratch = mujoco.MjData(model)
        self.frame_skip = int(physics.frame_skip)
        self.clip_velocity = callable(getattr(physics, "_clip_velocity", None)) and type(
            physics
        ).__module__.startswith("gymnasium_robotics.envs.maze")
        self.goal_idx = np.asarray(goal_idx, dtype=np.intp)
        self.kind = mujoco.mjtState.mjSTATE_INTEGRATION
        self.size = int(mujoco.mj_stateSize(model, self.kind))
        self.low = np.asarray(act.low, dtype=np.float64)
        self.high = np.asarray(act.high, dtype=np.float64)

    @staticmethod
    def establish(
        env: GymGoalEnv, found: tuple[Any, Any, Any], obs: dict[str, Any], goal_idx: Any
    ) -> str:
        """Set ``env._model`` if ``simulate`` replays the real env exactly; say what was found."""
        physics, model, data = found
        achieved = np.asarray(obs["achieved_goal"]).reshape(-1)
        g = achieved.shape[0]
        name = f"gym:{env.env_id}"
        if goal_idx is not None:
            if len(goal_idx) != g or not all(0 <= i < model.nq for i in goal_idx):
                raise UserError(
                    f"Environment '{name}': goal_from_qpos {list(goal_idx)} must hold {g} "
                    f"indices in 0..{model.nq - 1} (qpos has {model.nq} entries)."
                )
            if not _goal_matches(achieved, data.qpos, goal_idx):
                raise UserError(
                    f"Environment '{name}': after a reset the achieved goal {achieved.tolist()} "
                    f"is not qpos{list(goal_idx)} = {data.qpos[list(goal_idx)].tolist()}. Give "
                    "the right goal_from_qpos indices, or leave it unset."
                )
        elif g <= model.nq and _goal_matches(achieved, data.qpos, list(range(g))):
            goal_idx = list(range(g))
        else:
            return (
                f"none: the achieved goal is not qpos[:{g}] (set env.goal_from_qpos to its "
                "qpos indices)"
            )
        sim = MujocoModel(physics, model, data, list(goal_idx), env.action_space)
        problem = sim.replay_check(env._env, np.random.default_rng(0))
        if problem:
            return f"none: {problem}"
        env._model = sim
        return (
            f"MuJoCo mjSTATE_INTEGRATION ({sim.size} numbers), frame_skip {sim.frame_skip}, "
            f"achieved goal = qpos{list(goal_idx)}"
        )

    def replay_check(self, env: gymnasium.Env, rng: np.random.Generator) -> str:
        """Step the real env by random actions and ``simulate`` alongside; '' when exact."""
        state = self.get(self.data)
        low = np.where(np.isfinite(self.low), self.low, -1.0)
        high = np.where(np.isfinite(self.high), self.high, 1.0)
        for step in range(PROBE_STEPS):
            action = rng.uniform(low, high).astype(env.action_space.dtype)
            nxt, goal = self.simulate(state[None], action[None])
            obs, _, terminated, truncated, _ = env.step(action)
            real = self.get(self.data)
            if not np.array_equal(nxt[0], real):
                return (
                    f"simulate() differs from the env's step at probe step {step + 1} (its step "
                    "does more than MujocoEnv.do_simulation)"
                )
            if not _goal_matches(obs["achieved_goal"], goal[0], list(range(goal.shape[1]))):
                return f"the achieved goal is not qpos{self.goal_idx.tolist()} after a step"
            if terminated or truncated:
                break
            state = real
        return ""

    def restore(self, state: Any) -> None:
        self.set(self.data, state)
        self.mujoco.mj_forward(self.model, self.data)

    def get(self, data: Any) -> np.ndarray:
        state = np.empty(self.size, dtype=np.float64)
        self.mujoco.mj_getState(self.model, data, state, self.kind)
        return state

    def set(self, data: Any, state: Any) -> None:
        state = np.ascontiguousarray(state, dtype=np.float64).reshape(-1)
        if state.shape[0] != self.size:
            raise ValueError(f"a state has {self.size} numbers, got {state.shape[0]}")
        if not np.all(np.isfinite(state)):
            raise ValueError("state has non-finite entries")
        self.mujoco.mj_setState(self.model, data, state, self.kind)

    def simulate(self, states: Any, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        mj, model, data = self.mujoco, self.model, self.scratch
        states = np.ascontiguousarray(states, dtype=np.float64).reshape(-1, self.size)
        acts = checked_actions(actions, states.shape[0], self.low.shape[0], self.low, self.high)
        out = np.empty_like(states)
        goals = np.empty((states.shape[0], self.goal_idx.shape[0]), dtype=np.float64)
        for i in range(states.shape[0]):
            mj.mj_setState(model, data, states[i], self.kind)
            if self.clip_velocity:  # PointEnv.step: _clip_velocity() -> set_state -> mj_forward
                np.clip(data.qvel, -POINT_VELOCITY_LIMIT, POINT_VELOCITY_LIMIT, out=data.qvel)
                mj.mj_forward(model, data)
            data.ctrl[:] = acts[i]
            mj.mj_step(model, data, nstep=self.frame_skip)
            mj.mj_rnePostConstraint(model, data)  # as MujocoEnv does (derived forces only)
            mj.mj_getState(model, data, out[i], self.kind)
            goals[i] = data.qpos[self.goal_idx]
        return out, goals


def _goal_matches(achieved: Any, qpos: Any, idx: list[int]) -> bool:
    achieved = np.asarray(achieved).reshape(-1)
    values = np.asarray(qpos)[idx].astype(achieved.dtype)
    return achieved.shape == values.shape and bool(np.array_equal(achieved, values))
