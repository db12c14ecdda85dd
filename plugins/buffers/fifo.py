"""FIFO replay: one episode storage, oldest episodes evicted first, uniform sampling.

The classic DDPG buffer (Lillicrap et al. 2016). Retention works on whole episodes so that
multi-step windows never read an evicted transition (design.md section 4); capacity is
counted in transitions. Sampling is uniform over stored transitions and never changes them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.errors import UserError
from etgl_cli.protocols import Sample
from etgl_cli.seeding import generator_state, set_generator_state
from etgl_cli.storage import Episode, EpisodeStorage


class FIFOConfig(ConfigModel):
    capacity: int = Field(1_000_000, ge=1, description="Capacity in transitions.")


def storage_for(ctx: Any, capacity: int) -> EpisodeStorage:
    """An episode storage shaped for the run's env; it must hold one episode and one batch.

    The storage also checks that it would fit in memory once full (``EpisodeStorage``).
    """
    if capacity < ctx.horizon:
        raise UserError(
            f"A buffer capacity of {capacity} transitions cannot hold one episode of "
            f"'{ctx.env_name}' ({ctx.horizon} steps); use a capacity of at least {ctx.horizon}."
        )
    batch_size = getattr(ctx, "batch_size", 1)
    if capacity < batch_size:
        raise UserError(
            f"A buffer capacity of {capacity} transitions is smaller than the batch size "
            f"schedule.batch_size = {batch_size}; use a capacity of at least {batch_size} or "
            f"a batch of at most {capacity}."
        )
    return EpisodeStorage(capacity, ctx.obs_dim, ctx.goal_dim, ctx.act_dim, ctx.horizon)


def evict_oldest_until_fits(storage: EpisodeStorage, length: int) -> None:
    """Evict the oldest episodes until one of ``length`` steps fits; ValueError if even an
    empty storage could not hold it (``storage_for`` refuses such capacities up front)."""
    while not storage.fits(length):
        live = np.flatnonzero(storage.order >= 0)
        if not len(live):
            raise ValueError(
                f"an episode of {length} steps does not fit in an empty storage of "
                f"{storage.capacity} transitions"
            )
        storage.evict(int(live[np.argmin(storage.order[live])]))  # the oldest, without a sort


def uniform_sample(storage: EpisodeStorage, rng: np.random.Generator, batch_size: int) -> Sample:
    slots = storage.sample_uniform(rng, batch_size)
    return Sample(storage, slots, storage.desired[slots], np.zeros(batch_size, bool))


class FIFOBuffer:
    """First in, first out replay over whole episodes, uniform sampling."""

    Config = FIFOConfig

    def __init__(self, config: FIFOConfig, ctx: Any) -> None:
        self.storage = storage_for(ctx, config.capacity)
        self.rng = ctx.rng("buffer")

    def add_episode(self, episode: Episode) -> None:
        evict_oldest_until_fits(self.storage, len(episode))
        self.storage.insert(episode)

    def sample_batches(self, count: int, batch_size: int, progress: float) -> list[Sample]:
        return [uniform_sample(self.storage, self.rng, batch_size) for _ in range(count)]

    def feedback(self, sample: Sample, td_error: Any) -> None:
        pass

    def __len__(self) -> int:
        return len(self.storage)

    def state_dict(self) -> dict[str, Any]:
        return {"storage": self.storage.state_dict(), "rng": generator_state(self.rng)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.storage.load_state_dict(state["storage"])
        set_generator_state(self.rng, state["rng"])
