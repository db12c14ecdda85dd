"""B_M, the replay-buffer model of epsilon_t-greedy (thesis 4.1, Eq. 4.1, Figure 4.2).

Observed transitions (s, a, r, s'') are grouped: a transition joins the group g whose first
state s_g is nearest, d(s, s_g) = ||s - s_g||_2 < delta (ties broken at random), else it
starts a new group with s_g = s. Expanding a tree node s_x finds s_x's group the same way and
draws one of its transitions (s', a, r, s'') uniformly: the child is s'' reached with a, by

    T(s_x, a) ~ T(s', a)                                                         (Eq. 4.1)

A node with no group within delta is a frontier (the tree search ends its option there with one
random action). The explorer builds B_M itself from the transitions it observes (the real,
stored ones), so data still flows one way and it never reads the replay buffer.

Which state vector. ``key`` is what the caller groups on (``group_on``: the achieved goal by
default, as the authors' code, which grouped by position; the full observation; or a point
the env declares in it, such as a hand where the achieved goal is an object at rest). The
positions alone decide the density phi, but for the MuJoCo robot the observation also holds the
heading (which decides where an action goes) and velocities (nearly irrelevant to the kinematic
step, and ranging over +-10, so with delta = 0.2 an L2 ball over them almost never holds a second
transition). Grouping on the position follows the authors and keeps groups populated; grouping
on the observation makes Eq. 4.1 more exact at the price of far more, far emptier groups.

Lookups use a spatial hash: the first min(D, 2) coordinates of a key cut into cells of side
delta. Any group within delta of a key lies in the 3 x 3 block of cells around the key's cell
(a coordinate differs by less than delta), so the candidates are exact, in O(1).

Memory cap: each group keeps at most ``max_group_size`` transitions, a uniform sample of the
ones it was offered (reservoir sampling, Algorithm R; the authors kept 80 per cell, replacing
at random); at most ``max_groups`` groups exist, after which a transition with no group within
delta is dropped. Memory is groups x max_group_size x (act + key + goal dims) x 4 bytes
(Wall-maze, delta 0.1: about 10^4 groups, 13 MB when every group is full); construction
checks that max_groups full groups would fit in memory.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from etgl_cli.errors import check_memory

HASH_DIMS = 2
"""Coordinates of a key the spatial hash uses."""


class BufferModel:
    """Transition groups of radius delta, with reservoir-capped groups and an O(1) lookup."""

    def __init__(
        self,
        key_dim: int,
        act_dim: int,
        goal_dim: int,
        delta: float,
        max_group_size: int,
        max_groups: int,
        key_is_goal: bool,
    ) -> None:
        self.key_dim, self.act_dim, self.goal_dim = key_dim, act_dim, goal_dim
        self.delta = float(delta)
        self.max_group_size = int(max_group_size)
        self.max_groups = int(max_groups)
        self.key_is_goal = key_is_goal
        goal_dim_stored = 0 if key_is_goal else goal_dim
        per_group = 8 * key_dim + 8 + 4 * max_group_size * (act_dim + key_dim + goal_dim_stored)
        check_memory(
            float(max_groups) * per_group,
            f"The replay-buffer model B_M ({max_groups:,} groups of up to {max_group_size:,} "
            "transitions)",
            "lower explorer.max_groups or explorer.max_group_size",
        )
        self.hash_dims = min(key_dim, HASH_DIMS)
        self._offsets = list(itertools.product((-1, 0, 1), repeat=self.hash_dims))
        self.groups = 0
        self._alloc(16)
        self.grid: dict[tuple[int, ...], list[int]] = {}
        self._first: list[list[float]] = []  # first states as floats, for ``find``

    def _alloc(self, capacity: int) -> None:
        m = self.max_group_size
        old = self.groups
        first = np.zeros((capacity, self.key_dim), dtype=np.float64)
        seen = np.zeros(capacity, dtype=np.int64)
        action = np.zeros((capacity, m, self.act_dim), dtype=np.float32)
        next_key = np.zeros((capacity, m, self.key_dim), dtype=np.float32)
        goal_dim = 0 if self.key_is_goal else self.goal_dim
        next_goal = np.zeros((capacity, m, goal_dim), dtype=np.float32)
        if old:
            first[:old], seen[:old] = self.first[:old], self.seen[:old]
            action[:old], next_key[:old] = self.action[:old], self.next_key[:old]
            next_goal[:old] = self.next_goal[:old]
        self.first, self.seen, self.action = first, seen, action
        self.next_key, self.next_goal = next_key, next_goal

    def _cell_of(self, point: list[float]) -> tuple[int, ...]:
        return tuple(math.floor(v / self.delta) for v in point[: self.hash_dims])

    def find(self, key: np.ndarray, rng: np.random.Generator) -> int:
        """The group of ``key``: nearest first state within delta (ties at random), or -1."""
        point = np.asarray(key, dtype=np.float64).reshape(-1).tolist()
        cell = self._cell_of(point)
        grid, first = self.grid, self._first
        best, ties = self.delta, []
        for offset in self._offsets:
            ids = grid.get(tuple(c + o for c, o in zip(cell, offset, strict=True)))
            for group in ids or ():  # a handful: first states lie >= delta apart
                dist = math.dist(point, first[group])
                if dist < best:
                    best, ties = dist, [group]
                elif dist == best and ties:
                    ties.append(group)
        if not ties:
            return -1
        return ties[0] if len(ties) == 1 else ties[int(rng.random() * len(ties))]

    def add(
        self,
        key: np.ndarray,
        action: np.ndarray,
        next_key: np.ndarray,
        next_goal: np.ndarray,
        rng: np.random.Generator,
    ) -> int:
        """Add one transition; returns its group, or -1 if it was dropped (groups full)."""
        group = self.find(key, rng)
        if group < 0:
            if self.groups >= self.max_groups:
                return -1
            if self.groups == self.first.shape[0]:
                self._alloc(2 * self.first.shape[0])
            group = self.groups
            self.groups += 1
            self.first[group] = key
            point = self.first[group].tolist()
            self._first.append(point)
            self.grid.setdefault(self._cell_of(point), []).append(group)
        seen = int(self.seen[group])
        # Algorithm R: once full, keep the new one with probability M / (seen + 1)
        slot = seen if seen < self.max_group_size else int(rng.random() * (seen + 1))
        self.seen[group] = seen + 1
        if slot < self.max_group_size:
            self.action[group, slot] = action
            self.next_key[group, slot] = next_key
            if not self.key_is_goal:
                self.next_goal[group, slot] = next_goal
        return group

    def size(self, group: int) -> int:
        """Transitions held by ``group``."""
        return min(int(self.seen[group]), self.max_group_size)

    def sample(
        self, group: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One transition of ``group`` uniformly: (action, next key, next achieved goal)."""
        slot = int(rng.random() * self.size(group))
        next_key = self.next_key[group, slot]
        goal = next_key if self.key_is_goal else self.next_goal[group, slot]
        return self.action[group, slot], next_key, goal

    def transitions(self) -> int:
        return int(sum(self.size(g) for g in range(self.groups)))

    def state_dict(self) -> dict[str, Any]:
        n = self.groups
        return {
            "first": self.first[:n].copy(),
            "seen": self.seen[:n].copy(),
            "action": self.action[:n].copy(),
            "next_key": self.next_key[:n].copy(),
            "next_goal": self.next_goal[:n].copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(np.asarray(state["seen"]).shape[0])
        self.groups = 0
        self._alloc(max(16, n))
        self.groups = n
        self.first[:n] = state["first"]
        self.seen[:n] = state["seen"]
        self.action[:n] = state["action"]
        self.next_key[:n] = state["next_key"]
        self.next_goal[:n] = state["next_goal"]
        self.grid, self._first = {}, []
        for group in range(n):
            point = self.first[group].tolist()
            self._first.append(point)
            self.grid.setdefault(self._cell_of(point), []).append(group)
