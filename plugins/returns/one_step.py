"""One-step TD targets: y = r_t + gamma * Q'(s_{t+1}, mu'(s_{t+1})), no bootstrap at a terminal.

DDPG's return (Lillicrap et al. 2016). A terminal step (goal reached) has discount 0; a step
cut by the time limit bootstraps from its next state like any other step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import Sample, Targets
from etgl_cli.returns import to_targets, window_returns

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class OneStepConfig(ConfigModel):
    """No options."""


class OneStepReturns:
    """One-step TD target (DDPG)."""

    Config = OneStepConfig

    def __init__(self, config: OneStepConfig, ctx: BuildContext) -> None:
        self.gamma = ctx.gamma
        self.goal_fns = ctx.goal_fns
        self.bonus = ctx.reward_bonus

    def targets(self, sample: Sample) -> Targets:
        lengths = np.ones(len(sample.slots), np.int64)
        return to_targets(
            sample, window_returns(sample, lengths, self.gamma, self.goal_fns, self.bonus)
        )
