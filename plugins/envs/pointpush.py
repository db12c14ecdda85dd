"""Point-push: mujoco-maze v0.2.0's point robot pushing two movable blocks (ETGL thesis 5.1).

Layout (rows from the top; x = -16 .. 16, y = 28 .. -4 in steps of 4; B wall, E free,
R start, G goal cell, M movable block)::

    y=28 : B B B B B B B B B
    y=24 : B B B B B G B B B      goal (4, 24.8)
    y=20 : B E E E E M E E B      block 2 at (4, 20); (8, 20), (12, 20) form a side pocket
    y=16 : B E E E E E B B B
    y=12 : B E E E E E B E B
    y= 8 : B B M B B B B E B      block 1 at (-8, 8) plugs the left gap; (12, 8) is a dead end
    y= 4 : B E E E E E E E B
    y= 0 : B E E E R E E E B
    y=-4 : B B B B B B B B B

The free region is x in [-14, 14], y in [-2, 26] (35 of its 49 cells are free, block cells
included). The deceptive route goes right through (12, 8) into the dead end at (12, 12). The
real one: push block 1 up through its gap, go right along y = 12 to (4, 12), up to (4, 16),
push block 2 sideways into the pocket, then up to the goal. Success within 0.6 of (4, 24.8),
500 steps, reward +1 / -0.001 and ``terminated`` / ``truncated`` as in the U-maze.

Observation (float32, 12 numbers): [x, y, heading, b1_x, b1_y, b1_z, b2_x, b2_y, b2_z, vx, vy,
omega], block positions being the blocks' centres (z = 1), plus the goal: 14 numbers. (The
thesis table says S in R^11; the authors' stored observations have these 12.) Actions as in the
U-maze. The robot, the kinematic step and the wall collision are described in
``point_robot/``; the faces of the walls next to the blocks' starting cells carry collision
segments too (the original left them open, so the robot could walk into the walls once a block
had moved).

Blocks: a box of half-size (2, 2, 1) filling one cell, mass 0.0002, red, on two unlimited slide
joints (x, y) without damping; the default contact ``solimp`` is ".995 .995 .01". Two modes
(``blocks``):

- ``"solid"`` (default, an etgl decision). The blocks have no MuJoCo contacts; they are moved
  only kinematically, through their slide joints, so their positions are in qpos and hence in
  the saved state. Each block's current footprint expanded by 0.4 (like a wall cell) is an
  obstacle for the robot's move old -> new. If the move enters an expanded block before any
  wall segment, the entered face decides: the block is pushed along that face's normal by the
  rest of the move's normal component (its face ends where the robot ends, at new) if its new
  footprint stays clear of every wall cell and of the other block, the whole move crosses no
  wall segment and does not enter the other block; otherwise the face acts as a wall for this
  step (the reflect rule with restitution 0.8, and stay at old if the reflected path crosses
  any wall segment or enters a block). A block is not pushed by the robot's MuJoCo geoms, and
  the robot feels no contact force from a block. The robot never overlaps a block (footprint +
  0.4), a block never enters a wall or the other block, and block 1 can be pushed up through
  its gap at full speed (property-tested). A push is all or nothing: a block pushed towards a
  wall stops short of it by up to one move.
- ``"original"``: MuJoCo contacts only, as mujoco-maze, for comparison with the thesis's numbers.
  The robot teleports and a block's contact response is capped (velocities +-10, at most 0.2
  per step), so a robot faster than about 0.15 per step passes straight through a block and
  leaves it behind: blocks are passable, and only slow moves push them. The blocks are not
  obstacles of the manual collision.

Pushing a block cannot always be undone, so the env is not ``reversible``.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from etgl_plugins.envs.point_robot.env import PointMazeConfig, PointMazeEnv, _Sim
from etgl_plugins.envs.point_robot.layout import SCALE, MazeLayout
from etgl_plugins.envs.point_robot.motion import REACH, reflect

LAYOUT = MazeLayout(
    (
        "B B B B B B B B B",
        "B B B B B G B B B",
        "B E E E E M E E B",
        "B E E E E E B B B",
        "B E E E E E B E B",
        "B B M B B B B E B",
        "B E E E E E E E B",
        "B E E E R E E E B",
        "B B B B B B B B B",
    )
)
"""Point-push, top row (y = 28) first."""

_INF = math.inf


class PointPushConfig(PointMazeConfig):
    """Settings of Point-push."""

    blocks: Literal["solid", "original"] = Field(
        "solid",
        description=(
            "How the movable blocks behave: 'solid' obstacles the robot pushes kinematically "
            "(etgl), or 'original' MuJoCo contacts only (mujoco-maze; fast moves pass through)."
        ),
    )


def box_entry(
    ox: float, oy: float, nx: float, ny: float, bx: float, by: float
) -> tuple[float, int, int] | None:
    """Where the move old -> new enters the open square of half-side ``REACH`` around (bx, by).

    Returns (t, axis, sign): the move fraction t >= 0 at entry, the entered face's axis (0: a
    face x = const, 1: y = const) and the move's sign along it; None if the move does not enter
    the square's interior (running along a face or touching a corner does not).
    """
    dx = nx - ox
    dy = ny - oy
    if dx == 0.0:
        if dy == 0.0 or not (bx - REACH < ox < bx + REACH):
            return None
        tx0, tx1 = -_INF, _INF
    else:
        tx0 = (bx - REACH - ox) / dx
        tx1 = (bx + REACH - ox) / dx
        if tx0 > tx1:
            tx0, tx1 = tx1, tx0
    if dy == 0.0:
        if not (by - REACH < oy < by + REACH):
            return None
        ty0, ty1 = -_INF, _INF
    else:
        ty0 = (by - REACH - oy) / dy
        ty1 = (by + REACH - oy) / dy
        if ty0 > ty1:
            ty0, ty1 = ty1, ty0
    t0 = tx0 if tx0 > ty0 else ty0
    t1 = tx1 if tx1 < ty1 else ty1
    if t0 >= t1 or t0 >= 1.0 or t1 <= 0.0:
        return None
    if tx0 >= ty0:
        return (t0 if t0 > 0.0 else 0.0), 0, (1 if dx > 0.0 else -1)
    return (t0 if t0 > 0.0 else 0.0), 1, (1 if dy > 0.0 else -1)


def meets_any(
    ox: float, oy: float, nx: float, ny: float, centres: list[tuple[float, float]]
) -> bool:
    """Whether the bounding box of the move old -> new meets the closed square of half-side
    ``REACH`` around any of ``centres``. Where it meets none, ``box_entry`` finds no entry and
    ``inside`` holds for no end point: a move wholly on one side of a face gives entry
    fractions >= 1 or exits <= 0, rounding being monotone."""
    lo_x, hi_x = (ox, nx) if ox < nx else (nx, ox)
    lo_y, hi_y = (oy, ny) if oy < ny else (ny, oy)
    for bx, by in centres:
        if hi_x >= bx - REACH and lo_x <= bx + REACH and hi_y >= by - REACH and lo_y <= by + REACH:
            return True
    return False


def inside(x: float, y: float, bx: float, by: float) -> bool:
    """Whether (x, y) lies in the open square of half-side ``REACH`` around (bx, by)."""
    return bx - REACH < x < bx + REACH and by - REACH < y < by + REACH


class PointPush(PointMazeEnv):
    """Point-push (mujoco-maze point robot): push two blocks out of the way to reach the goal.

    A goal-conditioned Gymnasium env with a perfect model (``get_state``, ``set_state``,
    ``simulate`` on MuJoCo's integration state, block positions included) and coverage data;
    solid, kinematically pushed blocks by default (``blocks="original"``: mujoco-maze's
    passable ones). See the module docstring.
    """

    # Coverage (thesis 5.3): visits for a cell to count as visited (Table 5.5).
    coverage_threshold: ClassVar[int] = 200
    coverage_threshold_source: ClassVar[str] = "thesis Table 5.5"

    Config: ClassVar[type[PointPushConfig]] = PointPushConfig
    LAYOUT: ClassVar[MazeLayout] = LAYOUT
    GOAL: ClassVar[tuple[float, float]] = (4.0, 24.8)
    source: ClassVar[str] = (
        "ETGL authors' Point-push on mujoco-maze v0.2.0, rebuilt; leak-free walls, solid blocks"
    )
    reversible: ClassVar[bool] = False

    def __init__(
        self,
        config: PointPushConfig | dict[str, Any] | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__(config, render_mode, **overrides)
        self._solid = self.config.blocks == "solid"
        # (start x, start y, qpos index of the x joint, of the y joint) per block
        self._block_joints = [
            (x, y, 3 + 2 * k, 4 + 2 * k) for k, (x, y) in enumerate(self._block_starts)
        ]

    def _blocks_mode(self) -> Literal["solid", "original"]:
        return self.config.blocks

    def _state_obs(self, sim: _Sim) -> list[float]:
        """[x, y, heading, b1_x, b1_y, b1_z, b2_x, b2_y, b2_z, vx, vy, omega]."""
        q = sim.qpos.tolist()
        v = sim.qvel.tolist()
        (x1, y1), (x2, y2) = self._block_starts
        z = SCALE / 4.0  # block centres are at half the wall height
        return [
            q[0],
            q[1],
            q[2],
            x1 + q[3],
            y1 + q[4],
            z,
            x2 + q[5],
            y2 + q[6],
            z,
            v[0],
            v[1],
            v[2],
        ]

    # ----------------------------------------------------------------- solid blocks

    def _centres(self, q: list[float]) -> list[tuple[float, float]]:
        """The blocks' centres in the qpos ``q`` (start + joint)."""
        return [(x + q[i], y + q[j]) for x, y, i, j in self._block_joints]

    def _touches(self, ox: float, oy: float, q: list[float]) -> bool:
        """A wall line between the end points, or (solid blocks) a block's square met."""
        nx, ny = q[0], q[1]
        if self.walls.may_cross(ox, oy, nx, ny):
            return True
        return self._solid and meets_any(ox, oy, nx, ny, self._centres(q))

    def _collide(self, qpos: np.ndarray, ox: float, oy: float, nx: float, ny: float) -> None:
        if not self._solid:
            super()._collide(qpos, ox, oy, nx, ny)
            return
        q = qpos.tolist()
        centres = self._centres(q)
        tw, axis_w, c_w = self.walls.first_hit(ox, oy, nx, ny)
        entries = [box_entry(ox, oy, nx, ny, bx, by) for bx, by in centres]
        kb, hit = -1, None
        for k, entry in enumerate(entries):
            if entry is not None and (hit is None or entry[0] < hit[0]):
                kb, hit = k, entry
        if hit is None and tw > 1.0:
            if any(inside(nx, ny, bx, by) for bx, by in centres):  # rounding guard
                qpos[0], qpos[1] = ox, oy
            return
        if hit is None or tw <= hit[0]:  # a wall first (a tie counts as the wall)
            px, py = reflect(ox, oy, nx, ny, tw, axis_w, c_w)
        else:
            t, axis, sign = hit
            others = [c for k, c in enumerate(centres) if k != kb]
            if (
                tw > 1.0
                and all(entries[k] is None for k in range(len(entries)) if k != kb)
                and not any(inside(nx, ny, bx, by) for bx, by in others)
                and self._push(qpos, kb, axis, sign, nx, ny, centres)
            ):
                return  # pushed: the robot ends at new, on the block's moved face
            bx, by = centres[kb]
            if axis == 0:
                c = bx - REACH if sign > 0 else bx + REACH
            else:
                c = by - REACH if sign > 0 else by + REACH
            px, py = reflect(ox, oy, nx, ny, t, axis, c)
        if self._blocked(ox, oy, px, py, centres):
            px, py = ox, oy
        qpos[0] = px
        qpos[1] = py

    def _blocked(
        self, ox: float, oy: float, px: float, py: float, centres: list[tuple[float, float]]
    ) -> bool:
        """Whether the path old -> p crosses a wall segment, enters a block or ends in one."""
        if self.walls.first_hit(ox, oy, px, py)[0] <= 1.0:
            return True
        for bx, by in centres:
            if box_entry(ox, oy, px, py, bx, by) is not None or inside(px, py, bx, by):
                return True
        return False

    def _push(
        self,
        qpos: np.ndarray,
        k: int,
        axis: int,
        sign: int,
        nx: float,
        ny: float,
        centres: list[tuple[float, float]],
    ) -> bool:
        """Move block ``k`` along ``axis`` so its entered face ends at the robot's new position.

        Refused (False, nothing written) if the block's footprint would overlap a wall cell or
        the other block. The joint value is nudged by ulps until the robot lies outside the
        moved block's open expanded square in floating point too.
        """
        start = self._block_starts[k][axis]
        current = centres[k][axis]
        robot = nx if axis == 0 else ny
        target = robot + REACH if sign > 0 else robot - REACH
        if (target - current) * sign < 0.0:
            target = current  # never pulled back towards the robot
        joint = target - start
        toward = _INF if sign > 0 else -_INF
        for _ in range(8):
            centre = start + joint
            if (centre - REACH >= robot) if sign > 0 else (centre + REACH <= robot):
                break
            joint = math.nextafter(joint, toward)
        else:
            return False
        bx, by = (centre, centres[k][1]) if axis == 0 else (centres[k][0], centre)
        for wx, wy in self._wall_centres:
            if abs(bx - wx) < SCALE and abs(by - wy) < SCALE:
                return False
        for j, (cx, cy) in enumerate(centres):
            if j != k and abs(bx - cx) < SCALE and abs(by - cy) < SCALE:
                return False
        qpos[3 + 2 * k + axis] = joint
        return True
