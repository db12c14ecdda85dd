"""RS-DRB: dual replay for exploitation and exploration (Zhang et al.; thesis 3.2.2).

Two storages of the same capacity: the exploitation buffer holds the transitions whose
actions came from the policy (FIFO retention, to follow the current policy) and the
exploration buffer those whose actions did not (``Episode.exploratory``; reservoir
retention, ``reservoir.py``, to keep a diverse record). Of the C mini-batches of an update
phase, n_explore come from the exploration buffer and the rest from the exploitation one:

    change        = mean |mu(s, g) - mu'(s, g)|   over ``probe_size`` exploitation states
    share_explore = clip(change / (change + change_scale), min_explore_share, max_explore_share)
    n_explore     = floor(share_explore * C + 1/2)

so the exploration buffer dominates while the actor still moves away from its target copy
(early training) and the exploitation buffer once it settles; at change = change_scale both
are sampled equally (the floor allows 1e-9 of slack for rounding: 0.15 / 0.2 * 10 gives 8,
not 7). If one buffer is empty, all C come from the other (and no probe is
run). Samples name their storage in ``source`` ("exploit" or "explore").

Episode start, termination and truncation. Storages keep whole episodes so that multi-step
windows stay inside one; an episode's transitions are therefore split into its maximal runs
of policy steps and of exploratory steps, and each run is stored as an episode of its own in
its buffer. A run that ends where the other kind takes over is marked truncated (not
successful): a window bootstraps from the run's last next-state, which is the true next
state, and never crosses into the other buffer. The episode's last run keeps its
``truncated`` / ``success`` bits and its terminal step. An episode without ``exploratory``
flags is all policy steps. Cuts (unstored steps, ``storage.py``) stay with their runs, so a
window ends at a cut inside a run as well.

What is exploratory is the explorer's call (``ActionChoice.exploratory``): option steps of
epsilon_z- and epsilon_t-greedy, and Gaussian-noise actions (``gaussian``, ``count-bonus``);
greedy actor actions are not. Under Gaussian noise on every step every transition is
exploratory and the exploitation buffer stays empty (all C batches then come from the
exploration buffer); the Gaussian explorer's ``noise_probability`` < 1 gives RS-DRB the
greedy steps for its exploitation buffer, the noisy/greedy split of Zhang et al.

Deviations from the paper: the run splitting above (multi-step and longest returns are cut
at every switch between policy and exploratory actions, and HER's ``future`` goals come from
the same run); the mapping from policy change to share is this project's (the thesis says
only that the share follows the change); the share is set once per update phase from a
probe batch of stored states, not from the mini-batches themselves.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field, model_validator

from etgl_cli.config import ConfigModel
from etgl_cli.errors import UserError
from etgl_cli.protocols import Sample
from etgl_cli.returns import network_input
from etgl_cli.seeding import generator_state, set_generator_state
from etgl_cli.storage import Episode
from etgl_plugins.buffers.episodes import evict_oldest_until_fits, split_sample, storage_for
from etgl_plugins.buffers.retention import ReservoirRetention

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

_EPISODE_BITS = ("truncated", "success", "exploratory", "cut")
_STEP_FIELDS = tuple(f.name for f in dataclasses.fields(Episode) if f.name not in _EPISODE_BITS)


class RSDRBConfig(ConfigModel):
    capacity: int = Field(
        500_000, ge=1, description="Capacity of each buffer (exploitation, exploration)."
    )
    change_scale: float = Field(
        0.05,
        gt=0.0,
        description="Policy change (mean |mu - mu'|) at which both buffers are sampled equally.",
    )
    min_explore_share: float = Field(
        0.1, ge=0.0, le=1.0, description="Smallest share of mini-batches from exploration."
    )
    max_explore_share: float = Field(
        0.9, ge=0.0, le=1.0, description="Largest share of mini-batches from exploration."
    )
    probe_size: int = Field(
        256, ge=1, description="Exploitation states on which the policy change is measured."
    )

    @model_validator(mode="after")
    def _shares_ordered(self) -> RSDRBConfig:
        if self.min_explore_share > self.max_explore_share:
            raise ValueError("min_explore_share must not exceed max_explore_share")
        return self


def split_runs(episode: Episode) -> list[tuple[bool, Episode]]:
    """The maximal runs of policy / exploratory steps, each as an episode of its own."""
    length = len(episode)
    flags = episode.exploratory
    if flags is None:
        flags = np.zeros(length, bool)
    flags = np.asarray(flags, bool)
    cuts = np.flatnonzero(flags[1:] != flags[:-1]) + 1
    bounds = [0, *cuts.tolist(), length]
    runs = []
    for start, end in itertools.pairwise(bounds):
        last = end == length
        fields = {f: getattr(episode, f)[start:end] for f in _STEP_FIELDS}
        run = Episode(
            **fields,
            truncated=episode.truncated if last else True,
            success=episode.success if last else False,
            exploratory=flags[start:end].copy(),
            cut=None if episode.cut is None else episode.cut[start:end].copy(),
        )
        runs.append((bool(flags[start]), run))
    return runs


class RSDRBuffer:
    """Exploitation (FIFO) and exploration (reservoir) buffers, split by policy change."""

    Config = RSDRBConfig

    def __init__(self, config: RSDRBConfig, ctx: BuildContext) -> None:
        algorithm = getattr(ctx, "algorithm", None)
        if not callable(getattr(algorithm, "policy_change", None)):
            raise UserError(
                "buffer 'rs-drb' needs an algorithm that reports how much its policy still "
                "changes (policy_change, e.g. 'ddpg'); "
                f"got {type(algorithm).__name__}. Choose another buffer or algorithm."
            )
        self.config = config
        self.algorithm = algorithm
        self.exploit = storage_for(ctx, config.capacity)
        self.explore = storage_for(ctx, config.capacity)
        self.rng = ctx.rng("buffer")
        self.retention = ReservoirRetention(self.explore, self.rng)

    def add_episode(self, episode: Episode) -> None:
        for exploratory, run in split_runs(episode):
            if exploratory:
                self.retention.add(run)
            else:
                evict_oldest_until_fits(self.exploit, len(run))
                self.exploit.insert(run)

    def explore_share(self, change: float) -> float:
        c = self.config
        share = change / (change + c.change_scale)
        return min(max(share, c.min_explore_share), c.max_explore_share)

    def policy_change(self) -> float:
        """Mean |mu - mu'| on a probe batch of exploitation states (with their goals)."""
        storage = self.exploit if len(self.exploit) else self.explore
        slots = storage.sample_uniform(self.rng, self.config.probe_size)
        inputs = network_input(storage.obs[slots], storage.desired[slots])
        return float(self.algorithm.policy_change(inputs))

    def split(self, count: int) -> int:
        """How many of ``count`` mini-batches come from the exploration buffer."""
        if not len(self.explore):
            return 0
        if not len(self.exploit):
            return count
        share = self.explore_share(self.policy_change())
        return min(count, math.floor(share * count + 0.5 + 1e-9))

    def sample_batches(self, count: int, batch_size: int, progress: float) -> list[Sample]:
        return split_sample(
            (self.explore, "explore"),
            (self.exploit, "exploit"),
            self.split(count),
            count,
            self.rng,
            batch_size,
        )

    def feedback(self, sample: Sample, td_error: Any) -> None:
        pass

    def __len__(self) -> int:
        return len(self.exploit) + len(self.explore)

    def state_dict(self) -> dict[str, Any]:
        return {
            "exploit": self.exploit.state_dict(),
            "explore": self.explore.state_dict(),
            "retention": self.retention.state_dict(),
            "rng": generator_state(self.rng),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.exploit.load_state_dict(state["exploit"])
        self.explore.load_state_dict(state["explore"])
        self.retention.load_state_dict(state["retention"])
        set_generator_state(self.rng, state["rng"])
