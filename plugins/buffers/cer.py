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
from etgl_cli.storage import Episode
from etgl_plugins.buffers.retention import RetentionBuffer

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class CERConfig(ConfigModel):
    capacity: int = Field(1_000_000, ge=1, description="Capacity in transitions (FIFO).")


class CERBuffer(RetentionBuffer):
    """Uniform replay plus the newest transition in every mini-batch, FIFO retention."""

    Config = CERConfig
    retention_name = "fifo"

    def __init__(self, config: CERConfig, ctx: BuildContext) -> None:
        super().__init__(config, ctx)
        self.newest = -1  # slot of the newest transition

    def add_episode(self, episode: Episode) -> None:
        ep = self.retention.add(episode)
        if ep is not None:
            self.newest = int(self.storage.episode_slots(ep)[-1])

    def sample_batches(self, count: int, batch_size: int, progress: float) -> list[Sample]:
        out = super().sample_batches(count, batch_size, progress)
        for sample in out if batch_size > 0 else []:
            sample.slots[-1] = self.newest
            sample.goals[-1] = self.storage.desired[self.newest]
        return out

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "newest": self.newest}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.newest = int(state["newest"])
