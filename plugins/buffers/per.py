"""Prioritised experience replay, proportional variant (Schaul et al. 2016).

Transition i is sampled with probability and importance weight

    P(i) = p_i^alpha / sum_k p_k^alpha,        w_i = (N * P(i))^-beta / max_j w_j

where N is the number of stored transitions, p_i = |delta_i| + eps after transition i was
last replayed with TD error delta_i, and new transitions get the largest p seen so far (1 at
the start), so each is replayed at least about once. beta is annealed linearly from
``beta0`` at the start of training to 1 at the end (``progress`` = frames done / total).
The p^alpha live in a sum tree over the storage's slots (``sum_tree.py``): sampling and
updating cost O(log N) per transition, vectorised over the batch; sampling is stratified
(one draw in each of ``batch_size`` equal ranges of the total, as in the paper). An update
phase's batches are drawn one at a time (``LazyBatches``), each after the update on the one
before, so every batch sees the priorities of the updates before it, as in the paper.

Retention is FIFO over whole episodes (like ``fifo``); the buffer evicts itself so that it
can set the priority of every freed slot to 0, and a slot of priority 0 is never drawn.
Episode start, termination and truncation play no part: an episode is stored whole and its
transitions are prioritised one by one; windows read only within an episode.

Deviations from the paper: the weights are normalised by the largest weight in the
mini-batch (Schaul et al.'s Algorithm 1, line 10, read per batch; OpenAI baselines divides by
the weight of the least likely stored transition instead); ``feedback`` ignores rows whose
slot was evicted since sampling (the loop never evicts in between); with K windows per row
(avg-n) the TD error is that of the averaged target, as the algorithm reports it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import LazyBatches, Sample
from etgl_cli.seeding import generator_state, set_generator_state
from etgl_cli.storage import Episode
from etgl_plugins.buffers.episodes import storage_for
from etgl_plugins.buffers.sum_tree import SumTree

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class PERConfig(ConfigModel):
    capacity: int = Field(1_000_000, ge=1, description="Capacity in transitions (FIFO).")
    alpha: float = Field(0.6, ge=0.0, description="Priority exponent; 0 is uniform sampling.")
    beta0: float = Field(
        0.4, ge=0.0, le=1.0, description="Importance-weight exponent at the start; 1 at the end."
    )
    eps: float = Field(1e-6, gt=0.0, description="Added to |TD error| so no priority is 0.")


def to_numpy(x: Any) -> np.ndarray:
    """A torch tensor (any device) or array-like as a numpy array."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


class PERBuffer:
    """Prioritised replay (proportional, sum tree), FIFO retention over whole episodes."""

    Config = PERConfig

    def __init__(self, config: PERConfig, ctx: BuildContext) -> None:
        self.config = config
        self.storage = storage_for(ctx, config.capacity)
        self.tree = SumTree(len(self.storage.reward))
        self.rng = ctx.rng("buffer")
        self.max_priority = 1.0

    def add_episode(self, episode: Episode) -> None:
        storage = self.storage
        length = len(episode)
        while not storage.fits(length):
            live = np.flatnonzero(storage.order >= 0)
            ep = int(live[np.argmin(storage.order[live])])  # the oldest, in O(episodes)
            slots = storage.episode_slots(ep)
            storage.evict(ep)
            self.tree.update(slots, 0.0)
        ep = storage.insert(episode)
        slots = storage.episode_slots(ep)
        self.tree.update(slots, self.max_priority**self.config.alpha)

    def beta(self, progress: float) -> float:
        b0 = self.config.beta0
        return b0 + (1.0 - b0) * min(max(progress, 0.0), 1.0)

    def sample_batches(self, count: int, batch_size: int, progress: float) -> LazyBatches:
        """Each batch drawn when the loop reads it, after the update on the one before, so
        it sees the priorities that update set (Schaul et al.'s Algorithm 1)."""
        beta = self.beta(progress)
        n = len(self.storage)  # nothing is stored during an update phase
        return LazyBatches(count, lambda: self.draw(batch_size, beta, n))

    def draw(self, batch_size: int, beta: float, n: int) -> Sample:
        """One stratified mini-batch from the priorities as they are now, with its weights."""
        slots = self.tree.sample(self.rng, batch_size)
        prob = self.tree.get(slots) / self.tree.total
        weights = (n * prob) ** -beta
        weights /= weights.max()
        return Sample(
            self.storage,
            slots,
            self.storage.desired[slots],
            np.zeros(batch_size, bool),
            weights=weights.astype(np.float32),
        )

    def feedback(self, sample: Sample, td_error: Any) -> None:
        if td_error is None:
            return
        priority = np.abs(to_numpy(td_error).astype(np.float64).reshape(len(sample.slots)))
        priority += self.config.eps
        live = self.storage.slot_episode[sample.slots] >= 0
        self.tree.update(sample.slots[live], priority[live] ** self.config.alpha)
        if live.any():
            self.max_priority = max(self.max_priority, float(priority[live].max()))

    def __len__(self) -> int:
        return len(self.storage)

    def state_dict(self) -> dict[str, Any]:
        rows = self.storage.high_water * self.storage.page
        return {
            "storage": self.storage.state_dict(),
            "priorities": self.tree.values()[:rows].copy(),
            "max_priority": self.max_priority,
            "rng": generator_state(self.rng),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.storage.load_state_dict(state["storage"])
        leaves = self.tree.values()
        leaves[:] = 0.0
        leaves[: len(state["priorities"])] = state["priorities"]
        self.tree.rebuild()
        self.max_priority = float(state["max_priority"])
        set_generator_state(self.rng, state["rng"])
