"""The point robot of mujoco-maze v0.2.0 in a maze of 4 x 4 wall blocks: shared machinery.

``UMaze`` (``umaze.py``) and ``PointPush`` (``pointpush.py``) are this class with a layout, a
goal and, for Point-push, two movable blocks. It is built from the facts in the
project's ``spec/environments.md`` (sections 2 to 5); no maze package is used.

The decisions behind it, with what was measured for them: docs/design-notes.md
("The point robot").
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import CoverageSpec
from etgl_plugins.envs.common import check_render_mode, env_config, render_layout

SCALE = 4.0
"""Side of a maze cell (mujoco-maze ``maze_size_scaling``)."""
HALF = SCALE / 2.0
"""Half-side of a wall cell or a movable block."""
RADIUS = 0.4
"""The robot's radius for the manual collision (``PointEnv.RADIUS``)."""
REACH = HALF + RADIUS
"""Half-side of a wall cell or block expanded by the robot radius: 2.4."""
RESTITUTION = 0.8
"""mujoco-maze ``restitution_coef``."""
VELOCITY_LIMIT = 10.0
"""Joint velocities are clipped to +- this before each physics step."""
SEGMENT_EPS = 1e-9
"""Segments are extended by this at both ends, closing corners against rounding."""
MOVE_HIGH = 1.0
TURN_HIGH = 0.25
"""The action box: movement in [-1, 1], rotation in [-0.25, 0.25] (thesis Table 5.4)."""
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION

FREE_MARKS = frozenset("ERGM")
"""Layout letters of free cells: empty, robot start, goal, movable block."""


# --------------------------------------------------------------------------- layout


@dataclass(frozen=True)
class MazeLayout:
    """A maze drawn as rows of letters, top row first (B wall, E empty, R start, G goal cell,
    M movable block). Cells are ``SCALE`` wide; the start cell R is centred on (0, 0)."""

    rows: tuple[str, ...]

    def __post_init__(self) -> None:
        widths = {len(row.split()) for row in self.rows}
        if len(widths) != 1:
            raise ValueError("every layout row needs the same number of cells")
        if sum(row.split().count("R") for row in self.rows) != 1:
            raise ValueError("a layout needs exactly one start cell R")

    @property
    def grid(self) -> list[list[str]]:
        """``grid[r][c]``: row r from the top, column c from the left."""
        return [row.split() for row in self.rows]

    def _origin(self) -> tuple[int, int]:
        for r, row in enumerate(self.grid):
            if "R" in row:
                return r, row.index("R")
        raise AssertionError("unreachable")

    def cells(self) -> list[tuple[str, float, float]]:
        """Every cell as (letter, x centre, y centre)."""
        r0, c0 = self._origin()
        out = []
        for r, row in enumerate(self.grid):
            for c, mark in enumerate(row):
                out.append((mark, SCALE * (c - c0), SCALE * (r0 - r)))
        return out

    def centres(self, marks: str) -> list[tuple[float, float]]:
        """Centres of the cells whose letter is in ``marks``, sorted by (y, x)."""
        found = [(x, y) for mark, x, y in self.cells() if mark in marks]
        return sorted(found, key=lambda p: (p[1], p[0]))

    @property
    def walls(self) -> list[tuple[float, float]]:
        return self.centres("B")

    @property
    def free(self) -> list[tuple[float, float]]:
        return self.centres("".join(sorted(FREE_MARKS)))

    @property
    def free_bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the free cells' bounding box."""
        xs = [x for x, _ in self.free]
        ys = [y for _, y in self.free]
        return min(xs) - HALF, max(xs) + HALF, min(ys) - HALF, max(ys) + HALF


def wall_segments(layout: MazeLayout) -> list[tuple[float, float, float, float]]:
    """mujoco-maze's collision segments as (x1, y1, x2, y2), before merging.

    One per wall-cell face that borders a free cell, offset ``RADIUS`` outside the face and
    spanning the expanded square's side (length ``SCALE + 2 * RADIUS``).
    """
    free = set(layout.free)
    segments = []
    for cx, cy in layout.walls:
        lo_x, hi_x, lo_y, hi_y = cx - REACH, cx + REACH, cy - REACH, cy + REACH
        for dx, dy in ((0, -1), (-1, 0), (0, 1), (1, 0)):
            if (cx + SCALE * dx, cy + SCALE * dy) not in free:
                continue
            if dy == -1:
                segments.append((lo_x, lo_y, hi_x, lo_y))
            elif dy == 1:
                segments.append((lo_x, hi_y, hi_x, hi_y))
            elif dx == -1:
                segments.append((lo_x, lo_y, lo_x, hi_y))
            else:
                segments.append((hi_x, lo_y, hi_x, hi_y))
    return segments


