"""Model access for a Meta-World task: the task's own step on a scratch ``MjData``, with the
task's Python-side state (previous frame, steps taken, placement) in each state row.

``simulate`` runs the task's ``set_xyz_action`` and ``do_simulation`` with the env's ``data``
swapped for the scratch one, so it is the task's step without its reward. Construction replays
random actions in the real env and in ``simulate`` and offers model access only where they agree.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from etgl_plugins.envs.common import checked_actions

if TYPE_CHECKING:
    from etgl_plugins.envs.metaworld_tasks import MetaWorldTask

FRAME = 18
"""Numbers of one frame (``_get_curr_obs_combined_no_goal``)."""
PROBE_STEPS = 8
"""Random actions replayed at construction to confirm that ``simulate`` is exact."""


class MetaWorldModel:
    """The task's step on a scratch MjData, with the task's Python-side state in the row."""

    def __init__(self, task: MetaWorldTask) -> None:
        import mujoco

        self.mujoco = mujoco
        self.task = task
        self.env = task._env
        self.model = self.env.model
        self.scratch = mujoco.MjData(self.model)
        self.kind = mujoco.mjtState.mjSTATE_INTEGRATION
        self.size = int(mujoco.mj_stateSize(self.model, self.kind))
        self.placement = int(np.asarray(self.env._last_rand_vec).size)
        self.width = self.size + FRAME + 1 + self.placement
        space = self.env.sawyer_observation_space
        self.low = np.asarray(space.low[:FRAME], dtype=np.float64)
        self.high = np.asarray(space.high[:FRAME], dtype=np.float64)

    @staticmethod
    def establish(task: MetaWorldTask) -> str:
        model = MetaWorldModel(task)
        problem = model.replay_check(np.random.default_rng(0))
        if problem:
            return f"none: {problem}"
        task._model = model
        return (
            f"MuJoCo mjSTATE_INTEGRATION ({model.size} numbers) + previous frame, steps and "
            f"placement ({FRAME + 1 + model.placement}), frame_skip {model.env.frame_skip}"
        )

    def replay_check(self, rng: np.random.Generator) -> str:
        env = self.env
        env.reset()
        state = self.get()
        for step in range(PROBE_STEPS):
            action = rng.uniform(-1.0, 1.0, 4)
            nxt, goal = self.simulate(state[None], action[None])
            flat, *_ = env.step(action)
            real = self.get()
            if not np.array_equal(nxt[0], real):
                return f"simulate() differs from the task's step at probe step {step + 1}"
            if not np.array_equal(goal[0], self.task._achieved(flat)):
                return f"the achieved goal of simulate() differs at probe step {step + 1}"
            state = real
        return ""

    def get(self, data: Any = None) -> np.ndarray:
        env = self.env
        out = np.empty(self.width, dtype=np.float64)
        self.mujoco.mj_getState(
            self.model, env.data if data is None else data, out[: self.size], self.kind
        )
        out[self.size : self.size + FRAME] = env._prev_obs
        out[self.size + FRAME] = env.curr_path_length
        out[self.size + FRAME + 1 :] = env._last_rand_vec
        return out

    def set(self, state: Any) -> None:
        env, mj = self.env, self.mujoco
        state = np.ascontiguousarray(state, dtype=np.float64).reshape(-1)
        if state.shape[0] != self.width:
            raise ValueError(f"a state has {self.width} numbers, got {state.shape[0]}")
        placement = state[self.size + FRAME + 1 :]
        if not np.array_equal(placement, env._last_rand_vec):
            frozen = env._freeze_rand_vec  # rebuild that placement without drawing a new one
            env._last_rand_vec = placement.copy()
            env._freeze_rand_vec = True
            try:
                env.reset()  # its reset_model twice around mj_resetData, as a real reset
            finally:
                env._freeze_rand_vec = frozen
        mj.mj_setState(self.model, env.data, state[: self.size], self.kind)
        mj.mj_forward(self.model, env.data)  # positions for the observation; it also moves
        mj.mj_setState(self.model, env.data, state[: self.size], self.kind)  # the warm start
        env._prev_obs = state[self.size : self.size + FRAME].copy()
        env.curr_path_length = int(state[self.size + FRAME])

    def simulate(self, states: Any, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        mj, env, scratch = self.mujoco, self.env, self.scratch
        states = np.ascontiguousarray(states, dtype=np.float64).reshape(-1, self.width)
        acts = checked_actions(actions, states.shape[0], 4, -1.0, 1.0)
        out = states.copy()
        goals = np.empty((states.shape[0], 3), dtype=np.float64)
        rule, size = self.task.rule, self.size
        real = env.data
        env.data = scratch  # the task's own step code, run on the scratch data
        try:
            for i in range(states.shape[0]):
                mj.mj_setState(self.model, scratch, states[i, :size], self.kind)
                env.set_xyz_action(acts[i, :3])
                env.do_simulation([acts[i, 3], -acts[i, 3]], n_frames=env.frame_skip)
                mj.mj_forward(self.model, scratch)
                frame = env._get_curr_obs_combined_no_goal()
                mj.mj_getState(self.model, scratch, out[i, :size], self.kind)
                out[i, size : size + FRAME] = frame
                out[i, size + FRAME] += 1.0
                tcp = env.tcp_center if rule.point == "tcp" else None
                goals[i] = rule.achieved(np.clip(frame, self.low, self.high), tcp)
        finally:
            env.data = real
        return out, goals
