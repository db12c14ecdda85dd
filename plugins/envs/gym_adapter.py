"""Any installed Gymnasium goal env as an etgl environment: ``--env gym:ID``.

``GymGoalEnv`` makes ``gymnasium.make(ID, **kwargs)`` (importing Gymnasium-Robotics first when
the id is not registered yet, since that package registers its envs on import) and adapts it to
what etgl asks of an environment (spec/environments.md section 5):

- Checks, as one-paragraph ``UserError`` s (exit 2): the id is registered (with a near match
  and the ``robotics`` extra suggested), observations are a ``Dict`` holding ``observation``,
  ``achieved_goal`` and ``desired_goal``, the action space is a ``Box``, and there is a time
  limit (the made env's ``spec.max_episode_steps`` or the ``max_episode_steps`` setting).
- ``step``/``reset`` pass through; ``info["is_success"]`` is copied from ``success_key``
  (falling back to ``"success"``, which Gymnasium-Robotics' mazes use), so the loop counts
  successes of continuing tasks, which never terminate.
- ``end_at_success`` (the Fetch presets set it): an episode ends at its first success, as the
  thesis's loop and etgl's own envs end it; ``compute_terminated`` is then the env's own
  ``_is_success``. Gymnasium-Robotics' robot envs never terminate otherwise.
- ``compute_reward``/``compute_terminated`` broadcast over leading dimensions. The inner env's
  functions are called directly when they do; Gymnasium-Robotics' maze ``compute_terminated``
  (``bool(norm(a - d) <= 0.45)``) does not, so once, at construction, both are probed on
  ``[2, 3, g]`` and ``[6, g]`` batches against a row-by-row loop, and a function that fails,
  returns the wrong shape or other values is replaced by a known broadcasting rewrite of it
  (``KNOWN_VECTORISED``: the maze's ``compute_terminated``), if that passes the same probe, or
  else called row by row from then on (slower, right).
- Model access (``get_state``, ``set_state``, ``simulate``) where the env runs MuJoCo: the
  unwrapped env (or an env held in one of its attributes, such as the mazes' ``point_env``)
  exposes ``model``/``data`` and a ``frame_skip``. The state is MuJoCo's
  ``mjSTATE_INTEGRATION`` (it includes the solver's warm start, so replays are exact).
  ``simulate`` steps a separate scratch ``MjData`` the way ``MujocoEnv.step`` does: set the
  state, Gymnasium-Robotics ``PointEnv``'s velocity clip to [-5, 5] (+ ``mj_forward``) where
  the physics env has it, ``ctrl`` = the action clipped to the action box, ``mj_step``
  ``frame_skip`` times, ``mj_rnePostConstraint``. Achieved goals are ``qpos[goal_from_qpos]``;
  the indices are found at construction when, after a reset, ``achieved_goal`` equals
  ``qpos[:goal_dim]``. Construction then replays a few random actions both in the real env
  and in ``simulate`` and offers model access only if the states agree exactly; otherwise
  (no MuJoCo, a step this recipe does not reproduce, goals not in ``qpos``) the adapter has no
  ``get_state``/``set_state``/``simulate`` at all, so ``isinstance(env, ModelAccess)`` is
  False and strategies that need a model stop with exit 2. ``model_access_note`` says which.
  The state is the physics only: a goal the env keeps in Python (the mazes' ``goal``) is not
  part of it, and ``set_state`` does not move it.

The probe resets the inner env once, unseeded, at construction (before any ``reset`` of the
caller's); ``np_random`` is the inner env's generator, so checkpoints save the stream that
actually drives the env. ``reversible`` is False: nothing is known about walking moves back.
The adapter is a ``gymnasium.Env``, not a ``Wrapper``: ``unwrapped`` is the adapter, and
capabilities are judged on it.
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
from collections.abc import Callable, Iterator
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from pydantic import Field, model_serializer

from etgl_cli.build import env_horizon
from etgl_cli.config import ConfigModel
from etgl_cli.errors import UserError, cut_for_message, did_you_mean
from etgl_plugins.envs.common import checked_actions, env_config, wrapped_rgb_frame

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
ROBOTICS_HINT = (
    "Gymnasium-Robotics ids (PointMaze_*, AntMaze_*, Fetch*, HandManipulate*, ...) need that "
    "package: pip install -e '.[robotics]'."
)
PROBE_STEPS = 8
"""Random actions replayed at construction to confirm that ``simulate`` is exact."""
POINT_VELOCITY_LIMIT = 5.0
"""Gymnasium-Robotics ``PointEnv._clip_velocity`` clips qvel to this before each step."""


class GymGoalEnvConfig(ConfigModel):
    """Settings of the Gymnasium adapter (the id comes from the name: ``gym:ID``)."""

    kwargs: dict[str, Any] = Field(
        default_factory=dict,
        description="Keyword arguments for gymnasium.make (e.g. continuing_task = false).",
    )
    max_episode_steps: int | None = Field(
        None, ge=1, description="Time limit override; default: the id's registered limit."
    )
    success_key: str = Field(
        "is_success",
        description="info key that marks success (falls back to 'success' when absent).",
    )
    end_at_success: bool = Field(
        False,
        description="End an episode at its first success, as the thesis's loop does (Algorithm "
        "2) and etgl's own envs: step() terminates when success is set, and compute_terminated "
        "is the env's own success test on goals (_is_success, which Gymnasium-Robotics' robot "
        "envs such as Fetch have; they never terminate otherwise). The Fetch presets set it.",
    )
    goal_from_qpos: list[int] | None = Field(
        None,
        description="qpos indices of the achieved goal for model access; default: "
        "0..goal_dim-1 when the achieved goal equals them after a reset.",
    )

    @model_serializer(mode="wrap")
    def _drop_unset(self, handler: Any) -> dict[str, Any]:
        """Leave None ("use the default behaviour") out: TOML has no null, and the run config
        stores sections as plain dicts, where ``exclude_none`` does not reach."""
        return {k: v for k, v in handler(self).items() if v is not None}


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

    ``GymGoalEnv(config, env_id="PointMaze_UMaze-v3")``; see the module docstring for what is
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
        self._env = _make(env_id, config, render_mode)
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
        self._reward_fn = _Vectorised(base.compute_reward, np.float64)
        terminated = getattr(base, "compute_terminated", None)
        self._terminated_fn = (
            _Vectorised(terminated, np.bool_, _known_vectorised(base, "compute_terminated"))
            if callable(terminated)
            else _never
        )
        self._end_at_success = config.end_at_success
        if config.end_at_success:
            self._terminated_fn = _success_terminated(base, name)
        probe_goal = np.asarray(obs["desired_goal"], dtype=np.float64).reshape(-1)
        self._reward_fn.probe(probe_goal, name, "compute_reward")
        if isinstance(self._terminated_fn, _Vectorised):
            self._terminated_fn.probe(probe_goal, name, "compute_terminated")

        self.model_access_note = "no MuJoCo model/data found on the env"
        found = _find_mujoco(base)
        robot = _find_robot(base)
        if found is not None:
            self.model_access_note = _Model.establish(self, found, obs, config.goal_from_qpos)
        elif robot is not None:
            self.model_access_note = _RobotModel.establish(self, robot)
        model = getattr(self, "_model", None)
        if isinstance(model, _RobotModel) and model.hand_site is not None:
            self.__class__ = GymRobotEnvWithHand  # a gripper site: its position can be phi's
        elif isinstance(model, (_Model, _RobotModel)):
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
        if isinstance(getattr(self, "_model", None), _RobotModel):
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
            "compute_reward": _how(self._reward_fn),
            "compute_terminated": _how(self._terminated_fn),
        }


class GymGoalEnvWithModel(GymGoalEnv):
    """A Gymnasium goal env (gym:ID) whose MuJoCo model gives etgl a perfect model.

    Chosen by ``GymGoalEnv`` at construction once ``simulate`` was shown to replay real steps
    exactly; see the module docstring.
    """

    _model: _Model | _RobotModel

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

    _model: _RobotModel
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


# --------------------------------------------------------------------------- making the env


def _make(env_id: str, config: GymGoalEnvConfig, render_mode: str | None) -> gymnasium.Env:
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


# --------------------------------------------------------------------------- goal functions


def _how(fn: Any) -> str:
    if not isinstance(fn, _Vectorised):
        return "none (never terminates)"
    if not fn.direct:
        return "row loop"
    return "direct" if fn._call is fn.fn else "rewrite"


def _never(achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
    """compute_terminated of an env that has none: goals alone never terminate."""
    shape = np.broadcast_shapes(np.shape(achieved_goal), np.shape(desired_goal))[:-1]
    return np.zeros(shape, dtype=bool)


GoalFn = Callable[[Any, Any, Any], Any]


def _maze_v4_terminated(base: Any) -> GoalFn:
    """Gymnasium-Robotics ``maze_v4.MazeEnv.compute_terminated``, broadcast over rows."""

    def compute_terminated(achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        diff = np.asarray(achieved_goal) - np.asarray(desired_goal)
        if base.continuing_task:
            return np.zeros(diff.shape[:-1], dtype=bool)
        return np.linalg.norm(diff, axis=-1) <= 0.45

    return compute_terminated


def _success_terminated(base: Any, name: str) -> _Vectorised:
    """compute_terminated as the env's own success test (``end_at_success``)."""
    success = getattr(base, "_is_success", None)
    if not callable(success):
        raise UserError(
            f"env.end_at_success ends an episode where '{name}' ({type(base).__name__}) "
            "judges success on goals, with its _is_success(achieved_goal, desired_goal), which "
            "it does not have. Leave end_at_success at false for this env."
        )

    def terminated(achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        achieved, desired = np.broadcast_arrays(np.asarray(achieved_goal), np.asarray(desired_goal))
        return np.asarray(success(achieved, desired)).astype(bool)

    return _Vectorised(terminated, np.bool_)


def _robot_env_terminated(base: Any) -> GoalFn:
    """Gymnasium-Robotics ``BaseRobotEnv.compute_terminated`` (Fetch, hands): never, per row."""
    return _never


KNOWN_VECTORISED: dict[str, Callable[[Any], GoalFn]] = {
    "gymnasium_robotics.envs.maze.maze_v4:MazeEnv.compute_terminated": _maze_v4_terminated,
    "gymnasium_robotics.envs.robot_env:BaseRobotEnv.compute_terminated": _robot_env_terminated,
}
"""Broadcasting rewrites of known row-only goal functions (used only if the probe agrees)."""


def _known_vectorised(base: Any, name: str) -> GoalFn | None:
    fn = getattr(type(base), name, None)
    key = f"{getattr(fn, '__module__', '')}:{getattr(fn, '__qualname__', '')}"
    make = KNOWN_VECTORISED.get(key)
    return make(base) if make is not None else None


class _Vectorised:
    """An inner goal function made to broadcast: called directly, or row by row.

    ``probe`` decides once which: the direct call must give the per-row loop's values and the
    batch's leading shape on ``[2, 3, g]`` and ``[6, g]`` probe batches. Where it does not, a
    known broadcasting rewrite of the same function (``KNOWN_VECTORISED``) is used if it passes
    the same probe; otherwise every call loops over the rows (slower, always right).
    """

    def __init__(self, fn: GoalFn, dtype: type, substitute: GoalFn | None = None) -> None:
        self.fn = fn
        self.dtype = dtype
        self.substitute = substitute
        self.direct = True
        self._call: GoalFn = fn

    def probe(self, goal: np.ndarray, env_name: str, fn_name: str) -> None:
        g = goal.shape[0]
        direction = np.ones(g) / np.sqrt(g)
        distances = np.array([0.0, 0.01, 0.1, 0.3, 0.44, 0.46, 0.6, 1.0, 2.0, 5.0, 0.2, 50.0])
        achieved = goal + distances[:, None] * direction
        desired = np.broadcast_to(goal, achieved.shape).copy()
        try:
            reference = self.loop(achieved, desired, None)
        except Exception as err:
            raise UserError(
                f"Environment '{env_name}': {fn_name}(achieved_goal, desired_goal, info) fails "
                f"on a single goal pair ({type(err).__name__}: {err}); etgl cannot use it."
            ) from None
        for fn in (self.fn, self.substitute):
            if fn is not None and self._agrees(fn, achieved, desired, reference, g):
                self.direct, self._call = True, fn
                return
        self.direct = False

    def _agrees(
        self, fn: GoalFn, achieved: np.ndarray, desired: np.ndarray, reference: np.ndarray, g: int
    ) -> bool:
        cases = (
            (achieved[:6].reshape(2, 3, g), desired[:6].reshape(2, 3, g), reference[:6]),
            (achieved[6:], desired[6:], reference[6:]),
        )
        for a, d, ref in cases:
            try:
                out = np.asarray(fn(a, d, None))
            except Exception:
                return False
            if out.shape != a.shape[:-1]:
                return False
            out = out.astype(self.dtype).reshape(-1)
            if self.dtype is np.bool_:
                if not np.array_equal(out, ref):
                    return False
            elif not np.allclose(out, ref, rtol=1e-6, atol=1e-9, equal_nan=True):
                return False
        return True

    def loop(self, achieved: Any, desired: Any, info: Any) -> np.ndarray:
        a, d = np.broadcast_arrays(np.asarray(achieved), np.asarray(desired))
        lead = a.shape[:-1]
        rows_a = a.reshape(-1, a.shape[-1])
        rows_d = d.reshape(-1, d.shape[-1])
        per_row = isinstance(info, np.ndarray) and info.shape == lead
        infos = info.reshape(-1) if per_row else None
        fn = self.fn
        out = np.empty(rows_a.shape[0], dtype=self.dtype)
        for i in range(rows_a.shape[0]):
            out[i] = fn(rows_a[i], rows_d[i], infos[i] if infos is not None else info)
        return out.reshape(lead)

    def __call__(self, achieved: Any, desired: Any, info: Any) -> np.ndarray:
        if self.direct:
            return np.asarray(self._call(achieved, desired, info)).astype(self.dtype, copy=False)
        return self.loop(achieved, desired, info)


# --------------------------------------------------------------------------- model access


def _find_mujoco(base: Any) -> tuple[Any, Any, Any] | None:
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


class _Model:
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
        sim = _Model(physics, model, data, list(goal_idx), env.action_space)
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


# --------------------------------------------------------------------------- robot envs


HAND_SITE = "robot0:grip"  # Fetch's gripper site (gymnasium_robotics fetch_env.py's grip_pos)


def _find_robot(base: Any) -> Any | None:
    """Gymnasium-Robotics' ``MujocoRobotEnv`` (Fetch, the Shadow hand) whose physics step is the
    stock ``n_substeps`` mj_steps, else None."""
    try:
        from gymnasium_robotics.envs.robot_env import MujocoRobotEnv
    except ImportError:
        return None
    if isinstance(base, MujocoRobotEnv) and type(base)._mujoco_step is MujocoRobotEnv._mujoco_step:
        return base
    return None


class _RobotModel:
    """The perfect model of a Gymnasium-Robotics robot env: its own step code on scratch data.

    Such a step (``_set_action``, ``n_substeps`` mj_steps, ``_step_callback``, ``_get_obs``)
    reads positions MuJoCo computed before the last substep (``mj_step`` integrates after its
    forward pass, and nothing recomputes them), so a row is ``[1 after a step, 0 after a reset |
    state before the last substep | state after the step]`` and the data is rebuilt from it by
    replaying that substep and the callback. The env's own ``_mujoco_step`` is replaced, on the
    instance, by the same mj_steps that also record the state before the last one.
    """

    def __init__(self, robot: Any, act: Any) -> None:
        import mujoco

        self.mujoco = mujoco
        self.robot = robot
        self.model = robot.model
        self.data = robot.data
        self.scratch = mujoco.MjData(self.model)
        self.substeps = int(robot.n_substeps)
        self.kind = mujoco.mjtState.mjSTATE_INTEGRATION
        self.size = int(mujoco.mj_stateSize(self.model, self.kind))
        self.low = np.asarray(act.low, dtype=np.float64)
        self.high = np.asarray(act.high, dtype=np.float64)
        self.before_last = np.zeros(self.size)
        self.stepped = False
        site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, HAND_SITE)
        self.hand_site = None if site < 0 else int(site)
        self.kinematics = mujoco.MjData(self.model)  # hand_positions' own scratch
        robot._mujoco_step = self._recording_step

    @staticmethod
    def establish(env: GymGoalEnv, robot: Any) -> str:
        model = _RobotModel(robot, env.action_space)
        problem = model.replay_check(env._env, np.random.default_rng(0))
        if problem:
            del robot._mujoco_step  # back to the class's own
            return f"none: {problem}"
        env._model = model
        return (
            f"MuJoCo mjSTATE_INTEGRATION before the last substep and after the step "
            f"({1 + 2 * model.size} numbers), {model.substeps} substeps, the env's own step code"
        )

    def _recording_step(self, action: Any) -> None:
        mj, data = self.mujoco, self.robot.data
        if self.substeps > 1:
            mj.mj_step(self.model, data, nstep=self.substeps - 1)
        mj.mj_getState(self.model, data, self.before_last, self.kind)
        mj.mj_step(self.model, data, nstep=1)
        self.stepped = True

    def after_reset(self) -> None:
        self.stepped = False

    def replay_check(self, env: gymnasium.Env, rng: np.random.Generator) -> str:
        env.reset()
        self.after_reset()
        state = self.get(self.data)
        for step in range(PROBE_STEPS):
            action = rng.uniform(self.low, self.high).astype(env.action_space.dtype)
            nxt, goal = self.simulate(state[None], action[None])
            obs, _, terminated, truncated, _ = env.step(action)
            real = self.get(self.data)
            if not np.array_equal(nxt[0], real):
                return f"simulate() differs from the env's step at probe step {step + 1}"
            if not np.array_equal(goal[0], np.asarray(obs["achieved_goal"], dtype=np.float64)):
                return f"the achieved goal of simulate() differs at probe step {step + 1}"
            if terminated or truncated:
                break
            state = real
        return ""

    def get(self, data: Any) -> np.ndarray:
        row = np.zeros(1 + 2 * self.size, dtype=np.float64)
        if self.stepped:
            row[0] = 1.0
            row[1 : 1 + self.size] = self.before_last
        self.mujoco.mj_getState(self.model, data, row[1 + self.size :], self.kind)
        return row

    def _rebuild(self, data: Any, row: np.ndarray) -> None:
        """``data`` as the env's step (or reset) left it; ``self.robot.data`` must be ``data``."""
        mj, size = self.mujoco, self.size
        if row[0] == 1.0:
            mj.mj_setState(self.model, data, row[1 : 1 + size], self.kind)
            mj.mj_step(self.model, data, nstep=1)
            self.robot._step_callback()
        else:  # after a reset, whose mj_forward made every position current
            mj.mj_setState(self.model, data, row[1 + size :], self.kind)
            mj.mj_forward(self.model, data)
            mj.mj_setState(self.model, data, row[1 + size :], self.kind)  # (the warm start)

    def hand_positions(self, states: Any) -> np.ndarray:
        """The hand site's position in each row [N, 3], by forward kinematics of the state
        after the step. Fetch's observed ``grip_pos`` is this where the gripper is blocked
        (Reach, Push, Slide: their step callback recomputes positions); PickAndPlace's
        observation reads positions from before the last substep (about 1 mm off)."""
        if self.hand_site is None:
            raise ValueError(f"this robot has no {HAND_SITE!r} site")
        mj, size, data = self.mujoco, self.size, self.kinematics
        rows = self._checked(states)
        out = np.empty((rows.shape[0], 3))
        for i, row in enumerate(rows):
            mj.mj_setState(self.model, data, row[1 + size :], self.kind)
            mj.mj_kinematics(self.model, data)
            out[i] = data.site_xpos[self.hand_site]
        return out

    def restore(self, state: Any) -> None:
        row = self._checked(state)[0]
        self._rebuild(self.data, row)
        self.stepped = row[0] == 1.0
        self.before_last[:] = row[1 : 1 + self.size]

    def _checked(self, states: Any) -> np.ndarray:
        rows = np.ascontiguousarray(states, dtype=np.float64)
        width = 1 + 2 * self.size
        if rows.shape[-1] != width:
            raise ValueError(f"a state has {width} numbers, got {rows.shape[-1]}")
        if not np.all(np.isfinite(rows)):
            raise ValueError("state has non-finite entries")
        return rows.reshape(-1, width)

    def simulate(self, states: Any, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        mj, robot, scratch, size = self.mujoco, self.robot, self.scratch, self.size
        rows = self._checked(states)
        acts = checked_actions(actions, rows.shape[0], self.low.shape[0], self.low, self.high)
        out = np.empty_like(rows)
        goals = []
        real = robot.data
        robot.data = scratch  # the env's own step code, run on the scratch data
        try:
            for i in range(rows.shape[0]):
                self._rebuild(scratch, rows[i])
                robot._set_action(acts[i].astype(robot.action_space.dtype))
                if self.substeps > 1:
                    mj.mj_step(self.model, scratch, nstep=self.substeps - 1)
                mj.mj_getState(self.model, scratch, out[i, 1 : 1 + size], self.kind)
                mj.mj_step(self.model, scratch, nstep=1)
                robot._step_callback()
                out[i, 0] = 1.0
                mj.mj_getState(self.model, scratch, out[i, 1 + size :], self.kind)
                goals.append(np.asarray(robot._get_obs()["achieved_goal"], dtype=np.float64))
        finally:
            robot.data = real
        return out, np.array(goals).reshape(rows.shape[0], -1)