class _Lines:
    """Axis-aligned segments on lines ``coord = c``, merged per line, sorted by c.

    ``cs[k]`` is a line, ``spans[k]`` its disjoint intervals (lo, hi) along the other axis,
    already extended by ``SEGMENT_EPS``.
    """

    def __init__(self, segments: list[tuple[float, float, float]]) -> None:
        by_line: dict[float, list[tuple[float, float]]] = {}
        for c, lo, hi in segments:
            by_line.setdefault(c, []).append((min(lo, hi), max(lo, hi)))
        self.cs: list[float] = sorted(by_line)
        self.spans: list[tuple[tuple[float, float], ...]] = []
        for c in self.cs:
            merged: list[list[float]] = []
            for lo, hi in sorted(by_line[c]):
                if merged and lo <= merged[-1][1]:
                    merged[-1][1] = max(merged[-1][1], hi)
                else:
                    merged.append([lo, hi])
            self.spans.append(tuple((lo - SEGMENT_EPS, hi + SEGMENT_EPS) for lo, hi in merged))


class WallCollider:
    """The manual wall collision: nearest segment crossing of a move, and the reflect rule."""

    def __init__(self, layout: MazeLayout) -> None:
        raw = wall_segments(layout)
        self.segments = np.array(raw, dtype=np.float64).reshape(-1, 4)
        horizontal = [(y1, x1, x2) for x1, y1, x2, y2 in raw if y1 == y2]
        vertical = [(x1, y1, y2) for x1, y1, x2, y2 in raw if x1 == x2]
        self._h = _Lines(horizontal)  # lines y = c
        self._v = _Lines(vertical)  # lines x = c
        self._h_cs, self._v_cs = self._h.cs, self._v.cs

    def may_cross(self, ox: float, oy: float, nx: float, ny: float) -> bool:
        """Whether a line of a segment lies between the end points of old -> new. Where none
        does, ``first_hit`` tests no line and finds no crossing (the same comparisons)."""
        h, v = self._h_cs, self._v_cs
        if oy < ny:
            if bisect_left(h, oy) < bisect_right(h, ny):
                return True
        elif bisect_left(h, ny) < bisect_right(h, oy):
            return True
        if ox < nx:
            return bisect_left(v, ox) < bisect_right(v, nx)
        return bisect_left(v, nx) < bisect_right(v, ox)

    def first_hit(self, ox: float, oy: float, nx: float, ny: float) -> tuple[float, int, float]:
        """The nearest crossing of old -> new: (t, axis, c), t = 2.0 when there is none.

        ``axis`` 1: the line y = c; 0: the line x = c. The crossing point is old + t (new - old).
        A move touching a segment (an end point on it) crosses it.
        """
        best_t, best_axis, best_c = 2.0, -1, 0.0
        if ny != oy:
            h = self._h
            if oy < ny:
                i, j = bisect_left(h.cs, oy), bisect_right(h.cs, ny)
            else:
                i, j = bisect_left(h.cs, ny), bisect_right(h.cs, oy)
            if i < j:
                dy = ny - oy
                dx = nx - ox
                for k in range(i, j):
                    c = h.cs[k]
                    t = (c - oy) / dy
                    if t < best_t:
                        x = ox + t * dx
                        for lo, hi in h.spans[k]:
                            if lo <= x <= hi:
                                best_t, best_axis, best_c = t, 1, c
                                break
        if nx != ox:
            v = self._v
            if ox < nx:
                i, j = bisect_left(v.cs, ox), bisect_right(v.cs, nx)
            else:
                i, j = bisect_left(v.cs, nx), bisect_right(v.cs, ox)
            if i < j:
                dy = ny - oy
                dx = nx - ox
                for k in range(i, j):
                    c = v.cs[k]
                    t = (c - ox) / dx
                    if t < best_t:
                        y = oy + t * dy
                        for lo, hi in v.spans[k]:
                            if lo <= y <= hi:
                                best_t, best_axis, best_c = t, 0, c
                                break
        return best_t, best_axis, best_c


