"""No relabelling: every sampled transition keeps the goal it was collected for."""

from __future__ import annotations

from typing import Any

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import Sample


class NoRelabelConfig(ConfigModel):
    """No options."""


class NoRelabel:
    """Keep the original goals (no HER)."""

    Config = NoRelabelConfig

    def __init__(self, config: NoRelabelConfig, ctx: Any) -> None:
        pass

    def relabel(self, sample: Sample) -> Sample:
        return sample

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass
