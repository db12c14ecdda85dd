"""The Wall-maze's dynamics: a displacement with sliding along walls.

Since |dx|, |dy| < 1 a move crosses at most one vertical and one horizontal grid line. Each
crossing gets the fraction r in (0, 1] of the move at which it happens (a move that ends
exactly on a line crosses it, r = 1). The crossings are taken in order of r (a tie, i.e. a move
through a lattice corner, takes the vertical line first); each is tested against the wall on
that line bordering the cell the point is in at that moment, so after an open crossing the next
one is tested from the new cell. The first blocking crossing is a wall contact: the point moves
to the crossing point, is pushed back off the wall by rho ~ U[0, 0.01) along the blocked axis,
and goes on with the remaining motion projected on the wall (perpendicular part dropped,
parallel part scaled by 1 - r). At most ``max_wall_contacts`` (3) contacts are resolved per
step; a further blocking crossing stops the point at the wall, on its own side. (A contact
leaves a motion along one axis only, so in practice a step has at most two contacts and the
limit of 3 never binds.)

The simulator tracks the cell of the point explicitly and keeps the point strictly inside it:
at least ``MARGIN`` = 2**-18 (about 3.8e-6) from every cell border. So the point never rests on
a half-integer line (where rounding would put it in the cell behind a wall), not even after its
cast to the float32 observation, and it never leaves the maze (the border is walls).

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
"""

from __future__ import annotations

import numpy as np

from etgl_plugins.envs.wallmaze.layout import SIZE

PUSH_BACK = 0.01
"""The push-back off a wall is rho ~ U[0, PUSH_BACK)."""
MARGIN = 2.0**-18
"""A point keeps at least this distance from every cell border (>= 2 float32 ulps in the box)."""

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