def reflect(
    ox: float, oy: float, nx: float, ny: float, t: float, axis: int, c: float
) -> tuple[float, float]:
    """P + RESTITUTION * (reflect(new) - P) for the crossing (t, axis, c) of old -> new."""
    if axis == 1:  # the line y = c
        px = ox + t * (nx - ox)
        return px + RESTITUTION * (nx - px), c + RESTITUTION * (c - ny)
    py = oy + t * (ny - oy)
    return c + RESTITUTION * (c - nx), py + RESTITUTION * (ny - py)


def teleport(
    x: float, y: float, heading: float, move: float, turn: float
) -> tuple[float, float, float]:
    """The kinematic move of a step: (x, y, heading) after turning by ``turn`` (the heading
    wrapped once into [-pi, pi]) and jumping ``move`` along the new heading, the action first
    clipped to the action box (a value inside it is kept as it is)."""
    move = -MOVE_HIGH if move < -MOVE_HIGH else (MOVE_HIGH if move > MOVE_HIGH else move)
    turn = -TURN_HIGH if turn < -TURN_HIGH else (TURN_HIGH if turn > TURN_HIGH else turn)
    heading += turn
    if heading < -_PI:
        heading += _TWO_PI
    elif heading > _PI:
        heading -= _TWO_PI
    return x + math.cos(heading) * move, y + math.sin(heading) * move, heading


# --------------------------------------------------------------------------- model


