"""Environment coverage (thesis 5.3, Table 5.5; spec environments.md section 6).

Every trial on an env with a ``coverage_spec`` keeps a visit-count grid of ``cell``-sided
squares (0.5 x 0.5 for the mazes) or cubes (a 3-D grid, where a manipulator's hand is counted)
over the spec's bounds, counting real stored steps only
(tree steps on a model and unstored traversal steps are never visits). Coverage is

    coverage = |{c free : visits(c) >= K}| / |{c free}|

with K the env's ``coverage_threshold`` (the built-in envs declare Table 5.5's values). K ties
Table 5.6 to its 1M frames: an explorer that spreads its visits evenly passes K everywhere only
once frames / reachable cells is well above K. ``coverage.scale_threshold = true`` uses
K x frames / 1e6 for reduced runs (the frames being the run's frame budget, fixed for the whole
run so a coverage curve never drops), and every table made that way says so.

Cell indexing follows ``CoverageSpec.free``: the cell ``(i, j)`` has lower-left corner
``(x_min + i * cell, y_min + j * cell)`` and holds the points with
``x_min + i * cell <= x < x_min + (i + 1) * cell`` (likewise y, and z on a 3-D grid): a
point on a border between two cells belongs to the upper/right one. The box is closed: a
point on its right or top edge (``x == x_max``) belongs to the last cell. A point outside the
box (or not finite) is not a visit of any cell; it is counted in ``VisitGrid.outside`` so it
never goes unnoticed. Visits to cells that are not free count in ``counts`` but never in
coverage.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from etgl_cli.protocols import CoverageSpec

if TYPE_CHECKING:
    from etgl_cli.config import RunConfig

# An env without a ``coverage_threshold`` class attribute (a user's own, gym:ID): the
# Point-push value of Table 5.5, as the presets give unlisted envs the MuJoCo column. The
# built-in envs declare Table 5.5's K themselves.
DEFAULT_THRESHOLD = 200
# The frames Table 5.6's thresholds belong to (coverage read after 1M training frames).
REFERENCE_FRAMES = 1_000_000


def env_threshold(env_name: str) -> int:
    """The env's K: its class's ``coverage_threshold``, else ``DEFAULT_THRESHOLD``."""
    declared = getattr(_env_class(env_name), "coverage_threshold", None)
    if isinstance(declared, int) and declared >= 1:
        return declared
    return DEFAULT_THRESHOLD


def env_threshold_origin(env_name: str) -> str:
    """Where the env's K comes from, for tables: the env's ``coverage_threshold_source`` (the
    built-ins say "thesis Table 5.5"), else that it is the env's own, else etgl's default."""
    cls = _env_class(env_name)
    if env_threshold(env_name) != getattr(cls, "coverage_threshold", None):
        return "etgl's default for this env"
    return str(getattr(cls, "coverage_threshold_source", "the env's coverage_threshold"))


def _env_class(env_name: str) -> Any:
    from etgl_cli import registry

    return registry.get("envs", env_name).obj


def effective_threshold(config: RunConfig, env_name: str, frames: int | None = None) -> float:
    """K for a run: ``coverage.threshold`` or the env's, scaled by frames / 1e6 if asked.

    ``frames`` is the run's frame budget (default ``config.schedule.frames``); the threshold
    stays fixed while the run trains, so coverage read at each evaluation only grows.
    """
    base = config.coverage.threshold or env_threshold(env_name)
    if not config.coverage.scale_threshold:
        return float(base)
    budget = config.schedule.frames if frames is None else frames
    return base * budget / REFERENCE_FRAMES


def coverage_of(counts: np.ndarray, free: np.ndarray, threshold: float) -> float:
    """Free cells with ``counts >= threshold`` over free cells (``counts`` shaped as ``free``)."""
    counts = np.asarray(counts)
    free = np.asarray(free, dtype=bool)
    if counts.shape != free.shape:
        raise ValueError(f"visit counts {counts.shape} do not match the free grid {free.shape}")
    reachable = int(free.sum())
    if reachable == 0:
        raise ValueError("the coverage spec has no free cell")
    return int(np.count_nonzero((counts >= threshold) & free)) / reachable


def points_of(spec: CoverageSpec, episode: Any) -> np.ndarray:
    """The points a stored episode visits on ``spec``'s grid: its next achieved goals, or its
    next observations where the spec counts the ``observation`` (a hand's position)."""
    return episode.next_obs if spec.point == "observation" else episode.next_achieved


class VisitGrid:
    """Visit counts of one run over a ``CoverageSpec``'s cells (indexing as the module says).

    The loop calls ``add_batch`` once per stored episode with the points ``points_of`` picks
    (``add`` counts one point); the counts live in a flat Python list because one
    ``list[k] += 1`` costs a fifth of a numpy item update.
    """

    def __init__(self, spec: CoverageSpec) -> None:
        self.spec = spec
        self.shape: tuple[int, ...] = tuple(int(n) for n in spec.free.shape)
        self._dims = spec.dims
        self._low = [float(v) for v in spec.bounds[0::2]]
        self._high = [float(v) for v in spec.bounds[1::2]]
        self._cell = float(spec.cell)
        self._last = [n - 1 for n in self.shape]
        # row-major strides of the flat list: cell (i, j, k) is at i * s0 + j * s1 + k
        self._strides = [int(np.prod(self.shape[axis + 1 :])) for axis in range(self._dims)]
        self._flat: list[int] = [0] * int(np.prod(self.shape))
        self.outside = 0

    def add(self, point: Any) -> None:
        """Count one stored step at ``point`` (its first ``spec.dims`` numbers)."""
        if isinstance(point, np.ndarray):
            coords = point.reshape(-1).tolist()[: self._dims]
        else:
            coords = [float(point[axis]) for axis in range(self._dims)]
        flat = 0
        for axis, value in enumerate(coords):
            low = self._low[axis]
            if not (low <= value <= self._high[axis]):
                self.outside += 1  # also NaN: every comparison with it is False
                return
            index = int((value - low) / self._cell)
            if index > self._last[axis]:  # value == max: the closed box's last cell
                index = self._last[axis]
            flat += index * self._strides[axis]
        self._flat[flat] += 1

    def add_batch(self, points: np.ndarray) -> None:
        """Count many stored steps at once (``points``: [n, >= dims]); equals n calls of
        ``add``."""
        pts = np.asarray(points, dtype=np.float64)
        pts = pts.reshape(-1, pts.shape[-1])[:, : self._dims]
        low, high = np.asarray(self._low), np.asarray(self._high)
        inside = np.all((pts >= low) & (pts <= high), axis=1)
        self.outside += int(len(pts) - np.count_nonzero(inside))
        if not inside.any():
            return
        index = ((pts[inside] - low) / self._cell).astype(np.int64)
        index = np.minimum(index, np.asarray(self._last))
        added = np.bincount(index @ np.asarray(self._strides), minlength=len(self._flat))
        flat = self._flat
        for k in np.flatnonzero(added).tolist():
            flat[k] += int(added[k])

    @property
    def counts(self) -> np.ndarray:
        """Visits per cell, float64, shaped as ``spec.free`` (what ``visits.npy`` holds)."""
        return np.asarray(self._flat, dtype=np.float64).reshape(self.shape)

    @property
    def total(self) -> int:
        """Visits counted in cells (excludes ``outside``)."""
        return sum(self._flat)

    def coverage(self, threshold: float) -> float:
        """Free cells visited at least ``threshold`` times over free cells."""
        return coverage_of(self.counts, self.spec.free, threshold)

    def save(self, path: Path) -> None:
        """Write ``counts`` as a ``.npy`` file atomically (a reader never sees half a file)."""
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as handle:
            np.save(handle, self.counts)
        os.replace(tmp, path)

    def state_dict(self) -> dict[str, Any]:
        return {
            "shape": list(self.shape),
            "counts": np.asarray(self._flat, dtype=np.int64),
            "outside": self.outside,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        shape = tuple(int(v) for v in state["shape"])
        if shape != self.shape:
            raise ValueError(f"visit grid state has shape {shape}, this grid {self.shape}")
        self._flat = np.asarray(state["counts"], dtype=np.int64).reshape(-1).tolist()
        self.outside = int(state["outside"])
