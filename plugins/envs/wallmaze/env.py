"""``WallMaze`` and its variants s1 and s2: the Wall-maze as a Gymnasium goal env.

Task. The point starts at (0.1470, 0.4662) and must come within 0.15 of (8.8503, 9.1610),
22 cell moves away, within 100 steps. Reward +10 on the step that reaches the goal, -1 on every
other one; ``terminated`` = success, ``truncated`` = time limit. An action is a displacement
(dx, dy) in [-0.95, 0.95]^2; out-of-range actions are clipped to the box.

Model access. The state is the position [x, y] (float64). ``simulate`` steps a batch of states
with the caller's generator and never touches the running episode; ``step`` is ``simulate`` on
a batch of one with ``self.np_random``, so from ``get_state()`` and the same generator state the
two reach exactly the same position. A batch of one runs ``move_point`` (plain Python floats,
~10x faster than numpy on one row), a larger batch ``move_points`` (numpy, vectorised over the
rows); the two perform the same floating-point operations and the tests check that they agree
bit for bit.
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
from etgl_plugins.envs.wallmaze.dynamics import move_point, move_points, wall_table
from etgl_plugins.envs.wallmaze.layout import (
    HIGH,
    LAYOUT,
    LOW,
    S1_REMOVED_WALLS,
    SIZE,
    Cell,
    Segment,
    parse_layout,
    remove_walls,
    wall_segments,
)

MAX_ACTION = 0.95
"""Actions are displacements in [-MAX_ACTION, MAX_ACTION]^2."""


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
    ``set_state``, ``simulate``), reversible moves and coverage data; see the package docstring.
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
