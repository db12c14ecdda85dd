"""A point-robot maze drawn as rows of letters: its cells, walls and free cells."""

from __future__ import annotations

from dataclasses import dataclass

SCALE = 4.0
"""Side of a maze cell (mujoco-maze ``maze_size_scaling``)."""
HALF = SCALE / 2.0
"""Half-side of a wall cell or a movable block."""
FREE_MARKS = frozenset("ERGM")
"""Layout letters of free cells: empty, robot start, goal, movable block."""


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
