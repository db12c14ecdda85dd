"""Grid visit counts: phi(p) = the count of the cubic cell floor((p - origin) / cell) holding p.

The thesis's density estimator (4.1, Table 5.5: cells of side 0.5 on every environment; the
authors' code used side 1, with which epsilon_t-greedy covers less, spec section 6). Cells are
integer index vectors k = floor((p - origin) / cell) over the whole goal space (cell k covers
[origin + k * cell, origin + (k + 1) * cell) on each axis), so no bounds need to be known in
advance. ``origin`` (0 by default) shifts the grid: the authors' Wall-maze estimator has cells
of side 1 from -0.5, exactly the maze's cells (``cell = 1, origin = -0.5``), where cells of
side 1 from 0 would straddle the maze's walls.

Storage: a dense float64 table over the box of cell indices seen so far, grown (with a margin)
when an increment lands outside it; a lookup outside the box is 0. Lookups and increments are
vectorised (one flat index per point; ``np.add.at`` for repeated cells). The table may hold at
most ``max_cells`` cells: goals of more than 3 or 4 dimensions want ``simhash`` instead. Where
the env has coverage data (its goal box), the table the whole box needs is checked against
``max_cells`` when the density is built, so a cell too small for the env stops the run before
it starts rather than when the agent first reaches the far side of the maze.

Nothing happens at episode start, termination or truncation: counts span the whole training.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.errors import UserError

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

GROW_MARGIN = 4
"""Extra cells on each side when the table grows."""
MAX_CELLS = 1 << 28


class GridConfig(ConfigModel):
    cell: float = Field(0.5, gt=0, description="Side of the cubic cells, in goal units.")
    origin: float | list[float] = Field(
        0.0,
        description="Corner of cell 0: one number for every axis or one per goal axis "
        "(the authors' Wall-maze grid: cell 1, origin -0.5, the maze's own cells).",
    )
    max_cells: int = Field(
        1 << 22,
        ge=1,
        le=MAX_CELLS,
        description="Most cells the dense count table may hold (memory cap: 8 bytes a cell; "
        f"at most {MAX_CELLS:,}, 2 GiB).",
    )


class GridDensity:
    """Visit counts on a grid of cubic goal-space cells of side cell (phi of the thesis)."""

    Config = GridConfig
    exact_rows: ClassVar[bool] = True
    """``value`` of many points gives each point's own lookup (``scalar_lookup``,
    ``value_one``) bit for bit: the same floor of the same float division, one table entry."""

    def __init__(self, config: GridConfig, ctx: BuildContext) -> None:
        self.cell = float(config.cell)
        self.max_cells = int(config.max_cells)
        self.dim = int(ctx.goal_dim)
        origin = config.origin if isinstance(config.origin, list) else [config.origin] * self.dim
        if len(origin) != self.dim:
            raise UserError(
                f"The grid density's origin {config.origin!r} needs one number, or one for "
                f"each of the {self.dim} goal axes: for example density.origin = -0.5."
            )
        self.origin = np.asarray(origin, dtype=np.float64)
        self._origin_list = [float(v) for v in origin]
        self.lo = np.zeros(self.dim, dtype=np.int64)  # cell index of table[0, ..., 0]
        self.table = np.zeros((0,) * self.dim, dtype=np.float64)
        self._lo_list = self.lo.tolist()
        coverage = getattr(ctx, "coverage", None)
        if (  # a grid over the goal space: the table must hold it
            coverage is not None
            and coverage.point == "achieved_goal"
            and coverage.dims == self.dim == 2
        ):
            bounds = np.asarray(coverage.bounds, dtype=np.float64)
            # Floats, not cell indices: a tiny cell would overflow int64 here.
            low = np.floor((bounds[0::2] - self.origin) / self.cell)
            high = np.floor((bounds[1::2] - self.origin) / self.cell)
            self._check_size(low - GROW_MARGIN, high + GROW_MARGIN, low, high)

    # ----------------------------------------------------------------- lookups

    def cells(self, points: np.ndarray) -> np.ndarray:
        """Integer cell indices [..., g] of goal points [..., g]."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.shape[-1] != self.dim:
            raise ValueError(f"points have {pts.shape[-1]} coordinates, the goals {self.dim}")
        return np.floor((pts - self.origin) / self.cell).astype(np.int64)

    def _one(self, points: np.ndarray) -> tuple[int, ...] | None:
        """Table index of a single point (plain floats: ~5x faster than numpy), or None."""
        coords = points.reshape(-1).tolist()
        if len(coords) != self.dim:
            return None
        cell, out = self.cell, []
        for v, o, lo, n in zip(
            coords, self._origin_list, self._lo_list, self.table.shape, strict=False
        ):
            i = math.floor((v - o) / cell) - lo
            if i < 0 or i >= n:
                return None
            out.append(i)
        return tuple(out)

    def scalar_lookup(self) -> Any:
        """A fast ``goal [1, g] -> float`` count lookup, valid until the next increment.

        For loops that read one point at a time without counting (a tree search): the table
        and its bounds are bound once, the lookup itself is plain Python (~3x faster than
        ``value_one``).
        """
        table, cell, lows, shape = self.table, self.cell, self._lo_list, self.table.shape
        if self.dim != 2 or not table.size:
            return self.value_one
        (lo0, lo1), (n0, n1), (o0, o1) = lows, shape, self._origin_list
        floor = math.floor

        def lookup(goal: np.ndarray) -> float:
            x, y = goal.tolist()[0] if goal.ndim == 2 else goal.tolist()
            i, j = floor((x - o0) / cell) - lo0, floor((y - o1) / cell) - lo1
            if 0 <= i < n0 and 0 <= j < n1:
                return float(table[i, j])
            return 0.0

        return lookup

    def value_one(self, point: np.ndarray) -> float:
        """The count of one point ([g] or [1, g]) as a float: ``value``'s scalar fast path."""
        if self.table.size:
            index = self._one(np.asarray(point))
            if index is not None:
                return float(self.table[index])
        return float(self.value(np.asarray(point).reshape(-1, self.dim))[0])

    def value(self, points: np.ndarray) -> np.ndarray:
        """Counts of the cells holding ``points`` [..., g] -> float64 [...] (0 if unseen)."""
        if isinstance(points, np.ndarray) and points.size == self.dim and self.table.size:
            index = self._one(points)
            if index is not None:
                return np.full(points.shape[:-1], self.table[index])
        idx = self.cells(points)
        shape = idx.shape[:-1]
        idx = idx.reshape(-1, self.dim) - self.lo
        inside = np.all((idx >= 0) & (idx < self.table.shape), axis=1)
        out = np.zeros(idx.shape[0], dtype=np.float64)
        if self.table.size:
            flat = self.table.reshape(-1)
            out[inside] = flat[idx[inside] @ self._strides()]
        return out.reshape(shape)

    def increment(self, points: np.ndarray, amount: float = 1.0) -> None:
        """Add ``amount`` to the cell of every row of ``points`` [N, g] (repeats add up)."""
        if isinstance(points, np.ndarray) and points.size == self.dim and self.table.size:
            index = self._one(points)
            if index is not None:
                self.table[index] += amount
                return
        idx = self.cells(points).reshape(-1, self.dim)
        if not idx.shape[0]:
            return
        self._cover(idx.min(axis=0), idx.max(axis=0))
        flat = self.table.reshape(-1)
        np.add.at(flat, (idx - self.lo) @ self._strides(), amount)

    def visited(self) -> int:
        """Cells with a positive count."""
        return int(np.count_nonzero(self.table > 0))

    # ----------------------------------------------------------------- storage

    def _strides(self) -> np.ndarray:
        shape = self.table.shape
        strides = np.ones(self.dim, dtype=np.int64)
        for axis in range(self.dim - 2, -1, -1):
            strides[axis] = strides[axis + 1] * shape[axis + 1]
        return strides

    def _cover(self, low: np.ndarray, high: np.ndarray) -> None:
        """Grow the table so that cells ``low`` .. ``high`` (inclusive) lie inside it."""
        hi = self.lo + np.asarray(self.table.shape, dtype=np.int64) - 1
        if self.table.size and np.all(low >= self.lo) and np.all(high <= hi):
            return
        if self.table.size:
            new_lo = np.minimum(self.lo, low - GROW_MARGIN)
            new_hi = np.maximum(hi, high + GROW_MARGIN)
        else:
            new_lo, new_hi = low - GROW_MARGIN, high + GROW_MARGIN
        self._check_size(new_lo, new_hi, low, high)
        shape = tuple(int(v) for v in new_hi - new_lo + 1)
        table = np.zeros(shape, dtype=np.float64)
        if self.table.size:
            offset = self.lo - new_lo
            region = tuple(
                slice(int(o), int(o) + n) for o, n in zip(offset, self.table.shape, strict=True)
            )
            table[region] = self.table
        self.table, self.lo = table, new_lo.astype(np.int64)
        self._lo_list = self.lo.tolist()

    def _check_size(
        self, new_lo: np.ndarray, new_hi: np.ndarray, low: np.ndarray, high: np.ndarray
    ) -> None:
        """``UserError`` if a table over cells new_lo..new_hi exceeds ``max_cells``."""
        cells = math.prod((np.asarray(new_hi, np.float64) - new_lo + 1).tolist())
        if cells > self.max_cells:
            raise UserError(
                f"The grid density would need {cells:.3g} cells (cell = {self.cell:g} over "
                f"goal cells {_ints(low)}..{_ints(high)}), more than max_cells = "
                f"{self.max_cells:,}. Use a larger cell (density.cell; the thesis uses 0.5), "
                "raise max_cells, or use the 'simhash' density for high-dimensional goals."
            )

    def state_dict(self) -> dict[str, Any]:
        return {"lo": self.lo.copy(), "table": self.table.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.lo = np.asarray(state["lo"], dtype=np.int64).copy()
        self.table = np.asarray(state["table"], dtype=np.float64).copy()
        self._lo_list = self.lo.tolist()


def _ints(cells: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in np.asarray(cells, np.float64)) + "]"
