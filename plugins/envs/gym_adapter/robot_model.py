"""Model access for a Gymnasium-Robotics robot env (Fetch, the Shadow hand): the env's own step
code on a scratch ``MjData``, with the state before its step's last substep in each row."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np

from etgl_plugins.envs.common import checked_actions
from etgl_plugins.envs.gym_adapter.mujoco_model import PROBE_STEPS

if TYPE_CHECKING:
    from etgl_plugins.envs.gym_adapter.env import GymGoalEnv


HAND_SITE = "robot0:grip"  # Fetch's gripper site (gymnasium_robotics fetch_env.py's grip_pos)


def find_robot(base: Any) -> Any | None:
    """Gymnasium-Robotics' ``MujocoRobotEnv`` (Fetch, the Shadow hand) whose physics step is the
    stock ``n_substeps`` mj_steps, else None."""
    try:
        from gymnasium_robotics.envs.robot_env import MujocoRobotEnv
    except ImportError:
        return None
    if isinstance(base, MujocoRobotEnv) and type(base)._mujoco_step is MujocoRobotEnv._mujoco_step:
        return base
    return None


class RobotModel:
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
        model = RobotModel(robot, env.action_space)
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
