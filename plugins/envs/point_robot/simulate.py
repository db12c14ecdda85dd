"""The point robot's perfect model: its states, and ``simulate``/``simulate_tree`` of batches
of states and of whole trees, many rows advanced by one native MuJoCo step."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium
import mujoco
import numpy as np

from etgl_plugins.envs.point_robot.motion import PI, TWO_PI, VELOCITY_LIMIT, teleport

INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION
"""The state kind of ``get_state``/``simulate``: everything the next step depends on."""


TreeBound = Callable[[list[int], np.ndarray, np.ndarray], int]
"""``simulate_tree``'s ``until``: a level's nodes, their states [k, S] and achieved goals
[k, 2] -> the node index from which no node is needed (the number of nodes: none)."""

EXACT_ROWS = 64
"""Row counts up to this get a batch of their own size; larger ones share one of the next
multiple of it (stepped by ids: a few microseconds more a call, bounded memory)."""


def _levels_of(parent_of: list[int]) -> list[list[int]]:
    """The nodes 1.. of a tree by depth (depth 1 first), ascending within a level; node k + 1's
    parent is ``parent_of[k]``, an earlier node."""
    depth = [0]
    levels: list[list[int]] = []
    for node, parent in enumerate(parent_of, start=1):
        if not 0 <= parent < node:
            raise ValueError(f"node {node}'s parent {parent} is not an earlier node")
        d = depth[parent] + 1
        depth.append(d)
        if d > len(levels):
            levels.append([])
        levels[d - 1].append(node)
    return levels


def _native_batch() -> Any:
    """MuJoCo's ``batch.Batch`` (MuJoCo 4.1+), or None (MuJoCo 3.x, e.g. Meta-World's venv)."""
    try:
        from mujoco.batch import Batch
    except ImportError:
        return None
    return Batch


class StateRows:
    """Rows of ``mjSTATE_INTEGRATION`` states, each advanced by one ``mj_step`` per ``step``.

    With MuJoCo's ``batch`` module the rows are stepped in one native call on the calling
    thread (``nthread=1``): mj_setState, mj_step, mj_getState per row in C, which MuJoCo states
    bit-identical to a loop over one MjData; without it (MuJoCo 3.x) by that loop. ``qpos``,
    ``qvel`` and ``joints`` (qpos then qvel) are views of the rows; ``ids`` is 0, 1, ...
    """

    __slots__ = ("_batch", "_data", "_model", "ids", "joints", "qpos", "qvel", "state")

    def __init__(self, model: mujoco.MjModel, size: int, native: bool = True) -> None:
        batch_class = _native_batch() if native else None
        self._model = model
        self._batch = None if batch_class is None else batch_class(model, size, nthread=1)
        if self._batch is not None:
            self.state = self._batch.state
            self._data = None
        else:
            self.state = np.zeros((size, mujoco.mj_stateSize(model, INTEGRATION)))
            self._data = mujoco.MjData(model)
        self.ids = np.arange(size, dtype=np.int32)
        qpos_at = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
        qvel_at = qpos_at + model.nq
        self.qpos = self.state[:, qpos_at:qvel_at]
        self.qvel = self.state[:, qvel_at : qvel_at + model.nv]
        self.joints = self.state[:, qpos_at : qvel_at + model.nv]

    def step(self, ids: np.ndarray | None = None) -> None:
        """One mj_step for each row, or for the rows ``ids`` (sorted int32)."""
        batch = self._batch
        if batch is not None:
            batch.step(ids)
            return
        model, data, rows = self._model, self._data, self.state
        for i in range(rows.shape[0]) if ids is None else ids.tolist():
            mujoco.mj_setState(model, data, rows[i], INTEGRATION)
            mujoco.mj_step(model, data)
            mujoco.mj_getState(model, data, rows[i], INTEGRATION)


class PointMazeModel:
    """``PointMazeEnv``'s model access, mixed into it: ``get_state``, ``set_state``,
    ``action_towards``, ``simulate`` and ``simulate_tree``.

    The env sets the attributes below and provides the step function ``_advance`` (on one
    ``_Sim``) and the collision hooks ``_touches``/``_collide`` that ``_step_rows`` calls per row.
    """

    model: mujoco.MjModel
    state_size: int
    _qpos_at: int
    _rows: dict[int, StateRows]
    _sim: Any
    _scratch: Any
    _needs_reset: bool
    _action_low: np.ndarray
    _action_high: np.ndarray

    def get_state(self) -> np.ndarray:
        """The running episode's full ``mjSTATE_INTEGRATION`` state (float64 copy).

        It holds qpos (robot and block joints), qvel, the solver's warm start, time and the
        (unused) controls and applied forces: everything the next step depends on.
        """
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("Call reset() before get_state().")
        state = np.empty(self.state_size, dtype=np.float64)
        mujoco.mj_getState(self.model, self._sim.data, state, INTEGRATION)
        return state

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from ``get_state``/``simulate`` (the step counter is untouched)."""
        state = np.ascontiguousarray(state, dtype=np.float64).reshape(-1)
        if state.shape[0] != self.state_size:
            raise ValueError(f"a state has {self.state_size} numbers, got {state.shape[0]}")
        if not np.all(np.isfinite(state)):
            raise ValueError("state has non-finite entries")
        mujoco.mj_setState(self.model, self._sim.data, state, INTEGRATION)
        mujoco.mj_forward(self.model, self._sim.data)  # derived quantities only
        self._needs_reset = False

    def action_towards(self, state: np.ndarray, target_state: np.ndarray) -> np.ndarray:
        """One action that moves the robot from ``state`` towards ``target_state``.

        Real-time trees walk back along the tree with it. The robot turns by at most 0.25 so
        that its heading or its reverse points at the target (it may drive backwards), then
        drives the projection of the remaining offset on the new heading, at most 1. Walls
        may stop it short; the caller steers again from where it really is.
        """
        # mjSTATE_INTEGRATION starts with time, then qpos: x, y, heading, (blocks...).
        x, y, heading = (float(v) for v in np.asarray(state)[1:4])
        tx, ty = (float(v) for v in np.asarray(target_state)[1:3])
        dx, dy = tx - x, ty - y
        if dx == 0.0 and dy == 0.0:
            return np.zeros(2, np.float32)
        error = math.remainder(math.atan2(dy, dx) - heading, TWO_PI)
        if abs(error) > PI / 2:  # cheaper to back up: align the reverse heading
            error = math.remainder(error - PI, TWO_PI)
        turn = min(max(error, float(self._action_low[1])), float(self._action_high[1]))
        new_heading = heading + turn
        along = dx * math.cos(new_heading) + dy * math.sin(new_heading)
        drive = min(max(along, float(self._action_low[0])), float(self._action_high[0]))
        return np.array([drive, turn], np.float32)

    def simulate(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Step a batch of states [N, S] by actions [N, 2] without touching the episode.

        One state runs in a scratch ``MjData`` (mj_setState, the step function ``step`` uses,
        mj_getState); several run the same functions around one native step of all of them
        (``_simulate_rows``), with the same numbers as one at a time, bit for bit. Returns
        ``(next_states [N, S], achieved_goals [N, 2])``, float64. The dynamics have no noise,
        so ``rng`` is not drawn from.
        """
        if (
            type(states) is np.ndarray
            and states.shape == (1, self.state_size)
            and states.dtype == np.float64
            and states.flags.c_contiguous
            and type(actions) is np.ndarray
            and actions.size == 2
        ):
            return self._simulate_one(states, actions)
        states = np.asarray(states, dtype=np.float64).reshape(-1, self.state_size)
        acts = np.asarray(actions, dtype=np.float64).reshape(-1, 2)
        if acts.shape[0] != states.shape[0]:
            raise ValueError(f"{states.shape[0]} states but {acts.shape[0]} actions")
        return self._simulate_rows(states, acts)

    def _rows_for(self, n: int) -> StateRows:
        """The state rows for a batch of ``n`` (made on first use, kept for the next)."""
        size = n if n <= EXACT_ROWS else -(-n // EXACT_ROWS) * EXACT_ROWS
        rows = self._rows.get(size)
        if rows is None:
            rows = self._rows[size] = StateRows(self.model, size)
        return rows

    def _simulate_rows(self, states: np.ndarray, acts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``simulate`` of several states: ``_step_rows``, copied out."""
        if not states.shape[0]:
            return states.copy(), np.empty((0, 2))
        stepped = self._step_rows(states, acts.tolist())
        return stepped.copy(), stepped[:, self._qpos_at : self._qpos_at + 2].copy()

    def simulate_tree(
        self,
        root_state: np.ndarray,
        parents: np.ndarray,
        actions: np.ndarray,
        until: TreeBound | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every node of a tree without touching the episode: node k + 1 is node
        ``parents[k]`` (an earlier node) stepped by ``actions[k]`` [B, 2], node 0
        ``root_state`` [S].

        Returns ``(states [B + 1, S], achieved_goals [B + 1, 2])`` (row 0 the root's), the
        numbers of ``simulate`` node by node, bit for bit, with one native step a tree level.
        ``until(nodes, states, goals)``, called after each level with its nodes (ascending)
        and their rows (valid during the call), returns a node index from which no node is
        needed (B + 1: all): the levels after it step only the nodes below the least index
        returned, and the rows of the nodes left out are NaN.
        """
        parent_of = np.asarray(parents).reshape(-1).tolist()
        acts = np.asarray(actions, dtype=np.float64).reshape(-1, 2).tolist()
        if len(acts) != len(parent_of):
            raise ValueError(f"{len(parent_of)} parents but {len(acts)} actions")
        n = len(parent_of) + 1
        states = np.empty((n, self.state_size))
        if until is not None:
            states[1:] = np.nan
        states[0] = np.asarray(root_state, dtype=np.float64).reshape(self.state_size)
        levels = _levels_of(parent_of)
        order = [node for nodes in levels for node in nodes]  # level after level
        order_of = np.array(order, dtype=np.intp)
        parent_rows = np.array([parent_of[node - 1] for node in order], dtype=np.intp)
        q, bound, end = self._qpos_at, n, 0  # nodes from ``bound`` on are not needed
        for nodes in levels:
            start, end = end, end + len(nodes)
            take, put = parent_rows[start:end], order_of[start:end]
            if nodes[-1] >= bound:
                keep = [i for i, node in enumerate(nodes) if node < bound]
                if not keep:
                    break  # (a deeper node below the bound has a parent below it here)
                nodes, take, put = [nodes[i] for i in keep], take[keep], put[keep]
            stepped = self._step_rows(states[take], [acts[node - 1] for node in nodes])
            states[put] = stepped
            if until is not None:
                bound = min(bound, until(nodes, stepped, stepped[:, q : q + 2]))
        return states, states[:, q : q + 2].copy()

    def _step_rows(self, states: np.ndarray, acts: list[list[float]]) -> np.ndarray:
        """``_advance`` on every row of ``states`` [N, S] by ``acts`` (N pairs), with one
        native step for all of them. Per row, in plain floats, the episode's own functions on
        the same numbers: the kinematic move (``teleport``, which clips the action) and the
        velocity clip where a velocity is past the limit, then after the step ``_collide`` on
        a view of the qpos of each row that ``_touches``. Returns the stepped rows (a view,
        valid until the next call)."""
        n = states.shape[0]
        rows = self._rows_for(n)
        state, qpos, qvel = rows.state[:n], rows.qpos[:n], rows.qvel[:n]
        state[:] = states
        joints = rows.joints[:n].tolist()  # each row's qpos then qvel
        nq = self.model.nq
        moved, fast = [], []
        for i, (row, (a0, a1)) in enumerate(zip(joints, acts, strict=True)):
            if a0 != a0 or a1 != a1:
                raise ValueError("actions contain NaN")
            moved.append(teleport(row[0], row[1], row[2], a0, a1))
            vel = row[nq:]
            if max(vel) > VELOCITY_LIMIT or min(vel) < -VELOCITY_LIMIT:
                fast.append(i)
        qpos[:, :3] = moved
        for i in fast:
            np.clip(qvel[i], -VELOCITY_LIMIT, VELOCITY_LIMIT, out=qvel[i])
        rows.step(None if n == rows.state.shape[0] else rows.ids[:n])
        touches = self._touches
        for i, (row, q) in enumerate(zip(joints, qpos.tolist(), strict=True)):
            if touches(row[0], row[1], q):
                self._collide(qpos[i], row[0], row[1], q[0], q[1])
        return state

    def _simulate_one(self, state: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``simulate`` of one state [1, S], as the tree search calls it once per node: the
        same steps and numbers in plain floats (numpy's per-call overhead was a third of a
        search's time)."""
        a0, a1 = action.reshape(2).tolist()
        if a0 != a0 or a1 != a1:
            raise ValueError("actions contain NaN")
        sim = self._scratch
        mujoco.mj_setState(self.model, sim.data, state[0], INTEGRATION)
        self._advance(sim, a0, a1)
        out = np.empty_like(state)
        mujoco.mj_getState(self.model, sim.data, out[0], INTEGRATION)
        return out, sim.qpos[None, :2].copy()
