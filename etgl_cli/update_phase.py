"""The bookkeeping of Algorithm 3's update phase, shared by a trial and a population: how many
updates an episode earns (``schedule.updates_per_episode``, ``update_scale``, ``update_every``),
the mini-batches they take from the buffer, and the one check per phase that their losses
stayed finite."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import torch

from etgl_cli.build import Components
from etgl_cli.config import ScheduleConfig
from etgl_cli.trial_state import LoopState
from etgl_cli.trial_stops import NonFiniteError


def updates_due(comps: Components, state: LoopState, schedule: ScheduleConfig, length: int) -> int:
    """The updates an episode of ``length`` stored frames earns (none during warm-up or from
    an empty buffer); a fraction earned carries over to the next episode."""
    if state.frames < schedule.warmup or not len(comps.buffer):
        return 0
    if schedule.update_every is not None:
        state.update_credit += length / schedule.update_every
    elif schedule.update_scale == "frames":
        state.update_credit += schedule.updates_per_episode * length / comps.ctx.horizon
    else:
        return schedule.updates_per_episode
    count = int(state.update_credit)
    state.update_credit -= count
    return count


def due_batches(
    comps: Components, state: LoopState, schedule: ScheduleConfig, length: int
) -> Sequence[Any]:
    """The mini-batches this update phase takes (none during warm-up), read in order: a
    buffer may draw each when it is read (``LazyBatches``: PER)."""
    count = updates_due(comps, state, schedule, length)
    if not count:
        return []
    progress = min(state.frames / schedule.frames, 1.0)
    return comps.buffer.sample_batches(count, schedule.batch_size, progress)


def check_losses(state: LoopState, kept: Callable[[], str]) -> None:
    """One sync per episode (not per update): a NaN or inf anywhere makes the sum non-finite.
    ``kept``: what the run folder keeps, for the message."""
    sums = state.loss_sums
    if not sums:
        return
    values = torch.stack([torch.as_tensor(v, dtype=torch.float64) for v in sums.values()])
    if bool(torch.isfinite(values).all()):
        return
    bad = [k for k, v in sums.items() if not math.isfinite(float(v))]
    raise NonFiniteError(
        f"The {' and '.join(bad)} became non-finite (NaN or inf) in the updates after "
        f"episode {state.episodes:,}, at frame {state.frames:,}, so the run "
        f"stopped. {kept()} Lower the learning rates (algo.actor_lr, "
        "algo.critic_lr) or check the reward scale, then start a new run."
    )
