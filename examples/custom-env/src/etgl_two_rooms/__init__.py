"""Two rooms and a door: a small goal-conditioned Gymnasium env as an etgl plugin.

A point moves in the square [0, 10]^2, split by a wall on the line x = 5 with a door where
``door_low < y < door_high`` (4 < y < 6 by default). It starts at ``start`` (1, 1) in the left
room and must come within ``goal_threshold`` (0.5) of ``goal`` (9, 9) in the right room within
``max_steps`` (100) steps: about 23 steps of the largest move through the door.

Dynamics (deterministic). An action (dx, dy) is clipped to [-0.5, 0.5]^2; the new position is
the old one plus the action, clipped to the square. The left room is x < 5, the right room
x >= 5; a move that changes room crosses the wall line at height

    y_c = y + (5 - x) / (x' - x) * (y' - y)

and passes only if the door is open there (door_low < y_c < door_high). A blocked move keeps
its y and stops just short of the wall on its own side (x = 5 - 1e-3 or x = 5), sliding along
it. Reward: 0 on the step that reaches the goal (terminated), -1 on every other; truncated at
the time limit.

What etgl gets from it (``etgl envs show two-rooms``):

- goals: dict observations (``observation``, ``achieved_goal``, ``desired_goal``) and
  vectorised ``compute_reward`` / ``compute_terminated`` (HER and the return estimators call
  them on ``[batch, window, 2]`` arrays);
- model: ``get_state`` / ``set_state`` / ``simulate`` (``etgl_cli.protocols.ModelAccess``), so
  epsilon_t-greedy grows its trees on this env's own dynamics (``--explore et-greedy``,
  ``explorer.model = "env"``) without touching the running episode;
- reversible: ``reversible = True`` and ``action_towards`` (real-time trees walk back);
- coverage: ``coverage_spec`` (0.5 x 0.5 cells over the square; the wall is a line, so every
  cell is reachable) and ``coverage_threshold`` (K), so ``etgl coverage --env two-rooms`` runs.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from pydantic import Field, model_validator

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import CoverageSpec

__all__ = ["TwoRooms", "TwoRoomsConfig"]

SIZE = 10.0
WALL_X = 5.0
MAX_MOVE = 0.5
GAP = 1e-3  # how far short of the wall a blocked move stops, on the left side


class TwoRoomsConfig(ConfigModel):
    """Settings of the two-rooms env."""

    max_steps: int = Field(100, ge=1, description="Steps per episode before truncation.")
    start: tuple[float, float] = Field(
        (1.0, 1.0), strict=False, description="Start position (x, y), inside the square."
    )
    goal: tuple[float, float] = Field(
        (9.0, 9.0), strict=False, description="Goal position (x, y), inside the square."
    )
    goal_threshold: float = Field(
        0.5, gt=0.0, description="Success when the distance to the goal is <= this."
    )
    door_low: float = Field(4.0, ge=0.0, le=SIZE, description="Lower end of the door (y).")
    door_high: float = Field(6.0, ge=0.0, le=SIZE, description="Upper end of the door (y).")

    @model_validator(mode="after")
    def _check(self) -> TwoRoomsConfig:
        for name in ("start", "goal"):
            x, y = getattr(self, name)
            if not (0.0 <= x <= SIZE and 0.0 <= y <= SIZE):
                raise ValueError(f"{name} ({x}, {y}) lies outside the square [0, {SIZE:g}]^2")
        if self.door_low >= self.door_high:
            raise ValueError(f"door_low {self.door_low} must be below door_high {self.door_high}")
        return self


class TwoRooms(gymnasium.Env):
    """Two rooms and a door: a point walks from one room to a goal in the other."""

    Config: ClassVar[type[TwoRoomsConfig]] = TwoRoomsConfig
    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}
    source: ClassVar[str] = "etgl example plugin (examples/custom-env)"
    reversible: ClassVar[bool] = True
    coverage_threshold: ClassVar[int] = 100
    """K of ``etgl coverage`` at 1M frames: visits for a 0.5 x 0.5 cell to count as visited."""

    def __init__(self, config: TwoRoomsConfig | dict[str, Any] | None = None) -> None:
        if config is None:
            config = TwoRoomsConfig()
        elif isinstance(config, dict):
            config = TwoRoomsConfig.model_validate(config)
        self.config = config
        self._start = np.array(config.start, dtype=np.float64)
        self._goal = np.array(config.goal, dtype=np.float32)
        self.max_steps = int(config.max_steps)  # etgl reads the horizon from here
        box = spaces.Box(0.0, SIZE, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = spaces.Box(-MAX_MOVE, MAX_MOVE, shape=(2,), dtype=np.float32)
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
        self._pos = self.move(self._pos[None], np.asarray(action, np.float64)[None])[0]
        self._steps += 1
        obs = self._obs()
        success = bool(self.compute_terminated(obs["achieved_goal"], obs["desired_goal"], None))
        truncated = not success and self._steps >= self.max_steps
        return obs, (0.0 if success else -1.0), success, truncated, {"is_success": success}

    def _obs(self) -> dict[str, np.ndarray]:
        assert self._pos is not None
        pos = self._pos.astype(np.float32)
        return {"observation": pos, "achieved_goal": pos.copy(), "desired_goal": self._goal.copy()}

    # ----------------------------------------------------------------- dynamics

    def move(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """One step of every row of ``states`` [N, 2] by ``actions`` [N, 2] (float64)."""
        pos = np.asarray(states, np.float64).reshape(-1, 2)
        act = np.clip(np.asarray(actions, np.float64).reshape(-1, 2), -MAX_MOVE, MAX_MOVE)
        new = np.clip(pos + act, 0.0, SIZE)
        left, new_left = pos[:, 0] < WALL_X, new[:, 0] < WALL_X
        crossing = left != new_left
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = (WALL_X - pos[:, 0]) / (new[:, 0] - pos[:, 0])
        y_cross = pos[:, 1] + frac * (new[:, 1] - pos[:, 1])
        door = (y_cross > self.config.door_low) & (y_cross < self.config.door_high)
        blocked = crossing & ~door
        new[blocked, 0] = np.where(left[blocked], WALL_X - GAP, WALL_X)
        return new

    # ----------------------------------------------------------------- goals

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """Success (distance <= threshold), broadcast over leading dimensions."""
        diff = np.asarray(achieved_goal, np.float64) - np.asarray(desired_goal, np.float64)
        return np.sqrt(np.sum(diff * diff, axis=-1)) <= self.config.goal_threshold

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """0 where the goal is reached, else -1 (broadcast like ``compute_terminated``)."""
        success = self.compute_terminated(achieved_goal, desired_goal, info)
        return np.where(success, np.float32(0.0), np.float32(-1.0))

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> np.ndarray:
        """Never from the goals alone (the time limit lives in ``step``)."""
        shape = np.broadcast_shapes(np.shape(achieved_goal), np.shape(desired_goal))[:-1]
        return np.zeros(shape, dtype=bool)

    # ----------------------------------------------------------------- model access

    def get_state(self) -> np.ndarray:
        """The running episode's state: a float64 copy of the position."""
        if self._pos is None:
            raise gymnasium.error.ResetNeeded("Call reset() before get_state().")
        return self._pos.copy()

    def set_state(self, state: np.ndarray) -> None:
        """Put the point at ``state`` (from ``get_state`` or ``simulate``)."""
        pos = np.array(state, dtype=np.float64).reshape(2)
        if not np.all((pos >= 0.0) & (pos <= SIZE)):
            raise ValueError(f"state {pos} lies outside the square")
        self._pos = pos

    def simulate(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Step a batch of states without touching the episode: ``(next_states, goals)``.

        The dynamics have no noise, so ``rng`` is unused; ``step`` runs the same ``move``.
        """
        nxt = self.move(states, actions)
        return nxt, nxt.copy()

    def action_towards(self, state: np.ndarray, target_state: np.ndarray) -> np.ndarray:
        """One action from ``state`` towards ``target_state`` (real-time trees walk back)."""
        diff = np.asarray(target_state, np.float64)[:2] - np.asarray(state, np.float64)[:2]
        return np.clip(diff, -MAX_MOVE, MAX_MOVE).astype(np.float32)

    # ----------------------------------------------------------------- coverage and drawing

    def coverage_spec(self) -> CoverageSpec:
        """0.5 x 0.5 cells over the square; the wall is a line, so every cell is reachable."""
        n = round(SIZE / 0.5)
        return CoverageSpec(bounds=(0.0, SIZE, 0.0, SIZE), cell=0.5, free=np.ones((n, n), bool))

    def plot_layout(self, ax: Any) -> Any:
        """Walls, door, start and goal on a matplotlib axes (``etgl envs show --png``)."""
        from matplotlib.patches import Circle, Rectangle

        ax.add_patch(Rectangle((0, 0), SIZE, SIZE, fill=False, linewidth=2))
        low, high = self.config.door_low, self.config.door_high
        ax.plot([WALL_X, WALL_X], [0, low], color="black", linewidth=2)
        ax.plot([WALL_X, WALL_X], [high, SIZE], color="black", linewidth=2)
        ax.plot(*self._start, "s", color="tab:green", markersize=6)
        ax.add_patch(
            Circle(tuple(self._goal), self.config.goal_threshold, color="tab:red", alpha=0.4)
        )
        ax.set_xlim(-0.1, SIZE + 0.1)
        ax.set_ylim(-0.1, SIZE + 0.1)
        ax.set_aspect("equal")
        return ax
