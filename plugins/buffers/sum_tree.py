"""A sum tree in one numpy array: O(log N) prefix-sum search and update, vectorised per batch.

Node 1 is the root; node i has children 2i and 2i + 1; the ``leaves`` leaves (a power of two
>= size) are nodes ``leaves + slot``. Each internal node holds the sum of its children, always
recomputed from them (never adjusted by differences), so rounding errors do not accumulate.
Updates and searches move a whole batch one level at a time: log2(leaves) numpy steps.
"""

from __future__ import annotations

import numpy as np


class SumTree:
    """Non-negative values over ``size`` slots with totals, prefix-sum search and sampling."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError("size must be >= 1")
        self.size = size
        self.leaves = 1 << max(size - 1, 0).bit_length()
        self.depth = self.leaves.bit_length() - 1
        self.tree = np.zeros(2 * self.leaves, np.float64)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def get(self, slots: np.ndarray) -> np.ndarray:
        return self.tree[self.leaves + np.asarray(slots, np.int64)]

    def values(self) -> np.ndarray:
        """All leaf values, one per slot (a view)."""
        return self.tree[self.leaves : self.leaves + self.size]

    def update(self, slots: np.ndarray, values: np.ndarray | float) -> None:
        """Set the leaves of ``slots`` (the last value wins for repeated slots)."""
        slots = np.asarray(slots, np.int64)
        if slots.size == 0:
            return
        values = np.broadcast_to(np.asarray(values, np.float64), slots.shape)
        if (values < 0).any() or not np.isfinite(values).all():
            raise ValueError("sum tree values must be finite and >= 0")
        node = self.leaves + slots
        self.tree[node] = values
        for _ in range(self.depth):
            node = np.unique(node >> 1)
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]

    def rebuild(self) -> None:
        """Recompute every internal node from the leaves (after loading leaf values)."""
        for level in range(self.depth - 1, -1, -1):
            node = np.arange(1 << level, 2 << level)
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]

    def find(self, values: np.ndarray) -> np.ndarray:
        """For each v in [0, total): the slot i with prefix(i) <= v < prefix(i) + value(i).

        Zero-valued slots are never returned (a subtree of sum 0 is never entered), even when
        rounding puts v at or past the total.
        """
        v = np.array(values, np.float64, copy=True)
        node = np.ones(v.shape, np.int64)
        for _ in range(self.depth):
            left = 2 * node
            left_sum = self.tree[left]
            right = (v >= left_sum) & (self.tree[left + 1] > 0)
            right |= left_sum <= 0
            v -= np.where(right, left_sum, 0.0)
            node = left + right
        return node - self.leaves

    def sample(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """``count`` slots drawn with probability value / total, stratified (Schaul et al.)."""
        total = self.total
        if total <= 0:
            raise RuntimeError("cannot sample from a sum tree whose total is 0")
        v = (np.arange(count) + rng.random(count)) * (total / count)
        return self.find(np.minimum(v, np.nextafter(total, 0.0)))
