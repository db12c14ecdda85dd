"""n-step TD targets, cut at the episode's end (thesis Eq. 3.4; Sutton and Barto 2018, 7.1).

For a transition at step t of an episode whose last step is T::

    k = min(n, T - t + 1)
    y_t = sum_{j=0}^{k-1} gamma^j r_{t+j} + gamma^k Q'(s_{t+k}, mu'(s_{t+k}))

- Episode start: nothing special; every step t starts its own window (no padding before t=0).
- Termination (the goal is reached at step t' inside the window): the sum stops at t' and the
  target has no bootstrap (discount 0). With a relabelled goal (HER) rewards and success are
  re-evaluated along the window with the env's ``compute_reward`` / ``compute_terminated``,
  so the window stops at the first step that reaches the *new* goal.
- Truncation (time limit): the window is cut at the episode's last step T and bootstraps from
  its last next-state s_{T+1} with gamma^k, k = T - t + 1. A window never crosses into the
  next episode.

Deviations: none from Eq. 3.4. Unlike Stable-Baselines3, n-step composes with HER, because
returns are computed at sampling time for the (possibly relabelled) goal. With n = 1 this is
``one-step``; with n >= the horizon it is ``longest``.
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


class NStepConfig(ConfigModel):
    n: int = Field(5, ge=1, description="Steps per window (cut at the episode's end).")


class NStepReturns:
    """n-step TD target (Eq. 3.4), windows cut at the episode's end."""

    Config = NStepConfig

    def __init__(self, config: NStepConfig, ctx: BuildContext) -> None:
        self.n = int(config.n)
        self.gamma = ctx.gamma
        self.goal_fns = ctx.goal_fns
        self.bonus = ctx.reward_bonus

    def targets(self, sample: Sample) -> Targets:
        lengths = np.full(len(sample.slots), self.n, np.int64)
        return to_targets(
            sample, window_returns(sample, lengths, self.gamma, self.goal_fns, self.bonus)
        )
