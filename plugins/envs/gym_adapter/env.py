"""``GymGoalEnv``: the adapter itself (its checks of spaces, goal functions and time limit, and
``step``/``reset`` passed through) and the classes with model access it turns into; the
package docstring says what is adapted and how."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from etgl_cli.build import env_horizon
from etgl_cli.errors import UserError
from etgl_plugins.envs.common import env_config, wrapped_rgb_frame
from etgl_plugins.envs.gym_adapter.config import GymGoalEnvConfig
from etgl_plugins.envs.gym_adapter.goals import (
    Vectorised,
    how_called,
    known_vectorised,
    never_terminates,
    success_terminated,
)
from etgl_plugins.envs.gym_adapter.making import build_failure, make_inner
from etgl_plugins.envs.gym_adapter.mujoco_model import MujocoModel, find_mujoco
from etgl_plugins.envs.gym_adapter.robot_model import RobotModel, find_robot

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


def _goal_spaces(env: gymnasium.Env, name: str) -> spaces.Dict:
    """The env's goal-dict observation space, refused with a clear error where it is not one
    or its actions are not continuous."""
    space = env.observation_space
    if not isinstance(space, spaces.Dict):
        raise UserError(
            f"Environment '{name}' has a {type(space).__name__} observation space; etgl "
            f"needs goal-conditioned dict observations with the keys {', '.join(GOAL_KEYS)}. "
            "Pick a goal env (e.g. gym:PointMaze_UMaze-v3, or see `etgl envs`)."
        )
    missing = [key for key in GOAL_KEYS if key not in space.spaces]
    if missing:
        raise UserError(
            f"Environment '{name}' has dict observations without {', '.join(missing)} "
            f"(it has: {', '.join(space.spaces) or 'none'}); etgl needs "
            f"{', '.join(GOAL_KEYS)}. Pick a goal env (e.g. gym:PointMaze_UMaze-v3)."
        )
    if not isinstance(env.action_space, spaces.Box):
        raise UserError(
            f"Environment '{name}' has a {type(env.action_space).__name__} action space; "
            "DDPG needs a continuous Box. Pick an env with continuous actions."
        )
    return space


class GymGoalEnv(gymnasium.Env):
    """Any installed Gymnasium env with goal-conditioned dict observations (gym:ID).

    ``GymGoalEnv(config, env_id="PointMaze_UMaze-v3")``; see the package docstring for what is
    adapted. Instances with a verified MuJoCo model are ``GymGoalEnvWithModel``.
    """

    Config: ClassVar[type[GymGoalEnvConfig]] = GymGoalEnvConfig
    source: ClassVar[str] = "gymnasium.make(ID); etgl adapter"
    reversible: ClassVar[bool] = False
    # An env family: ``gym:ID`` names one of its envs (the registry routes it here).
    family: ClassVar[str] = "any installed Gymnasium goal env"

    def __init__(
        self,
        config: GymGoalEnvConfig | dict[str, Any] | None = None,
        env_id: str = "",
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        config = env_config(self.Config, config, overrides)
        self.config = config
        self.env_id = env_id
        self.render_mode = render_mode
        self._env = make_inner(env_id, config, render_mode)
        try:
            self._adapt(config)
        except UserError:
            self._env.close()
            raise
        except Exception as err:  # the env's own reset, step or goal functions failed
            self._env.close()
            raise UserError(
                build_failure(env_id, "probing it (reset, step, compute_reward)", err)
            ) from None
        except BaseException:
            self._env.close()
            raise

    # ----------------------------------------------------------------- construction

    def _adapt(self, config: GymGoalEnvConfig) -> None:
        env, name = self._env, f"gym:{self.env_id}"
        space = _goal_spaces(env, name)
        limit = config.max_episode_steps
        if limit is None:
            try:  # the TimeLimit of gymnasium.make, or the env's own max_steps
                limit = env_horizon(env)
            except UserError:
                raise UserError(
                    f"Environment '{name}' has no time limit; etgl needs a horizon. Set one "
                    "with the max_episode_steps setting (--set env.max_episode_steps=N)."
                ) from None
        base = env.unwrapped
        if not callable(getattr(base, "compute_reward", None)):
            raise UserError(
                f"Environment '{name}' ({type(base).__name__}) has no compute_reward(achieved, "
                "desired, info); etgl needs it to re-evaluate relabelled goals. Pick a "
                "goal env (gymnasium_robotics.core.GoalEnv)."
            )
        self.observation_space = space
        self.action_space = env.action_space
        self.metadata = dict(getattr(base, "metadata", {}) or {})
        self.max_episode_steps = int(limit)
        self.goal_dim = int(np.prod(space["desired_goal"].shape))
        self.inner_class = f"{type(base).__module__}:{type(base).__qualname__}"
        self.source = f"gymnasium.make({self.env_id!r}) -> {self.inner_class}; etgl adapter"
        self._success_key = config.success_key
        self._needs_reset = True

        obs, _ = env.reset()  # the probe below needs a state; unseeded, as a fresh env's
        self._reward_fn = Vectorised(base.compute_reward, np.float64)
        terminated = getattr(base, "compute_terminated", None)
        self._terminated_fn = (
            Vectorised(terminated, np.bool_, known_vectorised(base, "compute_terminated"))
            if callable(terminated)
            else never_terminates
        )
        self._end_at_success = config.end_at_success
        if config.end_at_success:
            self._terminated_fn = success_terminated(base, name)
        probe_goal = np.asarray(obs["desired_goal"], dtype=np.float64).reshape(-1)
        self._reward_fn.probe(probe_goal, name, "compute_reward")
        if isinstance(self._terminated_fn, Vectorised):
            self._terminated_fn.probe(probe_goal, name, "compute_terminated")

        self.model_access_note = "no MuJoCo model/data found on the env"
        found = find_mujoco(base)
        robot = find_robot(base)
        if found is not None:
            self.model_access_note = MujocoModel.establish(self, found, obs, config.goal_from_qpos)
        elif robot is not None:
            self.model_access_note = RobotModel.establish(self, robot)
        model = getattr(self, "_model", None)
        if isinstance(model, RobotModel) and model.hand_site is not None:
            self.__class__ = GymRobotEnvWithHand  # a gripper site: its position can be phi's
        elif isinstance(model, (MujocoModel, RobotModel)):
            self.__class__ = GymGoalEnvWithModel  # the model-access methods exist only here

    # ----------------------------------------------------------------- gymnasium API

    @property
    def np_random(self) -> np.random.Generator:
        """The inner env's generator (resets draw from it; checkpoints save it)."""
        return self._env.unwrapped.np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._env.unwrapped.np_random = value

    @property
    def np_random_seed(self) -> int:
        return self._env.unwrapped.np_random_seed

    @property
    def _np_random(self) -> np.random.Generator | None:  # read by gymnasium's env checker
        return self._env.unwrapped._np_random

    @_np_random.setter
    def _np_random(self, value: np.random.Generator | None) -> None:
        if "_env" in self.__dict__:
            self._env.unwrapped._np_random = value

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        obs, info = self._env.reset(seed=seed, options=options)
        if isinstance(getattr(self, "_model", None), RobotModel):
            self._model.after_reset()
        self._needs_reset = False
        return obs, self._with_success(info)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("Call reset() before step().")
        # in the action box's dtype, as simulate() steps them (a robot env's step keeps it)
        action = np.asarray(action, dtype=self.action_space.dtype)
        obs, reward, terminated, truncated, info = self._env.step(action)
        info = self._with_success(info)
        if self._end_at_success and info.get("is_success"):
            terminated = True
        return obs, float(reward), bool(terminated), bool(truncated), info

    def _with_success(self, info: dict[str, Any]) -> dict[str, Any]:
        info = dict(info)
        for key in (self._success_key, "success"):
            if key in info:
                info["is_success"] = bool(info[key])
                break
        return info

    def render(self) -> Any:
        return self._env.render()

    def render_rgb(self, width: int = 480, height: int = 480) -> Any:
        """The env's own ``rgb_array`` frame (its size is the env's; made with
        ``render_mode="rgb_array"``, as ``etgl evaluate --video`` makes it)."""
        return wrapped_rgb_frame(self.env_id, self.render_mode, self._env)

    def close(self) -> None:
        self._env.close()

    # ----------------------------------------------------------------- goals

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """The inner env's reward, broadcast over leading dimensions (float64)."""
        return self._reward_fn(achieved_goal, desired_goal, info)

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """The inner env's termination, broadcast over leading dimensions (bool)."""
        return self._terminated_fn(achieved_goal, desired_goal, info)

    @property
    def vectorised(self) -> dict[str, str]:
        """How each inner goal function is called: ``direct``, ``rewrite`` or ``row loop``."""
        return {
            "compute_reward": how_called(self._reward_fn),
            "compute_terminated": how_called(self._terminated_fn),
        }


