"""What the episode buffers share: a storage shaped for the run, eviction of the oldest
episodes, and uniform sampling (FIFO, reservoir, GDRB, RS-DRB, CER and PER build on them)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from etgl_cli.errors import UserError
from etgl_cli.protocols import Sample
from etgl_cli.storage import EpisodeStorage

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


def storage_for(ctx: BuildContext, capacity: int) -> EpisodeStorage:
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


def split_sample(
    first: tuple[EpisodeStorage, str],
    second: tuple[EpisodeStorage, str],
    n_first: int,
    count: int,
    rng: np.random.Generator,
    batch_size: int,
) -> list[Sample]:
    """``count`` uniform mini-batches, the first ``n_first`` from ``first``'s storage and the
    rest from ``second``'s, each marked with its storage's name (two-buffer schemes: GDRB's
    D_beta / D_e, RS-DRB's explore / exploit)."""
    out = []
    for i in range(count):
        storage, source = first if i < n_first else second
        sample = uniform_sample(storage, rng, batch_size)
        sample.source = source
        out.append(sample)
    return out
