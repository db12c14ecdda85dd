"""FIFO replay: one episode storage, oldest episodes evicted first, uniform sampling.

The classic DDPG buffer (Lillicrap et al. 2016). Retention works on whole episodes so that
multi-step windows never read an evicted transition (design.md section 4); capacity is
counted in transitions. Sampling is uniform over stored transitions and never changes them.
"""

from __future__ import annotations

from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_plugins.buffers.retention import RetentionBuffer


class FIFOConfig(ConfigModel):
    capacity: int = Field(1_000_000, ge=1, description="Capacity in transitions.")


class FIFOBuffer(RetentionBuffer):
    """First in, first out replay over whole episodes, uniform sampling."""

    Config = FIFOConfig
    retention_name = "fifo"
