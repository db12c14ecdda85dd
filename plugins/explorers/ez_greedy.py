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

``OptionExplorer`` is the shared machinery (schedule, option queue, counters, state) that
epsilon_t-greedy extends.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Literal

import numpy as np
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import ActionChoice, Obs, Policy, Transition
from etgl_cli.seeding import generator_state, set_generator_state

MAX_OPTION_LENGTH = 100_000
"""Longest epsilon_z-greedy option: far beyond any horizon (100 to 500 steps here)."""


class ScheduleFields(ConfigModel):
    """The epsilon schedule shared by epsilon_z- and epsilon_t-greedy."""

    epsilon: float = Field(1.0, ge=0.0, le=1.0, description="Initial exploration probability.")
    decay: float = Field(
        0.9999988, gt=0.0, le=1.0, description="epsilon *= decay after every decision."
    )
    floor: float = Field(0.01, ge=0.0, le=1.0, description="epsilon never decays below this.")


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


class OptionExplorer:
    """Decisions with probability epsilon of an option (an action sequence run open-loop).

    Subclasses implement ``make_option(obs) -> float32 [L, act_dim]`` (L >= 1).
    """

    def __init__(self, config: ScheduleFields, ctx: Any) -> None:
        self.epsilon = float(config.epsilon)
        self.decay = float(config.decay)
        self.floor = float(config.floor)
        self.low = np.asarray(ctx.action_low, dtype=np.float32)
        self.high = np.asarray(ctx.action_high, dtype=np.float32)
        self.act_dim = int(ctx.act_dim)
        self.span = self.high.astype(np.float64) - self.low
        self.rng = ctx.rng("explorer")
        self.queue: deque[np.ndarray] = deque()
        self.options = 0
        self.decisions = 0

    # ----------------------------------------------------------------- the schedule

    def decide(self) -> bool:
        """One decision: True = explore (probability epsilon); then epsilon decays once."""
        explore = bool(self.rng.random() < self.epsilon)
        self.epsilon = max(self.epsilon * self.decay, self.floor)
        self.decisions += 1
        if explore:
            self.options += 1
        return explore

    def random_action(self) -> np.ndarray:
        """Uniform in the action box (low + span * U[0, 1); ~5x faster than rng.uniform)."""
        return (self.low + self.span * self.rng.random(self.act_dim)).astype(np.float32)

    def make_option(self, obs: Obs) -> np.ndarray:
        raise NotImplementedError

    # ----------------------------------------------------------------- Explorer protocol

    def begin_episode(self, obs: Obs) -> None:
        self.queue.clear()

    def act(self, obs: Obs, policy: Policy) -> ActionChoice:
        if self.queue:
            return ActionChoice(self.queue.popleft(), exploratory=True)
        if self.decide():
            option = self.make_option(obs)
            self.queue.extend(option[1:])
            return ActionChoice(option[0], exploratory=True)
        # A greedy step takes the deterministic action (SAC: its mean, not a sample).
        return ActionChoice(np.asarray(getattr(policy, "greedy", policy)(obs), dtype=np.float32))

    def observe(self, transition: Transition, stored: bool) -> None:
        pass

    def stats(self) -> dict[str, float]:
        return {"epsilon": self.epsilon, "options": float(self.options)}

    def state_dict(self) -> dict[str, Any]:
        queue = np.array(list(self.queue), dtype=np.float32).reshape(-1, self.act_dim)
        return {
            "rng": generator_state(self.rng),
            "epsilon": self.epsilon,
            "options": self.options,
            "decisions": self.decisions,
            "queue": queue,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        set_generator_state(self.rng, state["rng"])
        self.epsilon = float(state["epsilon"])
        self.options = int(state["options"])
        self.decisions = int(state["decisions"])
        self.queue = deque(np.asarray(row, dtype=np.float32) for row in state["queue"])


class EpsilonZGreedy(OptionExplorer):
    """epsilon_z-greedy (Dabney et al. 2021): a random action repeated n ~ z times, else greedy."""

    Config = EZGreedyConfig

    def __init__(self, config: EZGreedyConfig, ctx: Any) -> None:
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
