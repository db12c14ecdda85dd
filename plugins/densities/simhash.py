"""SimHash counts (Tang et al. 2017, "#Exploration"): phi(p) = n(code(p)), a count per hash code.

    code(p) = sgn(A (p - c)) in {-1, 1}^k,   A in R^{k x g},  A_ij ~ N(0, 1)

(the k sign bits packed into one integer; a zero projection counts as +1). Nearby goals share
a code with a probability that falls with their angle seen from ``c``, so the estimator works
in any goal dimension with k numbers of memory per seen code, where a grid grows as
(extent / cell)^g. ``A`` is drawn once from the component's own stream ``ctx.rng("density")``
and saved in the state. Counts live in a sorted array of the codes seen (binary search for
lookups, one insertion per new code).

Deviation: Tang et al. hash raw (or autoencoded) states through the origin; goals are rarely
centred on it (Wall-maze positions are all positive, so hyperplanes through the origin would cut
the maze into thin cones), so the hyperplanes pass through ``center`` (default: the centre of
the env's coverage box when it has one, else the origin).

Nothing happens at episode start, termination or truncation: counts span the whole training.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.errors import UserError

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class SimHashConfig(ConfigModel):
    bits: int = Field(16, ge=1, le=62, description="Hash bits k (granularity of the counts).")
    center: list[float] | None = Field(
        None,
        description="Point the random hyperplanes pass through (one value per goal "
        "dimension); None = centre of the env's coverage box, else the origin.",
    )


class SimHashDensity:
    """SimHash visit counts (Tang et al. 2017): a count per k-bit random-projection code."""

    Config = SimHashConfig

    def __init__(self, config: SimHashConfig, ctx: BuildContext) -> None:
        self.dim = int(ctx.goal_dim)
        self.bits = int(config.bits)
        if config.center is not None:
            if len(config.center) != self.dim:
                raise UserError(
                    f"density.center has {len(config.center)} values but the goals have "
                    f"{self.dim} dimensions; give one per dimension or leave it out."
                )
            center = np.asarray(config.center, dtype=np.float64)
        else:
            center = _coverage_centre(getattr(ctx, "coverage", None), self.dim)
        self.center = center
        rng = ctx.rng("density")
        self.projection = rng.standard_normal((self.bits, self.dim))
        self._weights = np.left_shift(np.int64(1), np.arange(self.bits, dtype=np.int64))
        self.keys = np.zeros(0, dtype=np.int64)  # sorted codes seen
        self.counts = np.zeros(0, dtype=np.float64)

    def codes(self, points: np.ndarray) -> np.ndarray:
        """The k-bit codes [...] of goal points [..., g] as int64."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.shape[-1] != self.dim:
            raise ValueError(f"points have {pts.shape[-1]} coordinates, the goals {self.dim}")
        bits = (pts - self.center) @ self.projection.T >= 0.0
        return bits.astype(np.int64) @ self._weights

    def _find(self, codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pos = np.searchsorted(self.keys, codes)
        found = np.zeros(codes.shape, dtype=bool)
        ok = pos < self.keys.shape[0]
        found[ok] = self.keys[pos[ok]] == codes[ok]
        return pos, found

    def value(self, points: np.ndarray) -> np.ndarray:
        """Counts of the codes of ``points`` [..., g] -> float64 [...] (0 if unseen)."""
        codes = self.codes(points)
        pos, found = self._find(codes)
        out = np.zeros(codes.shape, dtype=np.float64)
        out[found] = self.counts[pos[found]]
        return out

    def increment(self, points: np.ndarray, amount: float = 1.0) -> None:
        """Add ``amount`` to the code of every row of ``points`` [N, g] (repeats add up)."""
        codes = self.codes(np.asarray(points).reshape(-1, self.dim))
        if not codes.shape[0]:
            return
        unique, inverse = np.unique(codes, return_inverse=True)
        add = np.bincount(inverse.reshape(-1), minlength=unique.shape[0]) * float(amount)
        pos, found = self._find(unique)
        self.counts[pos[found]] += add[found]
        if not found.all():
            new = ~found
            self.keys = np.insert(self.keys, pos[new], unique[new])
            self.counts = np.insert(self.counts, pos[new], add[new])

    def visited(self) -> int:
        """Codes with a positive count."""
        return int(np.count_nonzero(self.counts > 0))

    def state_dict(self) -> dict[str, Any]:
        return {
            "projection": self.projection.copy(),
            "center": self.center.copy(),
            "keys": self.keys.copy(),
            "counts": self.counts.copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.projection = np.asarray(state["projection"], dtype=np.float64).copy()
        self.center = np.asarray(state["center"], dtype=np.float64).copy()
        self.keys = np.asarray(state["keys"], dtype=np.int64).copy()
        self.counts = np.asarray(state["counts"], dtype=np.float64).copy()


def _coverage_centre(coverage: Any, dim: int) -> np.ndarray:
    """The centre of a 2-D coverage box when the goals are 2-D positions, else the origin."""
    bounds = getattr(coverage, "bounds", None)
    if bounds is not None and dim == 2 and len(bounds) == 4:
        x0, x1, y0, y1 = (float(v) for v in bounds)
        return np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    return np.zeros(dim, dtype=np.float64)
