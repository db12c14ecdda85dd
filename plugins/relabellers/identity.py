"""No relabelling: every sampled transition keeps the goal it was collected for."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import Sample

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class NoRelabelConfig(ConfigModel):
    """No options."""


class NoRelabel:
    """Keep the original goals (no HER)."""

    Config = NoRelabelConfig

    def __init__(self, config: NoRelabelConfig, ctx: BuildContext) -> None:
        pass

    def relabel(self, sample: Sample) -> Sample:
        return sample

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass
