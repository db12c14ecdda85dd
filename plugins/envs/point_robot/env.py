"""``PointMazeEnv``: the point robot of mujoco-maze v0.2.0 in a maze, as a Gymnasium goal env.

Its config, reset and step (the kinematic move, one ``mj_step``, the wall collision), goals,
coverage and drawing; its model access (``simulate``, ``simulate_tree``) is ``PointMazeModel``
(``simulate.py``). The package docstring says what the env is built from.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import CoverageSpec
from etgl_plugins.envs.common import check_render_mode, env_config, render_layout
from etgl_plugins.envs.point_robot.layout import HALF, SCALE, MazeLayout
from etgl_plugins.envs.point_robot.mjcf import build_mjcf
from etgl_plugins.envs.point_robot.motion import (
    MOVE_HIGH,
    TURN_HIGH,
    VELOCITY_LIMIT,
    WallCollider,
    reflect,
    teleport,
)
from etgl_plugins.envs.point_robot.simulate import INTEGRATION, PointMazeModel, StateRows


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


class PointMazeEnv(PointMazeModel, gymnasium.Env):
    """A point robot (mujoco-maze v0.2.0) in a maze of wall blocks; see the package docstring.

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
        self.state_size = int(mujoco.mj_stateSize(self.model, INTEGRATION))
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
        collision (``motion.py``)."""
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
