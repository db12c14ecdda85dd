"""Wall-maze: Trott et al.'s (2019) 10 x 10 "square_large" maze, rebuilt without its leaks.

Geometry. Unit cells are centred on the integer points (x, y), x, y in {0..9}; the maze spans
[-0.5, 9.5]^2. Walls are unit segments on the half-integer cell borders (121 of them, border
included; the maze is a perfect maze, a spanning tree of the 100 cells). The layout is
``LAYOUT`` below, a copy of the project's ``spec/wallmaze.txt``.

Task. The point starts at (0.1470, 0.4662) and must come within 0.15 of (8.8503, 9.1610),
22 cell moves away, within 100 steps. Reward +10 on the step that reaches the goal, -1 on every
other one; ``terminated`` = success, ``truncated`` = time limit. An action is a displacement
(dx, dy) in [-0.95, 0.95]^2; out-of-range actions are clipped to the box.

Dynamics (a displacement with sliding along walls). Since |dx|, |dy| < 1 a move crosses at
most one vertical and one horizontal grid line. Each crossing gets the fraction r in (0, 1] of
the move at which it happens (a move that ends exactly on a line crosses it, r = 1). The
crossings are taken in order of r (a tie, i.e. a move through a lattice corner, takes the
vertical line first); each is tested against the wall on that line bordering the cell the point
is in at that moment, so after an open crossing the next one is tested from the new cell. The
first blocking crossing is a wall contact: the point moves to the crossing point, is pushed back
off the wall by rho ~ U[0, 0.01) along the blocked axis, and goes on with the remaining motion
projected on the wall (perpendicular part dropped, parallel part scaled by 1 - r). At most
``max_wall_contacts`` (3) contacts are resolved per step; a further blocking crossing stops the
point at the wall, on its own side. (A contact leaves a motion along one axis only, so in
practice a step has at most two contacts and the limit of 3 never binds.)

The simulator tracks the cell of the point explicitly and keeps the point strictly inside it:
at least ``MARGIN`` = 2**-18 (about 3.8e-6) from every cell border. So the point never rests on
a half-integer line (where rounding would put it in the cell behind a wall), not even after its
cast to the float32 observation, and it never leaves the maze (the border is walls).

Model access. The state is the position [x, y] (float64). ``simulate`` steps a batch of states
with the caller's generator and never touches the running episode; ``step`` is ``simulate`` on
a batch of one with ``self.np_random``, so from ``get_state()`` and the same generator state the
two reach exactly the same position. A batch of one runs ``move_point`` (plain Python floats,
~10x faster than numpy on one row), a larger batch ``move_points`` (numpy, vectorised over the
rows); the two perform the same floating-point operations and the tests check that they agree
bit for bit.

Deviations from the original (salesforce/sibling-rivalry ``maze_env``):

- The original tested every crossing against the cell at 0.999 r along the whole move, so a
  move through a closed corner could slip diagonally through it; here crossings are tested in
  order from the cell the point is in at that moment. The original also let points rest on a
  wall line and, rarely, leave the maze (24 of ~71,000 episode ends lay outside). Here the
  point never passes a wall and never leaves [-0.5, 9.5]^2.
- The push-back is at least ``MARGIN`` (rho < MARGIN happens with probability 4e-4; the point
  is then MARGIN from the wall instead of rho), and any point ending within ``MARGIN`` of a cell
  border is moved to ``MARGIN`` from it, on the side of the cell it is in.
- The push-back noise comes from ``self.np_random`` (seeded by ``reset(seed=...)``) in real
  steps and from the caller's generator in ``simulate``; both run the same code.

Variants: ``WallMazeS1`` removes 11 interior walls (shortest path 18 moves), ``WallMazeS2``
starts at (6, 3), 9 cell moves from the goal.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from pydantic import Field, field_validator

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import CoverageSpec
from etgl_plugins.envs.common import check_render_mode, env_config, render_layout

LAYOUT = """\
+---+---+---+---+---+---+---+---+---+---+
|   |                           |     G |   y=9
+   +---+   +---+---+---+---+---+   +   +
|       |   |       |       |       |   |   y=8
+---+   +   +   +---+   +---+   +---+---+
|   |       |       |       |   |       |   y=7
+   +---+   +   +---+---+   +   +   +---+
|       |   |   |   |   |   |       |   |   y=6
+---+   +   +   +   +   +   +   +---+   +
|   |       |       |       |       |   |   y=5
+   +   +---+   +---+---+   +   +---+   +
|                       |   |           |   y=4
+---+   +---+---+---+   +   +   +---+   +
|   |   |   |   |   |   |       |   |   |   y=3
+   +   +   +   +   +---+   +---+   +---+
|           |   |       |               |   y=2
+   +   +---+   +   +---+---+   +---+---+
|   |   |               |       |       |   y=1
+   +---+   +   +---+   +   +---+   +   +
| S         |       |               |   |   y=0
+---+---+---+---+---+---+---+---+---+---+
"""
"""The maze as drawn in ``spec/wallmaze.txt``: each ``---`` or ``|`` is one unit wall, the top
line is y = 9.5, the cell rows run y = 9 (top) down to y = 0; S = start cell, G = goal cell."""

SIZE = 10
"""Cells per side."""
LOW, HIGH = -0.5, SIZE - 0.5
"""The maze box [LOW, HIGH]^2."""
MAX_ACTION = 0.95
"""Actions are displacements in [-MAX_ACTION, MAX_ACTION]^2."""
PUSH_BACK = 0.01
"""The push-back off a wall is rho ~ U[0, PUSH_BACK)."""
MARGIN = 2.0**-18
"""A point keeps at least this distance from every cell border (>= 2 float32 ulps in the box)."""

Segment = tuple[tuple[float, float], tuple[float, float]]
"""A unit wall as ((x_min, x_max), (y_min, y_max))."""
Cell = tuple[int, int]

S1_REMOVED_WALLS: frozenset[Segment] = frozenset(
    {
        ((4.5, 5.5), (6.5, 6.5)),
        ((4.5, 5.5), (4.5, 4.5)),
        ((8.5, 9.5), (2.5, 2.5)),
        ((3.5, 3.5), (2.5, 3.5)),
        ((3.5, 4.5), (4.5, 4.5)),
        ((5.5, 6.5), (8.5, 8.5)),
        ((7.5, 7.5), (2.5, 3.5)),
        ((6.5, 6.5), (5.5, 6.5)),
        ((3.5, 4.5), (3.5, 3.5)),
        ((6.5, 6.5), (6.5, 7.5)),
        ((8.5, 8.5), (5.5, 6.5)),
    }
)
"""The 11 interior walls ``wallmaze-s1`` removes (spec decision; the border stays closed)."""


# --------------------------------------------------------------------------- layout


def parse_layout(text: str) -> tuple[np.ndarray, np.ndarray, Cell, Cell]:
    """Parse an ASCII maze into wall tables and the start and goal cells.

    Returns ``(vwall, hwall, start_cell, goal_cell)``: ``vwall[k, j]`` (shape [11, 10]) says
    whether the vertical line x = k - 0.5 is a wall beside cell row y = j; ``hwall[i, k]``
    (shape [10, 11]) whether the horizontal line y = k - 0.5 is a wall above cell column x = i.
    """
    lines = [line for line in text.splitlines() if line.strip()]
    if len(lines) != 2 * SIZE + 1:
        raise ValueError(f"a maze has {2 * SIZE + 1} text lines, got {len(lines)}")
    width = 4 * SIZE + 1
    vwall = np.zeros((SIZE + 1, SIZE), dtype=bool)
    hwall = np.zeros((SIZE, SIZE + 1), dtype=bool)
    cells: dict[str, Cell] = {}
    for n, raw in enumerate(lines):
        line = raw[:width].ljust(width)
        if n % 2 == 0:  # a horizontal grid line, y = 9.5 - n / 2
            k = SIZE - n // 2
            for i in range(SIZE):
                segment = line[4 * i + 1 : 4 * i + 4]
                if segment not in ("---", "   "):
                    raise ValueError(f"line {n + 1}: bad horizontal segment {segment!r}")
                hwall[i, k] = segment == "---"
        else:  # a row of cells, y = 9 - (n - 1) / 2
            j = SIZE - 1 - n // 2
            for k in range(SIZE + 1):
                mark = line[4 * k]
                if mark not in "| ":
                    raise ValueError(f"line {n + 1}: bad vertical segment {mark!r}")
                vwall[k, j] = mark == "|"
            for i in range(SIZE):
                for letter in line[4 * i + 1 : 4 * i + 4].strip():
                    cells[letter] = (i, j)
    if "S" not in cells or "G" not in cells:
        raise ValueError("the maze needs a start cell S and a goal cell G")
    return vwall, hwall, cells["S"], cells["G"]


def wall_segments(vwall: np.ndarray, hwall: np.ndarray) -> frozenset[Segment]:
    """The walls of the tables as unit segments ((x_min, x_max), (y_min, y_max))."""
    segments: set[Segment] = set()
    for k, j in zip(*np.nonzero(vwall), strict=True):
        x, y = float(k) - 0.5, float(j)
        segments.add(((x, x), (y - 0.5, y + 0.5)))
    for i, k in zip(*np.nonzero(hwall), strict=True):
        x, y = float(i), float(k) - 0.5
        segments.add(((x - 0.5, x + 0.5), (y, y)))
    return frozenset(segments)


def remove_walls(vwall: np.ndarray, hwall: np.ndarray, walls: frozenset[Segment]) -> None:
    """Open the given unit walls in the tables (in place); each must be a wall there."""
    for (x0, x1), (y0, y1) in sorted(walls):
        if x0 == x1 and y1 - y0 == 1.0:
            table, index = vwall, (round(x0 + 0.5), round(y0 + 0.5))
        elif y0 == y1 and x1 - x0 == 1.0:
            table, index = hwall, (round(x0 + 0.5), round(y0 + 0.5))
        else:
            raise ValueError(f"not a unit wall: {((x0, x1), (y0, y1))}")
        if not table[index]:
            raise ValueError(f"no wall to remove at {((x0, x1), (y0, y1))}")
        table[index] = False


# --------------------------------------------------------------------------- dynamics


_PAD = SIZE + 2
"""Side of the padded cell grid the wall table is indexed by."""
_SIDES = 6
"""Table entries per cell, indexed by axis and direction s: 1 + s (x) and 4 + s (y)."""
_FLAT = np.array([_SIDES * _PAD, _SIDES], dtype=np.float64)
_FLAT_OFF = float(_SIDES * (_PAD + 1))
"""Cell (i, j) -> (i, j) @ _FLAT + _FLAT_OFF = 6 * ((i + 1) * _PAD + j + 1) in the wall table."""
_SIDE_BASE = np.array([1.0, 4.0])
_SHIFT = np.array([_SIDES, _SIDES * _PAD], dtype=np.float64)
"""Index shift for a cell step in y (for the x-wall lookup) and in x (for the y-wall lookup)."""
_LO = -0.5 + MARGIN
_HI = 0.5 - MARGIN
"""A point in cell i keeps its coordinate in [i + _LO, i + _HI]."""


def wall_table(vwall: np.ndarray, hwall: np.ndarray) -> np.ndarray:
    """Flat table of the walls around each cell of the padded grid (see ``move_points``).

    Entry ``6 * ((i + 1) * 12 + (j + 1)) + k`` says whether cell (i, j) has a wall on side
    k = 1 + s (x direction s = -1, +1) or k = 4 + s (y direction s); k = 1, 4 (no motion) are
    False. Cells outside the maze are walled on every side; they are looked up only for
    crossings that never happen.
    """
    table = np.ones((_PAD, _PAD, _SIDES), dtype=bool)
    table[:, :, [1, 4]] = False
    table[1:-1, 1:-1, 2] = vwall[1:, :]
    table[1:-1, 1:-1, 0] = vwall[:-1, :]
    table[1:-1, 1:-1, 5] = hwall[:, 1:]
    table[1:-1, 1:-1, 3] = hwall[:, :-1]
    table = table.ravel()
    table.flags.writeable = False
    return table


def move_points(
    pos: np.ndarray,
    delta: np.ndarray,
    rng: np.random.Generator,
    table: np.ndarray,
    max_contacts: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Move points ``pos`` [N, 2] by displacements ``delta`` [N, 2] (|component| < 1).

    The vectorised dynamics. ``table`` is ``wall_table(...)``; the points must lie strictly
    inside their cells. Returns the new positions [N, 2] and the wall contacts per point [N].
    The rows are independent except that the push-back draws come from one stream: each
    contact round in which some row touches a wall draws N numbers (``rng.random((N, 1))``).

    Each round (at most ``max_contacts + 1``) handles the crossings of the motion left: the
    grid line ahead on each axis is crossed when the end point reaches it; the crossing with
    the smaller fraction r comes first (x on a tie) and is tested against the wall of the
    current cell, the other one against the wall of the cell the first one entered, if open.
    ``move_point`` is the same computation for one point, operation for operation.
    """
    n = pos.shape[0]
    cell = np.rint(pos)  # integers, kept as floats
    contacts = np.zeros(n, dtype=np.intp)
    for round_ in range(max_contacts + 1):
        s = np.sign(delta)
        end = pos + delta
        line = cell + 0.5 * s  # the grid line ahead on each axis
        crossed = ((end - line) * s >= 0.0) & (s != 0.0)
        if not np.count_nonzero(crossed):
            pos = end
            break
        r = np.divide(line - pos, delta, out=np.full((n, 2), 2.0), where=crossed)
        np.minimum(r, 1.0, out=r, where=crossed)
        other_first = np.empty((n, 2), dtype=bool)  # the other axis' crossing comes first
        np.less(r[:, 1], r[:, 0], out=other_first[:, 0])
        np.less_equal(r[:, 0], r[:, 1], out=other_first[:, 1])
        index = (cell @ _FLAT + _FLAT_OFF)[:, None] + (s + _SIDE_BASE)
        wall0 = table[index.astype(np.intp)]  # walls ahead from the current cell
        # ... and from the cell the other axis' crossing enters
        wall1 = table[(index + s[:, ::-1] * _SHIFT).astype(np.intp)]
        hit = crossed & np.where(other_first, ~wall0[:, ::-1] & wall1, wall0)
        # an open crossing counts unless a contact on the other axis came first
        cell += (crossed & ~(hit | (hit[:, ::-1] & other_first))) * s
        if not np.count_nonzero(hit):
            pos = end
            break
        frac = np.where(hit, r, 1.0)
        frac = np.minimum(frac[:, :1], frac[:, 1:])  # r of the contact; 1 without one
        new = pos + frac * delta
        if round_ == max_contacts:  # out of contacts: stop at the wall, on this side
            pos = np.where(hit, line, new)
            break
        rho = PUSH_BACK * rng.random((n, 1))
        pos = np.where(hit, line - s * rho, new)
        delta = np.where(hit, 0.0, (1.0 - frac) * delta)
        contacts += hit[:, 0] | hit[:, 1]
        pos = np.minimum(np.maximum(pos, cell + _LO), cell + _HI)
    return np.minimum(np.maximum(pos, cell + _LO), cell + _HI), contacts


