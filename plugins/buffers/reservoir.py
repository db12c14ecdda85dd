"""Reservoir replay: every transition ever seen is kept with about equal probability.

Vitter's Algorithm R (1985) keeps a uniform random subset of a stream; so does giving every
item an i.i.d. uniform key and keeping the ``capacity`` smallest. That random-key form is
adapted here to whole episodes (design.md section 4: windows must never read an evicted
transition), with capacity counted in transitions:

    every episode e offered gets a key u_e ~ U(0, 1), drawn when it arrives;
    the storage holds the longest prefix, in order of increasing key, of all episodes seen
    so far whose total length fits the capacity.

Streaming, this is: remember ``threshold`` = the smallest key ever evicted or rejected. A new
episode with key u >= threshold is rejected (a key before it already failed to fit). Otherwise
it joins, and episodes are evicted largest key first (the new one included, should its key
be the largest) until the rest fits; ``threshold`` becomes the smallest key dropped.

Why it is uniform. A transition is kept iff its episode is. Keys are i.i.d. and drawn
independently of an episode's length and arrival time, and the kept set is a function of the
*set* of (key, length) pairs only, not of the order in which they came, so the probability
that an episode is kept does not depend on when it was inserted (exactly). Nor does it
depend on its length, up to the boundary: an episode of length L is kept iff the episodes of
smaller key plus itself fit, so P(kept) ~ (capacity - L) / n for n transitions seen; long
episodes are disfavoured by at most horizon / capacity relatively (1e-4 at 1e6 transitions and
a 100-step horizon). Until the storage is first full every episode is kept, as in Algorithm R.
Once full, it holds more than capacity - horizon transitions. "Fits" is the storage's
``fits``, which also counts its 32-row pages; with episodes much shorter than a page the page
limit binds first (fewer transitions are kept), and the argument above still holds. An
episode longer than the capacity is skipped without taking part.

Why not the obvious adaptations. Accepting an episode with probability capacity / n and
evicting episodes drawn with probability proportional to their length evicts each transition
with probability proportional to its episode's length, so short episodes survive far longer
(in a simulation with lengths 1..10, a 1-step episode was kept 15x as often as a 10-step one);
evicting episodes uniformly until the new one fits stops early on a long one and so hits long
episodes more often, and both keep the storage below capacity, which favours new episodes.

Episode start, termination and truncation play no part in retention: an episode is stored
whole, with its ``terminated`` flags and its ``truncated`` bit, and sampling is uniform over
the stored transitions (windows read only within an episode).

Deviation from Algorithm R: whole episodes instead of single transitions (above); the
transition-level reservoir keeps exactly ``capacity`` transitions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import Sample
from etgl_cli.seeding import generator_state, set_generator_state
from etgl_cli.storage import Episode, EpisodeStorage
from etgl_plugins.buffers.episodes import storage_for, uniform_sample

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class ReservoirConfig(ConfigModel):
    capacity: int = Field(1_000_000, ge=1, description="Capacity in transitions.")


class ReservoirRetention:
    """Random-key reservoir retention over whole episodes of one storage (see module doc)."""

    def __init__(self, storage: EpisodeStorage, rng: np.random.Generator) -> None:
        self.storage = storage
        self.rng = rng
        self.keys = np.full(len(storage.order), -1.0)  # per episode slot; -1 = not live
        self.threshold = np.inf  # smallest key ever evicted or rejected

    def add(self, episode: Episode) -> int | None:
        """Offer ``episode``: store it (evicting others) or reject it; its slot or None."""
        key = float(self.rng.random())
        if not self.make_room(len(episode), key):
            return None
        ep = self.storage.insert(episode)
        self.keys[ep] = key
        return ep

    def make_room(self, length: int, key: float) -> bool:
        """Evict largest-key episodes until ``length`` fits; False if the newcomer loses."""
        if key >= self.threshold:
            return False
        storage = self.storage
        if length > storage.capacity:  # never fits: not a candidate (capacity < horizon)
            return False
        while not storage.fits(length):
            ep = int(np.argmax(self.keys))
            if self.keys[ep] < key:  # the newcomer has the largest key: it is the one dropped
                self.threshold = key
                return False
            self.threshold = float(self.keys[ep])
            storage.evict(ep)
            self.keys[ep] = -1.0
        return True

    def state_dict(self) -> dict[str, Any]:
        return {"keys": self.keys.copy(), "threshold": float(self.threshold)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.keys[:] = state["keys"]
        self.threshold = float(state["threshold"])


class ReservoirBuffer:
    """Reservoir retention over whole episodes (every transition kept equally likely)."""

    Config = ReservoirConfig

    def __init__(self, config: ReservoirConfig, ctx: BuildContext) -> None:
        self.storage = storage_for(ctx, config.capacity)
        self.rng = ctx.rng("buffer")
        self.retention = ReservoirRetention(self.storage, self.rng)

    def add_episode(self, episode: Episode) -> None:
        self.retention.add(episode)

    def sample_batches(self, count: int, batch_size: int, progress: float) -> list[Sample]:
        return [uniform_sample(self.storage, self.rng, batch_size) for _ in range(count)]

    def feedback(self, sample: Sample, td_error: Any) -> None:
        pass

    def __len__(self) -> int:
        return len(self.storage)

    def state_dict(self) -> dict[str, Any]:
        return {
            "storage": self.storage.state_dict(),
            "retention": self.retention.state_dict(),
            "rng": generator_state(self.rng),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.storage.load_state_dict(state["storage"])
        self.retention.load_state_dict(state["retention"])
        set_generator_state(self.rng, state["rng"])
