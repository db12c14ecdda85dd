"""Hindsight Experience Replay, strategy ``future`` (Andrychowicz et al. 2017).

Each sampled transition (slot at step t of its episode) is relabelled with probability
``p = 1 - 1/(1 + k)`` (k relabelled goals per original one, in expectation). Its new goal is
the achieved goal *after* a step t' drawn uniformly from t..T of the same episode, i.e. the
``next_achieved`` goal at t' (so t' = t gives a goal reached by the transition itself)::

    g' = achieved_goal(s_{t'+1}),   t' ~ U{t, ..., T}

The relabeller only changes goals and marks the rows in ``Sample.relabelled``; the return
estimator then re-evaluates rewards and success along the whole window with the env's
``compute_reward`` / ``compute_terminated`` for the new goal, and the window stops at the
first step that reaches it. So HER composes with one-step, n-step, longest and avg-n
returns alike (Stable-Baselines3 refuses n-step with HER because it freezes rewards at
insertion).

- Episode start / end: future steps never leave the transition's own episode; the original
  termination or truncation of the episode is irrelevant for a relabelled goal except as the
  place where its windows end (a window that does not reach the new goal by the episode's
  end bootstraps there).
- Draws come from the relabeller's own stream (``ctx.rng("relabel")``): for every batch one
  uniform per row (relabel or not) and one future step per row, so the stream advances by
  the same amount whatever was relabelled.

Deviations: the thesis (Eq. 3.5) describes HER as storing extra transitions for unsuccessful
episodes; like the HER authors' code (OpenAI Baselines' ``her_sampler``), relabelling here
happens when a batch is sampled, for transitions of every episode (successful ones too), with
probability ``1 - 1/(1 + k)``. The buffer and the input sample are never changed: a new
``Sample`` comes back.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.errors import UserError
from etgl_cli.protocols import Sample
from etgl_cli.seeding import generator_state, set_generator_state

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class HERConfig(ConfigModel):
    strategy: Literal["future"] = Field(
        "future",
        description="Where new goals come from: 'future' = an achieved goal later in the "
        "same episode.",
    )
    k: int = Field(
        4,
        ge=0,
        description="Relabelled goals per original one; a row is relabelled with probability "
        "1 - 1/(1 + k) (thesis: 5 on Wall-maze, 4 on the MuJoCo envs; 0 = no relabelling).",
    )


class HERRelabeller:
    """Hindsight Experience Replay (future strategy): goals from later in the episode."""

    Config = HERConfig
    requires = ("goals",)

    def __init__(self, config: HERConfig, ctx: BuildContext) -> None:
        if ctx.goal_fns is None:
            raise UserError(
                "The goal relabeller 'her' needs the environment's goal functions "
                "(compute_reward and compute_terminated) to re-evaluate rewards for new "
                "goals, and this environment has none. Use relabel.name=none, or an "
                "environment with goal functions (e.g. wallmaze)."
            )
        self.strategy = config.strategy
        self.k = int(config.k)
        self.probability = 1.0 - 1.0 / (1.0 + self.k)
        self.rng = ctx.rng("relabel")

    def relabel(self, sample: Sample) -> Sample:
        storage = sample.storage
        chosen = self.rng.random(len(sample.slots)) < self.probability
        future = storage.future_slots(sample.slots, self.rng)
        goals = sample.goals.copy()
        goals[chosen] = storage.next_achieved[future[chosen]]
        return dataclasses.replace(sample, goals=goals, relabelled=sample.relabelled | chosen)

    def state_dict(self) -> dict[str, Any]:
        return {"rng": generator_state(self.rng)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        set_generator_state(self.rng, state["rng"])