def _walls_hit(
    table: list[bool], ix: int, iy: int, stx: int, sty: int, cx: bool, cy: bool, y_first: bool
) -> tuple[bool, bool]:
    """Whether a move from cell (ix, iy) that crosses its x side (``cx``) and/or y side
    (``cy``), the y side first where ``y_first``, is stopped by a wall on the x and the y side."""
    index = _SIDES * ((ix + 1) * _PAD + iy + 1)
    if y_first:
        wy0 = table[index + 4 + sty]
        return cx and not wy0 and table[index + _SIDES * sty + 1 + stx], cy and wy0
    wx0 = table[index + 1 + stx]
    return cx and wx0, cy and not wx0 and table[index + _SIDES * _PAD * stx + 4 + sty]


def move_point(
    x: float,
    y: float,
    dx: float,
    dy: float,
    rng: np.random.Generator,
    table: list[bool],
    max_contacts: int,
) -> tuple[float, float, int]:
    """``move_points`` for one point in plain floats, with the same floating-point operations.

    ``table`` is ``wall_table(...).tolist()``. A batch of one draws the same numbers from
    ``rng`` (``rng.random()`` per contact), so the two agree exactly (the tests check it).
    """
    ix, iy = round(x), round(y)  # round half to even, like np.rint
    contacts = 0
    for round_ in range(max_contacts + 1):
        sx = 1.0 if dx > 0.0 else (-1.0 if dx < 0.0 else 0.0)
        sy = 1.0 if dy > 0.0 else (-1.0 if dy < 0.0 else 0.0)
        ex, ey = x + dx, y + dy
        lx, ly = ix + 0.5 * sx, iy + 0.5 * sy
        cx = sx != 0.0 and (ex - lx) * sx >= 0.0
        cy = sy != 0.0 and (ey - ly) * sy >= 0.0
        if not (cx or cy):
            x, y = ex, ey
            break
        rx = min((lx - x) / dx, 1.0) if cx else 2.0
        ry = min((ly - y) / dy, 1.0) if cy else 2.0
        y_first = ry < rx
        stx = int(sx)
        sty = int(sy)
        hit_x, hit_y = _walls_hit(table, ix, iy, stx, sty, cx, cy, y_first)
        if cx and not (hit_x or (hit_y and y_first)):
            ix += stx
        if cy and not (hit_y or (hit_x and not y_first)):
            iy += sty
        if not (hit_x or hit_y):
            x, y = ex, ey
            break
        frac = rx if hit_x else ry
        nx, ny = x + frac * dx, y + frac * dy
        if round_ == max_contacts:
            x, y = (lx, ny) if hit_x else (nx, ly)
            break
        rho = PUSH_BACK * rng.random()
        if hit_x:
            x, y, dx, dy = lx - sx * rho, ny, 0.0, (1.0 - frac) * dy
        else:
            x, y, dx, dy = nx, ly - sy * rho, (1.0 - frac) * dx, 0.0
        contacts += 1
        x = min(max(x, ix + _LO), ix + _HI)
        y = min(max(y, iy + _LO), iy + _HI)
    x = min(max(x, ix + _LO), ix + _HI)
    y = min(max(y, iy + _LO), iy + _HI)
    return x, y, contacts


