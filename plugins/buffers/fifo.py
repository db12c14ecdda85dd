"""FIFO replay: one episode storage, oldest episodes evicted first, uniform sampling.

The classic DDPG buffer (Lillicrap et al. 2016). Retention works on whole episodes so that
multi-step windows never read an evicted transition (design.md section 4); capacity is
counted in transitions. Sampling is uniform over stored transitions and never changes them.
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


class FIFOConfig(ConfigModel):
    capacity: int = Field(1_000_000, ge=1, description="Capacity in transitions.")


class FIFOBuffer:
    """First in, first out replay over whole episodes, uniform sampling."""

    Config = FIFOConfig

    def __init__(self, config: FIFOConfig, ctx: BuildContext) -> None:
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