class GymGoalEnvWithModel(GymGoalEnv):
    """A Gymnasium goal env (gym:ID) whose MuJoCo model gives etgl a perfect model.

    Chosen by ``GymGoalEnv`` at construction once ``simulate`` was shown to replay real steps
    exactly; see the package docstring.
    """

    _model: MujocoModel | RobotModel

    def get_state(self) -> np.ndarray:
        """The running episode's state: MuJoCo's ``mjSTATE_INTEGRATION`` (float64 copy); for
        a Gymnasium-Robotics robot env also the state before its step's last substep."""
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("Call reset() before get_state().")
        return self._model.get(self._model.data)

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from ``get_state``/``simulate`` (mj_setState + mj_forward)."""
        self._model.restore(state)
        self._needs_reset = False

    def simulate(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Step states [N, S] by actions [N, A] on a scratch MjData; the episode is untouched.

        Returns ``(next_states [N, S], achieved_goals [N, goal_dim])``, float64. MuJoCo is
        deterministic, so ``rng`` is not drawn from.
        """
        return self._model.simulate(states, actions)


class GymRobotEnvWithHand(GymGoalEnvWithModel):
    """A Gymnasium-Robotics robot env with a gripper site (Fetch's ``robot0:grip``): its model
    also declares the gripper's position as a density point, so epsilon_t-greedy can count the
    hand (``explorer.density_on = "model"``), as the authors' code does on Meta-World."""

    _model: RobotModel
    density_point_dim: ClassVar[int] = 3
    density_point_box: ClassVar[None] = None

    def density_points(self, states: np.ndarray) -> np.ndarray:
        """The gripper's position in each state row [N, S] -> [N, 3] (Fetch's observed
        ``grip_pos``, ``observation[:3]``, but on PickAndPlace: see ``hand_positions``)."""
        return self._model.hand_positions(states)

    def observation_points(self, observations: np.ndarray) -> np.ndarray:
        """The gripper's observed position, ``grip_pos`` (``observation[:3]``), in each
        observation [N, o] -> [N, 3]: what B_M groups on and phi counts with ``--set
        explorer.group_on=point``."""
        rows = np.asarray(observations, dtype=np.float64)
        return rows.reshape(-1, rows.shape[-1])[:, :3].copy()