def build_mjcf(layout: MazeLayout, blocks: Literal["solid", "original"] | None = None) -> str:
    """The MuJoCo model of the robot in ``layout`` (mujoco-maze v0.2.0's point.xml + maze).

    ``blocks`` says how movable blocks (M cells) collide: "original" with MuJoCo contacts as in
    mujoco-maze, "solid" with none (they are moved kinematically by ``PointPush``).
    """
    movable = layout.centres("M")
    solimp = ' solimp=".995 .995 .01"' if movable else ""
    lines = [
        '<mujoco model="etgl_point_maze">',
        '  <compiler inertiafromgeom="true" angle="degree"/>',
        '  <option timestep="0.02" integrator="RK4"/>',
        "  <default>",
        '    <joint limited="false" armature="0" damping="0"/>',
        '    <geom condim="3" conaffinity="0" margin="0" friction="1 0.5 0.5"'
        f' rgba="0.8 0.6 0.4 1" density="100"{solimp}/>',
        "  </default>",
        "  <worldbody>",
        '    <geom name="floor" pos="0 0 0" size="40 40 40" type="plane" conaffinity="1"'
        ' rgba="0.8 0.9 0.8 1" condim="3"/>',
        '    <body name="torso" pos="0 0 0">',
        '      <geom name="pointbody" type="sphere" size="0.5" pos="0 0 0.5"/>',
        '      <geom name="pointarrow" type="box" size="0.5 0.1 0.1" pos="0.6 0 0.5"/>',
        '      <joint name="ballx" type="slide" axis="1 0 0" pos="0 0 0"/>',
        '      <joint name="bally" type="slide" axis="0 1 0" pos="0 0 0"/>',
        '      <joint name="rot" type="hinge" axis="0 0 1" pos="0 0 0" limited="false"/>',
        "    </body>",
    ]
    h = HALF / 2.0  # wall height 0.5 * scale, centred at half of it: z = 1, half-height 1
    for k, (x, y) in enumerate(layout.walls):
        lines.append(
            f'    <geom name="wall_{k}" pos="{x} {y} {h}" size="{HALF} {HALF} {h}" type="box"'
            ' contype="1" conaffinity="1" rgba="0.4 0.4 0.4 1"/>'
        )
    contact = (
        ' contype="1" conaffinity="1"' if blocks == "original" else ' contype="0" conaffinity="0"'
    )
    for k, (x, y) in enumerate(movable):
        lines += [
            f'    <body name="block_{k + 1}" pos="{x} {y} {h}">',
            f'      <geom name="block_{k + 1}_geom" pos="0 0 0" size="{HALF} {HALF} {h}"'
            f' type="box" mass="0.0002"{contact} rgba="0.9 0.1 0.1 1"/>',
            f'      <joint name="block_{k + 1}_x" type="slide" axis="1 0 0" pos="0 0 0"'
            ' armature="0" damping="0" margin="0.01"/>',
            f'      <joint name="block_{k + 1}_y" type="slide" axis="0 1 0" pos="0 0 0"'
            ' armature="0" damping="0" margin="0.01"/>',
            "    </body>",
        ]
    lines += [
        "  </worldbody>",
        "  <actuator>",
        '    <motor joint="ballx" ctrlrange="-1 1" ctrllimited="true"/>',
        '    <motor joint="rot" ctrlrange="-0.25 0.25" ctrllimited="true"/>',
        "  </actuator>",
        "</mujoco>",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- config


class PointMazeConfig(ConfigModel):
    """Settings shared by the point-robot mazes."""

    max_steps: int = Field(500, ge=1, description="Steps per episode before truncation.")
    goal_threshold: float = Field(
        0.6, gt=0, description="Success when the distance of (x, y) to the goal is <= this."
    )
    reset_noise: float = Field(
        0.1,
        ge=0,
        description="Reset: each robot joint position gets U(-reset_noise, reset_noise) added.",
    )
    reset_velocity_noise: float = Field(
        0.1, ge=0, description="Reset: each robot joint velocity is reset_velocity_noise * N(0, 1)."
    )


# --------------------------------------------------------------------------- environment


class _Sim:
    """One MjData with cached numpy views (the running episode's, or the scratch one)."""

    __slots__ = ("data", "qpos", "qvel")

    def __init__(self, model: mujoco.MjModel) -> None:
        self.data = mujoco.MjData(model)
        self.qpos = self.data.qpos
        self.qvel = self.data.qvel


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
            self.state = np.zeros((size, mujoco.mj_stateSize(model, _INTEGRATION)))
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
            mujoco.mj_setState(model, data, rows[i], _INTEGRATION)
            mujoco.mj_step(model, data)
            mujoco.mj_getState(model, data, rows[i], _INTEGRATION)


class PointMazeEnv(gymnasium.Env):
    """A point robot (mujoco-maze v0.2.0) in a maze of wall blocks; see the module docstring.

    Subclasses set ``LAYOUT``, ``GOAL`` and ``Config``. Observations are dicts of float32:
    ``observation`` (``_state_obs``), ``achieved_goal`` = (x, y), ``desired_goal`` = the goal.
    """

    Config: ClassVar[type[PointMazeConfig]] = PointMazeConfig
    LAYOUT: ClassVar[MazeLayout]
    GOAL: ClassVar[tuple[float, float]]
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}
    source: ClassVar[str] = "mujoco-maze v0.2.0 point robot, rebuilt"
    reversible: ClassVar[bool] = False
    SUCCESS_REWARD: ClassVar[float] = 1.0
    STEP_REWARD: ClassVar[float] = -0.001

    def __init__(
        self,
        config: PointMazeConfig | dict[str, Any] | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        config = env_config(self.Config, config, overrides)
        check_render_mode(self.metadata, render_mode)
        self.config = config
        self.render_mode = render_mode
        self.max_steps = int(config.max_steps)
        self._threshold = float(config.goal_threshold)

        layout = self.LAYOUT
        self.layout = layout
        self.xml = build_mjcf(layout, self._blocks_mode())
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self._sim = _Sim(self.model)
        self._scratch = _Sim(self.model)  # simulate() steps here, never in the episode's data
        self._rows: dict[int, StateRows] = {}  # simulate() of several states, by row count
        self.state_size = int(mujoco.mj_stateSize(self.model, _INTEGRATION))
        self._qpos_at = int(mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_TIME))
        self.walls = WallCollider(layout)
        self._wall_centres = layout.walls
        self._block_starts = layout.centres("M")
        self._init_qpos = self.model.qpos0.copy()

        self._goal = np.array(self.GOAL, dtype=np.float64)
        self._goal32 = self._goal.astype(np.float32)
        gx, gy = self._goal32.tolist()
        self._goal_xy32 = (gx, gy)

        obs_size = len(self._state_obs(self._sim))
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, shape=(obs_size,), dtype=np.float32),
                "achieved_goal": spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32),
                "desired_goal": spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32),
            }
        )
        self.action_space = spaces.Box(
            np.array([-MOVE_HIGH, -TURN_HIGH], dtype=np.float32),
            np.array([MOVE_HIGH, TURN_HIGH], dtype=np.float32),
            dtype=np.float32,
        )
        self._action_low = np.array([-MOVE_HIGH, -TURN_HIGH])
        self._action_high = np.array([MOVE_HIGH, TURN_HIGH])
        self._elapsed = 0
        self._needs_reset = True

    def __getstate__(self) -> dict[str, Any]:
        """Pickled and deep-copied without ``simulate``'s batches (a cache, made again on use:
        MuJoCo's ``Batch`` does not pickle)."""
        state = self.__dict__.copy()
        state["_rows"] = {}
        return state

    # ----------------------------------------------------------------- hooks

    def _blocks_mode(self) -> Literal["solid", "original"] | None:
        return None

    def _state_obs(self, sim: _Sim) -> list[float]:
        """The observation vector: [x, y, heading, vx, vy, omega] (Point-push adds blocks)."""
        return sim.qpos.tolist() + sim.qvel.tolist()

    def _touches(self, ox: float, oy: float, q: list[float]) -> bool:
        """Whether ``_collide`` may change the move from (ox, oy) to the qpos ``q`` (a list):
        False where it would write nothing (the common case, ruled out cheaply)."""
        return self.walls.may_cross(ox, oy, q[0], q[1])

    def _collide(self, qpos: np.ndarray, ox: float, oy: float, nx: float, ny: float) -> None:
        """Resolve the move old -> new (new is in ``qpos``) against the walls; writes ``qpos``
        (the robot's and, for Point-push, the blocks' joints)."""
        walls = self.walls
        t, axis, c = walls.first_hit(ox, oy, nx, ny)
        if t > 1.0:
            return
        px, py = reflect(ox, oy, nx, ny, t, axis, c)
        if walls.first_hit(ox, oy, px, py)[0] <= 1.0:
            px, py = ox, oy
        qpos[0] = px
        qpos[1] = py

    # ----------------------------------------------------------------- dynamics

    def _advance(self, sim: _Sim, a0: float, a1: float) -> None:
        """The step function: kinematic teleport (the action clipped), one mj_step, manual
        collision (see module)."""
        qpos = sim.qpos
        qvel = sim.qvel
        ox, oy, heading = qpos.tolist()[:3]
        x, y, heading = teleport(ox, oy, heading, a0, a1)
        qpos[2] = heading
        qpos[0] = x
        qpos[1] = y
        vel = qvel.tolist()
        if max(vel) > VELOCITY_LIMIT or min(vel) < -VELOCITY_LIMIT:
            np.clip(qvel, -VELOCITY_LIMIT, VELOCITY_LIMIT, out=qvel)
        mujoco.mj_step(self.model, sim.data)
        q = qpos.tolist()
        if self._touches(ox, oy, q):
            self._collide(qpos, ox, oy, q[0], q[1])

    @staticmethod
    def _action_floats(action: Any) -> tuple[float, float]:
        """The action as two floats, refused if not a number (``teleport`` clips it)."""
        if type(action) is np.ndarray and action.shape == (2,):
            a0, a1 = action.tolist()
        else:
            a0, a1 = np.asarray(action, dtype=np.float64).reshape(2).tolist()
        if a0 != a0 or a1 != a1:
            raise ValueError(f"action {action} is not a number")
        return a0, a1

    # ----------------------------------------------------------------- gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Robot joints at their start + U(-0.1, 0.1), velocities 0.1 N(0, 1); blocks at rest."""
        super().reset(seed=seed)
        model, sim = self.model, self._sim
        mujoco.mj_resetData(model, sim.data)
        rng = self.np_random
        noise = float(self.config.reset_noise)
        qpos = self._init_qpos + rng.uniform(-noise, noise, size=model.nq)
        qvel = float(self.config.reset_velocity_noise) * rng.standard_normal(model.nv)
        qpos[3:] = self._init_qpos[3:]  # blocks: back at the start, at rest
        qvel[3:] = 0.0
        sim.qpos[:] = qpos
        sim.qvel[:] = qvel
        mujoco.mj_forward(model, sim.data)
        self._elapsed = 0
        self._needs_reset = False
        obs = self._obs()
        return obs, {"is_success": self._success(obs["achieved_goal"])}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("Call reset() before step().")
        a0, a1 = self._action_floats(action)
        self._advance(self._sim, a0, a1)
        self._elapsed += 1
        obs = self._obs()
        success = self._success(obs["achieved_goal"])
        truncated = not success and self._elapsed >= self.max_steps
        reward = self.SUCCESS_REWARD if success else self.STEP_REWARD
        return obs, reward, success, truncated, {"is_success": success}

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current state (e.g. after ``set_state``), without a step."""
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("Call reset() before observe().")
        return self._obs()

    def _obs(self) -> dict[str, np.ndarray]:
        observation = np.array(self._state_obs(self._sim), dtype=np.float32)
        return {
            "observation": observation,
            "achieved_goal": observation[:2].copy(),
            "desired_goal": self._goal32.copy(),
        }

    def _success(self, achieved32: np.ndarray) -> bool:
        """``compute_terminated`` for one float32 achieved goal, in plain floats (same sums)."""
        ax, ay = achieved32.tolist()
        gx, gy = self._goal_xy32
        dx, dy = ax - gx, ay - gy
        return math.sqrt(dx * dx + dy * dy) <= self._threshold

    def render(self) -> np.ndarray | None:
        """``rgb_array``: a top-down matplotlib drawing (MuJoCo's renderer needs OpenGL)."""
        if self.render_mode != "rgb_array":
            return None
        return render_layout(self.plot_layout)

    def render_rgb(self, width: int = 480, height: int = 480) -> np.ndarray:
        """The current state through MuJoCo's own renderer, from above the maze ([H, W, 3]
        uint8). Needs an offscreen OpenGL backend chosen before MuJoCo is imported
        (``MUJOCO_GL=egl`` or ``osmesa``): ``etgl evaluate --video`` renders in a process of its
        own that sets it."""
        renderer = getattr(self, "_renderer", None)
        if renderer is None or (renderer.width, renderer.height) != (width, height):
            renderer = self._renderer = mujoco.Renderer(self.model, height, width)
            x_min, x_max, y_min, y_max = self.layout.free_bounds
            camera = self._camera = mujoco.MjvCamera()
            camera.lookat[:] = [(x_min + x_max) / 2, (y_min + y_max) / 2, 0.0]
            fovy = math.radians(float(self.model.vis.global_.fovy))
            extent = max(x_max - x_min, y_max - y_min) + 2 * SCALE  # the outer walls too
            camera.distance = 0.5 * extent / math.tan(fovy / 2)
            camera.elevation, camera.azimuth = -90.0, 90.0
        renderer.update_scene(self._sim.data, camera=self._camera)
        scene = renderer.scene
        for geom in scene.geoms[: scene.ngeom]:  # see-through walls: seen in perspective, a
            if geom.type == mujoco.mjtGeom.mjGEOM_BOX:  # wall's side hides a robot beside it
                geom.rgba[3] = 0.55
        if scene.ngeom < scene.maxgeom:  # the goal: MuJoCo's scene has no body for it
            gx, gy = self._goal_xy32
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom],
                int(mujoco.mjtGeom.mjGEOM_SPHERE),
                np.array([max(self._threshold, 0.3), 0.0, 0.0]),
                np.array([gx, gy, 0.5]),
                np.eye(3).ravel(),
                np.array([1.0, 0.5, 0.0, 0.9], np.float32),
            )
            scene.ngeom += 1
        return renderer.render()

    # ----------------------------------------------------------------- goals

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """Success (distance <= threshold), broadcast over leading dimensions."""
        diff = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(
            desired_goal, dtype=np.float64
        )
        return np.sqrt(np.sum(diff * diff, axis=-1)) <= self._threshold

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """+1 where the achieved goal is within the threshold of the desired one, else -0.001."""
        success = self.compute_terminated(achieved_goal, desired_goal, info)
        return np.where(success, np.float32(self.SUCCESS_REWARD), np.float32(self.STEP_REWARD))

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """Never from the goals alone (the time limit lives in ``step``)."""
        shape = np.broadcast_shapes(np.shape(achieved_goal), np.shape(desired_goal))[:-1]
        return np.zeros(shape, dtype=bool)

    # ----------------------------------------------------------------- model access

    def get_state(self) -> np.ndarray:
        """The running episode's full ``mjSTATE_INTEGRATION`` state (float64 copy).

        It holds qpos (robot and block joints), qvel, the solver's warm start, time and the
        (unused) controls and applied forces: everything the next step depends on.
        """
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("Call reset() before get_state().")
        state = np.empty(self.state_size, dtype=np.float64)
        mujoco.mj_getState(self.model, self._sim.data, state, _INTEGRATION)
        return state

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from ``get_state``/``simulate`` (the step counter is untouched)."""
        state = np.ascontiguousarray(state, dtype=np.float64).reshape(-1)
        if state.shape[0] != self.state_size:
            raise ValueError(f"a state has {self.state_size} numbers, got {state.shape[0]}")
        if not np.all(np.isfinite(state)):
            raise ValueError("state has non-finite entries")
        mujoco.mj_setState(self.model, self._sim.data, state, _INTEGRATION)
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
        error = math.remainder(math.atan2(dy, dx) - heading, _TWO_PI)
        if abs(error) > _PI / 2:  # cheaper to back up: align the reverse heading
            error = math.remainder(error - _PI, _TWO_PI)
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
        mujoco.mj_setState(self.model, sim.data, state[0], _INTEGRATION)
        self._advance(sim, a0, a1)
        out = np.empty_like(state)
        mujoco.mj_getState(self.model, sim.data, out[0], _INTEGRATION)
        return out, sim.qpos[None, :2].copy()

    # ----------------------------------------------------------------- coverage & drawing

    def coverage_spec(self) -> CoverageSpec:
        """0.5 x 0.5 cells over the free cells' bounding box; free where the maze cell is.

        Cells along walls count as reachable although the robot's centre stays 0.4 from a
        face (spec section 6); movable-block cells count as free.
        """
        cell = 0.5
        x_min, x_max, y_min, y_max = self.layout.free_bounds
        nx, ny = round((x_max - x_min) / cell), round((y_max - y_min) / cell)
        free_cells = set(self.layout.free)
        free = np.zeros((nx, ny), dtype=bool)
        for i in range(nx):
            cx = x_min + (i + 0.5) * cell
            mx = SCALE * round(cx / SCALE)
            for j in range(ny):
                cy = y_min + (j + 0.5) * cell
                free[i, j] = (mx, SCALE * round(cy / SCALE)) in free_cells
        return CoverageSpec(bounds=(x_min, x_max, y_min, y_max), cell=cell, free=free)

    @property
    def block_starts(self) -> list[tuple[float, float]]:
        """The movable blocks' starting centres (block k's joints hold its offset from them)."""
        return list(self._block_starts)

    def block_positions(self) -> list[tuple[float, float]]:
        """Current (x, y) of the movable blocks (empty without blocks)."""
        qpos = self._sim.qpos
        return [
            (x + qpos.item(3 + 2 * k), y + qpos.item(4 + 2 * k))
            for k, (x, y) in enumerate(self._block_starts)
        ]

    def plot_layout(self, ax: Any, *, show_robot: bool = True) -> Any:
        """Draw walls, blocks (current positions), start, goal and the robot on ``ax``."""
        from matplotlib.collections import PatchCollection
        from matplotlib.patches import Circle, Rectangle

        walls = [Rectangle((x - HALF, y - HALF), SCALE, SCALE) for x, y in self._wall_centres]
        ax.add_collection(PatchCollection(walls, facecolor="0.4", edgecolor="0.3"))
        for x, y in self.block_positions():
            ax.add_patch(
                Rectangle((x - HALF, y - HALF), SCALE, SCALE, facecolor="tab:red", alpha=0.8)
            )
        ax.plot(0.0, 0.0, "s", color="tab:green", markersize=6, label="start")
        gx, gy = self._goal.tolist()
        ax.add_patch(Circle((gx, gy), self._threshold, color="tab:orange", alpha=0.5))
        ax.plot(gx, gy, "*", color="tab:orange", markersize=10, label="goal")
        if show_robot and not self._needs_reset:
            x, y, heading = self._sim.qpos[:3].tolist()
            ax.add_patch(Circle((x, y), 0.5, color="tab:blue"))
            ax.plot(
                [x, x + 1.1 * math.cos(heading)],
                [y, y + 1.1 * math.sin(heading)],
                color="tab:blue",
                linewidth=2,
            )
        xs = [x for _, x, _ in self.layout.cells()]
        ys = [y for _, _, y in self.layout.cells()]
        ax.set_xlim(min(xs) - HALF, max(xs) + HALF)
        ax.set_ylim(min(ys) - HALF, max(ys) + HALF)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        return ax