# --------------------------------------------------------------------------- config


def _on_line(v: float) -> bool:
    """Whether ``v`` is a half-integer (a cell border)."""
    return v - np.floor(v) == 0.5


def _check_point(value: tuple[float, float], name: str) -> tuple[float, float]:
    for v in value:
        if not (LOW < v < HIGH):
            raise ValueError(f"{name} {value} lies outside the maze ({LOW}, {HIGH})^2")
    return value


class WallMazeConfig(ConfigModel):
    """Settings of the Wall-maze."""

    max_steps: int = Field(100, ge=1, description="Steps per episode before truncation.")
    start: tuple[float, float] = Field(
        (0.1470, 0.4662),
        strict=False,
        description="Start position (x, y); not on a half-integer line.",
    )
    goal: tuple[float, float] = Field(
        (8.8503, 9.1610), strict=False, description="Goal position (x, y)."
    )
    goal_threshold: float = Field(
        0.15, gt=0, description="Success when the Euclidean distance to the goal is <= this."
    )
    max_wall_contacts: int = Field(
        3, ge=0, description="Wall contacts (push back and slide) resolved per step at most."
    )

    @field_validator("start")
    @classmethod
    def _start_inside(cls, value: tuple[float, float]) -> tuple[float, float]:
        _check_point(value, "start")
        if any(_on_line(v) for v in value):
            raise ValueError(f"start {value} lies on a cell border (a half-integer line)")
        return value

    @field_validator("goal")
    @classmethod
    def _goal_inside(cls, value: tuple[float, float]) -> tuple[float, float]:
        return _check_point(value, "goal")


