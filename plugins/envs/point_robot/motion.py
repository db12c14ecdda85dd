"""How the point robot moves: the kinematic step (``teleport``) and the manual wall collision
of mujoco-maze (segments offset by the robot's radius, the nearest crossing, the reflect rule)."""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right

import numpy as np

from etgl_plugins.envs.point_robot.layout import HALF, SCALE, MazeLayout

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
PI = math.pi
TWO_PI = 2.0 * math.pi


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
    if heading < -PI:
        heading += TWO_PI
    elif heading > PI:
        heading -= TWO_PI
    return x + math.cos(heading) * move, y + math.sin(heading) * move, heading
