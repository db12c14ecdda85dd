"""Retention policies of one episode storage, by name: FIFO, reservoir and random eviction.

A retention decides which whole episodes make room for a new one (design.md section 4:
windows must never read an evicted transition; capacity is counted in transitions). Each has
``add(episode) -> episode slot | None`` (None: not stored), ``state_dict`` and
``load_state_dict``, and draws only from the buffer's own generator. ``make_retention`` builds
one by name, so a buffer offering a retention option (GDRB's D_beta) gets every policy here;
``RetentionBuffer`` is one storage under one of them, sampled uniformly (the ``fifo``,
``reservoir`` and ``cer`` buffers).

- ``fifo``: evict the oldest episodes until the new one fits (``episodes.evict_oldest_until_fits``).
- ``reservoir``: random-key reservoir over whole episodes (``ReservoirRetention``; the rule
  and why it holds in ``reservoir.py``): every transition of the whole training is kept with
  about equal probability.
- ``random``: while the new episode does not fit, evict a stored episode drawn uniformly
  (the new one always enters). This is the authors' D_beta: in the Wall-maze code behind
  Fig 5.2a a ``deque(maxlen=5e5)`` shuffled every 2.5e5 pushes (1e6 and 5e5 in their later
  multi-environment code), so a push into a full deque drops a random transition of the
  older data.

Why uniform over episodes, not by length. Dropping a random *transition* ends its episode's
life with probability proportional to the episode's length, and it is the transitions'
survival that must match: in a full storage of S transitions and E episodes (mean length
S / E), each insertion of L transitions takes about L / (S / E) draws (Wald's identity: the
stopping rule does not bias the draws' mean length), each of which hits a given episode with
probability 1 / E, so every episode, whatever its length, is evicted at a rate of 1 / S per
transition pushed: the rate at which transition-level random eviction drops any one
transition. Its stored transitions are then aged about exponentially, P(age > a) = exp(-a / S)
in transitions pushed (mean age S), and hold the episodes' length mix as inserted. Drawing
episodes in proportion to their length would evict each transition at a rate proportional to
its episode's length, so short (often successful) episodes would pile up: with lengths 2 and
18 alternating, they would hold half the stored transitions instead of a tenth (a test checks
both numbers).

Deviation from the authors' code: they shuffle once every half capacity of pushes, so the
newest 0-0.5 capacity
transitions are never evicted and each older one survives a period with probability 1/2
(mean age about 0.75 x capacity); here every insertion evicts at random among all older
episodes (mean age about 1 x capacity). Both keep mostly recent data, where a reservoir's
mean age is half the training (3M transitions of 6M).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol

import numpy as np

from etgl_cli.protocols import Sample
from etgl_cli.seeding import generator_state, set_generator_state
from etgl_cli.storage import Episode, EpisodeStorage
from etgl_plugins.buffers.episodes import evict_oldest_until_fits, storage_for, uniform_sample

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

RetentionName = Literal["reservoir", "fifo", "random"]


class Retention(Protocol):
    """Decides which whole episodes of one storage make room for a new one."""

    def add(self, episode: Episode) -> int | None: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class FIFORetention:
    """Oldest episodes out first; the new episode always enters."""

    def __init__(self, storage: EpisodeStorage, rng: np.random.Generator) -> None:
        self.storage = storage

    def add(self, episode: Episode) -> int | None:
        if len(episode) > self.storage.capacity:
            return None
        evict_oldest_until_fits(self.storage, len(episode))
        return self.storage.insert(episode)

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


class ReservoirRetention:
    """Random-key reservoir retention over whole episodes of one storage (``reservoir.py``
    says the rule and why it keeps every transition about equally likely)."""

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


class RandomRetention:
    """Uniformly random stored episodes out until the new one fits (see module doc)."""

    def __init__(self, storage: EpisodeStorage, rng: np.random.Generator) -> None:
        self.storage = storage
        self.rng = rng

    def add(self, episode: Episode) -> int | None:
        storage = self.storage
        length = len(episode)
        if length > storage.capacity:  # never fits (capacity below the horizon)
            return None
        while not storage.fits(length):
            live = np.flatnonzero(storage.order >= 0)  # slot order: reproducible draws
            storage.evict(int(live[int(self.rng.random() * live.shape[0])]))
        return storage.insert(episode)

    def state_dict(self) -> dict[str, Any]:
        return {}  # the generator is the buffer's, saved with it

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass


RETENTIONS: dict[str, type[Any]] = {
    "fifo": FIFORetention,
    "reservoir": ReservoirRetention,
    "random": RandomRetention,
}


def make_retention(name: str, storage: EpisodeStorage, rng: np.random.Generator) -> Retention:
    """The retention ``name`` (``RetentionName``) over ``storage``, drawing from ``rng``."""
    return RETENTIONS[name](storage, rng)


class RetentionBuffer:
    """One episode storage kept by one retention (``retention_name``, ``make_retention``),
    sampled uniformly: the ``fifo``, ``reservoir`` and ``cer`` buffers. A subclass names its
    retention and its ``Config`` (a ``capacity`` in transitions)."""

    retention_name: ClassVar[str]

    def __init__(self, config: Any, ctx: BuildContext) -> None:
        self.storage = storage_for(ctx, config.capacity)
        self.rng = ctx.rng("buffer")
        self.retention = make_retention(self.retention_name, self.storage, self.rng)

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
        # FIFO and CER checkpoints from before this class hold no retention (they have none)
        self.retention.load_state_dict(state.get("retention", {}))
        set_generator_state(self.rng, state["rng"])
