"""Longest n-step return: every window runs to the episode's end (thesis 4.5, Eq. 4.3).

For a transition at step t of an episode whose last step is T (k = T - t + 1 steps)::

    R_t = sum_{j=0}^{T-t} gamma^j r_{t+j}
    y_t = R_t                                            successful episode (s_{T+1} is a goal)
    y_t = R_t + gamma^(T-t+1) Q'(s_{T+1}, mu'(s_{T+1}))   truncated by the time limit

- Episode start: nothing special; the first step's window is the whole episode.
- Termination (success at T): the Monte-Carlo return, no bootstrap (discount 0), so the
  success reward reaches every transition of the episode in one update.
- Truncation: every transition bootstraps from the same state, the episode's last
  next-state s_{T+1}, with discount gamma^(T-t+1).
- With a relabelled goal (HER) rewards and success are re-evaluated along the window with the
  env's ``compute_reward`` / ``compute_terminated``; the window stops at the first step that
  reaches the new goal (Monte-Carlo return up to there, discount 0).

Paper: the ETGL-DDPG thesis, section 4.5 (Eq. 4.3, Algorithm 3); the idea follows A3C's
t_max returns (Mnih et al. 2016) without the t_max cap.

Deviations: Algorithm 3 writes the bootstrap factor as a bare gamma; we use gamma^(T-t+1),
the number of steps, as in Eq. 4.3 (Algorithm 3's gamma is a typo). Eq. 4.3's truncated case
(sum to T-t-1 plus gamma^(T-t) Q(s_T, a_T)) indexes s_T as the state after the last reward;
here T is always the last *step* (as in the success case), so the truncated sum includes
r_T and bootstraps from next_obs at T with gamma^(T-t+1): the same target, one index apart.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import Sample, Targets
from etgl_cli.returns import to_targets, window_returns

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class LongestConfig(ConfigModel):
    """No options: the window always runs to the episode's end."""


class LongestNStepReturns:
    """Longest n-step return (ETGL, Eq. 4.3): Monte-Carlo to the episode's end."""

    Config = LongestConfig

    def __init__(self, config: LongestConfig, ctx: BuildContext) -> None:
        self.gamma = ctx.gamma
        self.goal_fns = ctx.goal_fns
        self.bonus = ctx.reward_bonus

    def targets(self, sample: Sample) -> Targets:
        lengths = sample.storage.remaining(sample.slots)  # T - t + 1
        return to_targets(
            sample, window_returns(sample, lengths, self.gamma, self.goal_fns, self.bonus)
        )
