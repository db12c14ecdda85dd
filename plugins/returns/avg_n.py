"""Average of the 1..n-step targets (MMDDPG, Meng, Gorbet and Kulic 2020; thesis Fig. 5.6).

For a transition at step t of an episode whose last step is T, K = n windows::

    k_i   = min(i, T - t + 1),  i = 1..n
    y_t^i = sum_{j=0}^{k_i-1} gamma^j r_{t+j} + gamma^(k_i) Q'(s_{t+k_i}, mu'(s_{t+k_i}))
    y_t   = (1/n) sum_{i=1}^{n} y_t^i        (the algorithm averages the K targets)

- Episode start: nothing special; each step starts its own windows.
- Termination (goal reached at step t' inside window i): window i sums rewards up to t' and
  has no bootstrap (discount 0). With a relabelled goal (HER) rewards and success are
  re-evaluated with the env's goal functions and windows stop at the first step that reaches
  the new goal.
- Truncation: windows longer than the T - t + 1 steps left are cut at the episode's last step
  and bootstrap from its last next-state with gamma^(T-t+1). A window never crosses into the
  next episode.

Deviations: near an episode's end the windows i > T - t + 1 are cut to the same window, so
that (shortest-to-the-end) target is counted n - (T - t + 1) + 1 times in the mean; the mean
is always over n targets. Meng et al. use a fixed n for all transitions and do not say how
they handle episode ends. With n = 1 this is ``one-step``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import Sample, Targets
from etgl_cli.returns import to_targets, window_returns

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class AverageNStepConfig(ConfigModel):
    n: int = Field(
        8,
        ge=1,
        le=1000,
        description="Average the 1..n-step targets (MMDDPG's avg8-step is n = 8; at most "
        "1000: each update computes n windows per sample, and past the horizon they all "
        "equal the full return).",
    )


class AverageNStepReturns:
    """Mean of the 1..n-step TD targets (MMDDPG)."""

    Config = AverageNStepConfig

    def __init__(self, config: AverageNStepConfig, ctx: BuildContext) -> None:
        self.n = int(config.n)
        self.gamma = ctx.gamma
        self.goal_fns = ctx.goal_fns
        self.bonus = ctx.reward_bonus

    def targets(self, sample: Sample) -> Targets:
        batch = len(sample.slots)
        parts = [
            window_returns(
                sample, np.full(batch, i, np.int64), self.gamma, self.goal_fns, self.bonus
            )
            for i in range(1, self.n + 1)
        ]
        return to_targets(sample, parts)
