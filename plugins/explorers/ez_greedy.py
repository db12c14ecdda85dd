"""epsilon_z-greedy (Dabney, Ostrovski and Barreto 2021, "Temporally-extended epsilon-greedy").

At every decision, with probability epsilon the explorer picks one uniformly random action
omega in the action box and a duration n ~ z, and repeats omega for n steps (an option,
executed open-loop); otherwise it takes the greedy actor action mu(s, g) (no noise):

    z(n) = 1{n <= N} / N                          (distribution = "uniform", thesis Table 5.3)
    z(n) = n^-mu / sum_{m=1}^{N} m^-mu, n <= N     (distribution = "zeta", mu = 2)

with N = ``budget`` (10 Wall-maze, 15 MuJoCo). epsilon starts at ``epsilon`` (1) and after
every decision becomes max(epsilon * decay, floor): a greedy step is one decision, and so is a
whole option, however long (the authors' code decays once per ``get_action`` call, which
returns either one greedy action or a whole option).

Episode start: any unfinished option is dropped (the queue is per episode); termination and
truncation end the episode, and with it the option. Option actions come marked
``exploratory=True``; greedy actions are not.

Deviations: the zeta distribution is truncated at ``budget`` (Dabney et al. also cap durations;
an untruncated zeta with mu = 2 has an infinite mean, and N bounds the option length as in
epsilon_t-greedy). The authors' code takes the (untrained) actor's action during warm-up; here
the schedule runs from the first frame (the explorer does not know about warm-up, and thesis
Algorithm 2 has no such case).

``OptionExplorer`` (``options.py``) is the machinery (schedule, option queue, counters, state)
it shares with epsilon_t-greedy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field

from etgl_cli.protocols import Obs
from etgl_plugins.explorers.options import OpenLoopExplorer, ScheduleFields

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

MAX_OPTION_LENGTH = 100_000
"""Longest epsilon_z-greedy option: far beyond any horizon (100 to 500 steps here)."""


class EZGreedyConfig(ScheduleFields):
    budget: int = Field(
        10,
        ge=1,
        le=MAX_OPTION_LENGTH,
        description=f"N: the longest option (repeat count; at most {MAX_OPTION_LENGTH:,}, "
        "options are cut at the episode's end anyway).",
    )
    distribution: Literal["uniform", "zeta"] = Field(
        "uniform", description="Duration law z on 1..N: uniform, or zeta n^-mu truncated at N."
    )
    mu: float = Field(2.0, gt=0.0, description="Exponent of the zeta duration law.")


class EpsilonZGreedy(OpenLoopExplorer):
    """epsilon_z-greedy (Dabney et al. 2021): a random action repeated n ~ z times, else greedy."""

    Config = EZGreedyConfig

    @classmethod
    def budget_settings(cls, budget: int) -> dict[str, Any]:
        """``etgl coverage``'s budget N: the longest option, ``budget``."""
        return {"budget": budget}

    def __init__(self, config: EZGreedyConfig, ctx: BuildContext) -> None:
        super().__init__(config, ctx)
        self.budget = int(config.budget)
        self.distribution = config.distribution
        n = np.arange(1, self.budget + 1, dtype=np.float64)
        weights = np.ones_like(n) if config.distribution == "uniform" else n ** -float(config.mu)
        self.probabilities = weights / weights.sum()

    def duration(self) -> int:
        """n ~ z on 1..budget."""
        if self.distribution == "uniform":
            return int(self.rng.integers(1, self.budget + 1))
        return int(self.rng.choice(self.budget, p=self.probabilities)) + 1

    def make_option(self, obs: Obs) -> np.ndarray:
        n = self.duration()
        return np.repeat(self.random_action()[None], n, axis=0)
