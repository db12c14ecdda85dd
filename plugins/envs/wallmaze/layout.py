"""The Wall-maze's layout: the maze as drawn, parsed into wall tables, and the walls of s1.

Unit cells are centred on the integer points (x, y), x, y in {0..9}; the maze spans
[-0.5, 9.5]^2. Walls are unit segments on the half-integer cell borders.
"""

from __future__ import annotations

import numpy as np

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
