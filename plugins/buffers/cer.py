"""Combined experience replay (Zhang and Sutton 2017, "A Deeper Look at Experience Replay").

Every mini-batch is ``batch_size - 1`` transitions drawn uniformly from the storage plus the
newest transition (the last row), so the newest data is always learned from at O(1) extra
cost and the buffer's size matters less. Retention is FIFO over whole episodes (``fifo``).

Episode start, termination and truncation: episodes arrive whole, so the newest transition
is the last step of the newest episode (its terminal step when it reached the goal, its
time-limit step when truncated); it is never evicted before the next episode arrives.

Deviations from the paper: CER adds the newest transition after every environment step;
here updates run after each episode (thesis Algorithm 3), so every mini-batch of an update
phase carries that episode's last transition, as the thesis describes (3.2.2). The newest
transition replaces the batch's last uniform row instead of being appended, so the batch
keeps the size the algorithm was configured with.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import Sample
from etgl_cli.seeding import generator_state, set_generator_state
from etgl_cli.storage import Episode
from etgl_plugins.buffers.episodes import evict_oldest_until_fits, storage_for, uniform_sample

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class CERConfig(ConfigModel):
    capacity: int = Field(1_000_000, ge=1, description="Capacity in transitions (FIFO).")


class CERBuffer:
    """Uniform replay plus the newest transition in every mini-batch, FIFO retention."""

    Config = CERConfig

    def __init__(self, config: CERConfig, ctx: BuildContext) -> None:
        self.storage = storage_for(ctx, config.capacity)
        self.rng = ctx.rng("buffer")
        self.newest = -1  # slot of the newest transition

    def add_episode(self, episode: Episode) -> None:
        evict_oldest_until_fits(self.storage, len(episode))
        ep = self.storage.insert(episode)
        self.newest = int(self.storage.episode_slots(ep)[-1])

    def sample_batches(self, count: int, batch_size: int, progress: float) -> list[Sample]:
        out = []
        for _ in range(count):
            sample = uniform_sample(self.storage, self.rng, batch_size)
            if batch_size > 0:
                sample.slots[-1] = self.newest
                sample.goals[-1] = self.storage.desired[self.newest]
            out.append(sample)
        return out

    def feedback(self, sample: Sample, td_error: Any) -> None:
        pass

    def __len__(self) -> int:
        return len(self.storage)

    def state_dict(self) -> dict[str, Any]:
        return {
            "storage": self.storage.state_dict(),
            "newest": self.newest,
            "rng": generator_state(self.rng),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.storage.load_state_dict(state["storage"])
        self.newest = int(state["newest"])
        set_generator_state(self.rng, state["rng"])