class WallMazeS1Config(WallMazeConfig):
    """Settings of the Wall-maze with 11 walls removed (same defaults as the Wall-maze)."""


class WallMazeS2Config(WallMazeConfig):
    """Settings of the Wall-maze started at (6, 3)."""

    start: tuple[float, float] = Field(
        (6.0, 3.0), strict=False, description="Start position (x, y); not on a half-integer line."
    )


# --------------------------------------------------------------------------- environment


class WallMaze(gymnasium.Env):
    """Wall-maze (Trott et al. 2019): a point slides along the walls of a 10x10 maze to a goal.

    A goal-conditioned Gymnasium env with a perfect, vectorised model (``get_state``,
    ``set_state``, ``simulate``), reversible moves and coverage data; see the module docstring.
    """

    Config: ClassVar[type[WallMazeConfig]] = WallMazeConfig
    # Coverage (thesis 5.3): visits for a cell to count as visited (Table 5.5; S1, S2 too).
    coverage_threshold: ClassVar[int] = 1000
    coverage_threshold_source: ClassVar[str] = "thesis Table 5.5"
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    source: ClassVar[str] = "Trott et al. 2019 square_large (sibling-rivalry); etgl leak-free"
    reversible: ClassVar[bool] = True
    removed_walls: ClassVar[frozenset[Segment]] = frozenset()
    """Walls of ``LAYOUT`` this variant opens."""

    def __init__(
        self,
        config: WallMazeConfig | dict[str, Any] | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        config = env_config(self.Config, config, overrides)
        check_render_mode(self.metadata, render_mode)
        self.config = config
        self.render_mode = render_mode

        vwall, hwall, self.start_cell, self.goal_cell = parse_layout(LAYOUT)
        remove_walls(vwall, hwall, self.removed_walls)
        self.vwall, self.hwall = vwall, hwall
        vwall.flags.writeable = False
        hwall.flags.writeable = False
        self.walls: frozenset[Segment] = wall_segments(vwall, hwall)
        self._table = wall_table(vwall, hwall)
        self._table_list: list[bool] = self._table.tolist()

        self._start = np.array(config.start, dtype=np.float64)
        self._goal = np.array(config.goal, dtype=np.float64)
        self._goal32 = self._goal.astype(np.float32)
        self._threshold = float(config.goal_threshold)
        self._max_steps = int(config.max_steps)
        self._max_contacts = int(config.max_wall_contacts)

        box = spaces.Box(LOW, HIGH, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = spaces.Box(-MAX_ACTION, MAX_ACTION, shape=(2,), dtype=np.float32)

        self._pos: np.ndarray | None = None
        self._steps = 0

    # ----------------------------------------------------------------- gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self._pos = self._start.copy()
        self._steps = 0
        return self._obs(), {"is_success": False}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._pos is None:
            raise gymnasium.error.ResetNeeded("Call reset() before step().")
        pos, contacts = self._advance(self._pos[None], action, self.np_random)
        self._pos = pos[0]
        self._steps += 1
        obs = self._obs()
        success = bool(self.compute_terminated(obs["achieved_goal"], obs["desired_goal"], None))
        truncated = not success and self._steps >= self._max_steps
        info = {"is_success": success, "wall_contacts": int(contacts[0])}
        return obs, (10.0 if success else -1.0), success, truncated, info

    def _obs(self) -> dict[str, np.ndarray]:
        assert self._pos is not None
        pos32 = self._pos.astype(np.float32)
        return {
            "observation": pos32,
            "achieved_goal": pos32.copy(),
            "desired_goal": self._goal32.copy(),
        }

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None

        def draw(ax: Any) -> None:
            self.plot_layout(ax)
            if self._pos is not None:
                ax.plot(*self._pos, "o", color="tab:blue", markersize=6)

        return render_layout(draw)

    # ----------------------------------------------------------------- goals

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """+10 where the achieved goal is within the threshold of the desired one, else -1."""
        success = self.compute_terminated(achieved_goal, desired_goal, info)
        return np.where(success, np.float32(10.0), np.float32(-1.0))

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """Success (distance <= threshold), broadcast over leading dimensions."""
        diff = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(
            desired_goal, dtype=np.float64
        )
        return np.sqrt(np.sum(diff * diff, axis=-1)) <= self._threshold

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """Never from the goals alone (the time limit lives in ``step``)."""
        shape = np.broadcast_shapes(np.shape(achieved_goal), np.shape(desired_goal))[:-1]
        return np.zeros(shape, dtype=bool)

    # ----------------------------------------------------------------- model access

    def get_state(self) -> np.ndarray:
        """The running episode's simulator state, a float64 copy of [x, y]."""
        if self._pos is None:
            raise gymnasium.error.ResetNeeded("Call reset() before get_state().")
        return self._pos.copy()

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from ``get_state``/``simulate`` (the step counter is untouched)."""
        pos = np.array(state, dtype=np.float64).reshape(2)
        if not np.all((pos > LOW) & (pos < HIGH)):
            raise ValueError(f"state {pos} lies outside the maze")
        if any(_on_line(float(v)) for v in pos):
            raise ValueError(f"state {pos} lies on a cell border (a half-integer line)")
        self._pos = pos

    def action_towards(self, state: np.ndarray, target_state: np.ndarray) -> np.ndarray:
        """One action that moves the point from ``state`` towards ``target_state``.

        Real-time trees walk back along the tree with it: the displacement, clipped to the
        action box. A wall may stop the point short; the caller steers again from where it
        really is.
        """
        diff = np.asarray(target_state, np.float64)[:2] - np.asarray(state, np.float64)[:2]
        return np.clip(diff, -MAX_ACTION, MAX_ACTION).astype(np.float32)

    def simulate(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Step a batch of states [N, 2] by actions [N, 2] without touching the episode.

        States must be ones this env produced (inside the maze, off the cell borders).
        Returns ``(next_states, achieved_goals)``, both float64 [N, 2]. The push-back noise
        draws from ``rng``. ``step`` runs exactly this on a batch of one with ``np_random``.
        """
        nxt, _ = self._advance(states, actions, rng)
        return nxt, nxt.copy()

    def _advance(
        self, states: Any, actions: Any, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """The dynamics behind ``step`` and ``simulate``: clip the actions, move the points.

        A batch of one runs ``move_point`` (plain floats, ~10x faster than numpy on one row),
        larger batches ``move_points``; the two perform the same floating-point operations and
        draw the same numbers from ``rng`` for a batch of one.
        """
        pos = np.asarray(states, dtype=np.float64).reshape(-1, 2)
        act = np.asarray(actions, dtype=np.float64).reshape(-1, 2)
        if pos.shape != act.shape:
            raise ValueError(f"{len(pos)} states but {len(act)} actions")
        if len(pos) == 1:
            (x, y), (dx, dy) = pos[0].tolist(), act[0].tolist()
            if not (math.isfinite(dx) and math.isfinite(dy)):
                raise ValueError(f"actions must be finite, got {act[0]}")
            dx = min(max(dx, -MAX_ACTION), MAX_ACTION)
            dy = min(max(dy, -MAX_ACTION), MAX_ACTION)
            x, y, contacts = move_point(x, y, dx, dy, rng, self._table_list, self._max_contacts)
            return np.array([[x, y]]), np.array([contacts], dtype=np.intp)
        if not np.isfinite(act).all():
            raise ValueError("actions must be finite")
        delta = np.minimum(np.maximum(act, -MAX_ACTION), MAX_ACTION)
        return move_points(pos, delta, rng, self._table, self._max_contacts)

    # ----------------------------------------------------------------- coverage

    def coverage_spec(self) -> CoverageSpec:
        """0.5 x 0.5 cells over the maze box; walls are lines, so every cell is reachable."""
        n = round((HIGH - LOW) / 0.5)
        return CoverageSpec(
            bounds=(LOW, HIGH, LOW, HIGH), cell=0.5, free=np.ones((n, n), dtype=bool)
        )

    # ----------------------------------------------------------------- layout helpers

    @staticmethod
    def cell_of(xy: Any) -> Any:
        """The cell (i, j) a position lies in (by rounding); batched input gives an int array."""
        arr = np.asarray(xy, dtype=np.float64)
        cells = np.rint(arr).astype(np.int64)
        if arr.ndim == 1:
            return int(cells[0]), int(cells[1])
        return cells

    def is_open(self, cell: Cell, other: Cell) -> bool:
        """Whether two 4-neighbouring cells are joined (no wall between them)."""
        (i, j), (p, q) = cell, other
        if abs(i - p) + abs(j - q) != 1:
            raise ValueError(f"cells {cell} and {other} are not neighbours")
        if i != p:
            return not bool(self.vwall[max(i, p), j])
        return not bool(self.hwall[i, max(j, q)])

    def neighbours(self, cell: Cell) -> list[Cell]:
        """The cells one open move from ``cell``."""
        i, j = cell
        out = []
        for p, q in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= p < SIZE and 0 <= q < SIZE and self.is_open(cell, (p, q)):
                out.append((p, q))
        return out

    def cell_distances(self, start_cell: Cell) -> np.ndarray:
        """BFS cell moves from ``start_cell`` to every cell ([10, 10], -1 where unreachable)."""
        dist = np.full((SIZE, SIZE), -1, dtype=np.int64)
        start = (int(start_cell[0]), int(start_cell[1]))
        dist[start] = 0
        queue = deque([start])
        while queue:
            cell = queue.popleft()
            for other in self.neighbours(cell):
                if dist[other] < 0:
                    dist[other] = dist[cell] + 1
                    queue.append(other)
        return dist

    def shortest_path_moves(self, start_cell: Cell, goal_cell: Cell) -> int:
        """Fewest cell moves from ``start_cell`` to ``goal_cell`` through open walls."""
        moves = int(self.cell_distances(start_cell)[tuple(goal_cell)])
        if moves < 0:
            raise ValueError(f"cell {goal_cell} cannot be reached from {start_cell}")
        return moves

    def plot_layout(self, ax: Any, *, show_start: bool = True, show_goal: bool = True) -> Any:
        """Draw the walls (and start, goal with its success circle) on a matplotlib axes."""
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Circle

        segments = [((x0, y0), (x1, y1)) for (x0, x1), (y0, y1) in sorted(self.walls)]
        ax.add_collection(LineCollection(segments, colors="black", linewidths=2))
        if show_start:
            ax.plot(*self._start, "s", color="tab:green", markersize=6, label="start")
        if show_goal:
            ax.add_patch(Circle(tuple(self._goal), self._threshold, color="tab:red", alpha=0.4))
            ax.plot(*self._goal, "*", color="tab:red", markersize=9, label="goal")
        ax.set_xlim(LOW - 0.1, HIGH + 0.1)
        ax.set_ylim(LOW - 0.1, HIGH + 0.1)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        return ax


class WallMazeS1(WallMaze):
    """Wall-maze s1: the Wall-maze with 11 interior walls removed (shortest path 18 moves)."""

    Config: ClassVar[type[WallMazeConfig]] = WallMazeS1Config
    source: ClassVar[str] = (
        "ETGL thesis 5.2 simplified Wall-maze (11 walls removed, etgl's choice); etgl leak-free"
    )
    removed_walls: ClassVar[frozenset[Segment]] = S1_REMOVED_WALLS


class WallMazeS2(WallMaze):
    """Wall-maze s2: the Wall-maze started at (6, 3), 9 cell moves from the goal."""

    Config: ClassVar[type[WallMazeConfig]] = WallMazeS2Config
    source: ClassVar[str] = (
        "ETGL authors' code (UAI submission) Wall-maze started at (6, 3); etgl leak-free"
    )
