"""epsilon_t-greedy (thesis 4.1-4.2, Algorithms 1-2): epsilon-greedy whose exploratory move is
an option found by a density tree search.

The decisions behind it, with what was measured for them: docs/design-notes.md
("epsilon_t-greedy").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field, field_validator

from etgl_cli.config import applies_when
from etgl_cli.errors import UserError
from etgl_cli.protocols import ActionChoice, Obs, Transition
from etgl_cli.returns import GoalFunctions
from etgl_plugins.densities import DEFAULT_DENSITY, validate_density_spec
from etgl_plugins.explorers.buffer_trees import BufferTreeModel
from etgl_plugins.explorers.env_trees import EnvTreeModel
from etgl_plugins.explorers.options import OptionExplorer, ScheduleFields
from etgl_plugins.explorers.realtime_trees import RealtimeTreeModel
from etgl_plugins.explorers.tree_search import (
    SEARCH_ENDS,
    LeastRule,
    StopRule,
    TreeModel,
    TreeResult,
    TreeSetup,
)

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

SEARCH_STATS = {reason: "search_" + reason.replace("-", "_") for reason in SEARCH_ENDS}
"""Stats key of each way a search ends (``search_goal``, ..., ``search_least_phi``)."""


class ETGreedyConfig(ScheduleFields):
    budget: int = Field(
        20, ge=1, le=100_000, description="Tree budget N: nodes added per search (1 to 100,000)."
    )
    stop: StopRule = Field(
        "unvisited",
        description="When a search stops before N nodes: unvisited (thesis Algorithm 1: at "
        "the first child with phi = 0), goal (the authors' code: never at phi = 0, their "
        "visit grid starts at 0.01; at the first new node that reaches the desired goal, by "
        "the env's compute_terminated) or both (whichever comes first). Otherwise: the first "
        "node of least phi, or a random non-root node if that is the root.",
    )
    least: LeastRule = Field(
        "first",
        description="Which node of least phi a full tree returns: first (thesis: the first "
        "one, if strictly below the root's phi; else a random non-root node) or last (the "
        "authors' code, a <= test from the root: the last one, if at most the root's).",
    )
    model: Literal["env", "buffer", "realtime"] = Field(
        "env",
        description="Tree model: env (perfect model), buffer (B_M, Eq. 4.1) or realtime "
        "(grown in the real env; reversible envs).",
    )
    density: dict[str, Any] = Field(
        default_factory=lambda: dict(DEFAULT_DENSITY),
        description="phi: a density estimator {name, ...options} over achieved goals.",
    )
    density_on: Literal["achieved_goal", "model"] = Field(
        "achieved_goal",
        description="What phi counts: the achieved goal, or the point the env's model "
        "declares for a state (density_points; Meta-World: the hand, as the authors' code "
        "counts it, where the achieved goal is an object that stays put until touched).",
        json_schema_extra=applies_when(model=("env",)),
    )
    node_box: Literal["model", "none"] = Field(
        "model",
        description="model: a tree drops a node whose density point leaves the box the env's "
        "model declares (density_point_box; the authors' obs_clipping of the hand on "
        "button-press-topdown, soccer and window-open), node by node; none: every node stays. "
        "Nothing to drop where the model declares no box.",
        json_schema_extra=applies_when(model=("env",), density_on=("model",)),
    )
    delta: float = Field(
        0.1,
        gt=0.0,
        description="B_M group radius (L2; 0.1 Wall-maze, 0.2 MuJoCo).",
        json_schema_extra=applies_when(model=("buffer",)),
    )
    group_on: Literal["achieved_goal", "observation", "point"] = Field(
        "achieved_goal",
        description="B_M: the state vector transitions are grouped on: the achieved goal, the "
        "observation, or point, the point the env declares in its observation "
        "(observation_points; Meta-World and Fetch: the hand), which phi then counts too, "
        "as density_on=model does for the perfect model. For tasks whose achieved goal is an "
        "object that stays put until touched: grouped on it, every transition falls into one "
        "group.",
        json_schema_extra=applies_when(model=("buffer",)),
    )
    max_group_size: int = Field(
        80,
        ge=1,
        description="B_M: transitions kept per group (reservoir sample).",
        json_schema_extra=applies_when(model=("buffer",)),
    )
    max_groups: int = Field(
        100_000,
        ge=1,
        description="B_M: most groups (memory cap).",
        json_schema_extra=applies_when(model=("buffer",)),
    )
    batch: Literal["auto", "nodes", "levels"] = Field(
        "auto",
        description="Perfect model: how a tree is stepped. auto: where the model offers "
        "simulate_tree (U-maze, Point-push) and no node box drops nodes, in one call (one "
        "native step a tree level), with the numbers of nodes; else nodes. nodes: one "
        "simulate call per node. levels: one per tree level (speculative; a model's own "
        "noise is drawn in another order).",
        json_schema_extra=applies_when(model=("env",)),
    )
    reach_tolerance: float = Field(
        0.1,
        gt=0.0,
        description="Real-time: a waypoint is reached within this distance (achieved goal).",
        json_schema_extra=applies_when(model=("realtime",)),
    )
    max_walk_steps: int = Field(
        8,
        ge=1,
        description="Real-time: actions spent on one waypoint before moving on.",
        json_schema_extra=applies_when(model=("realtime",)),
    )

    @field_validator("density", mode="before")
    @classmethod
    def _density(cls, value: Any) -> dict[str, Any]:
        return validate_density_spec(value)


class EpsilonTGreedy(OptionExplorer):
    """epsilon_t-greedy: with prob. epsilon an option from a density tree search, else greedy.

    Where its trees grow is one model source (``TreeModel``), chosen once from ``model``:
    ``EnvTreeModel`` (the perfect model), ``BufferTreeModel`` (B_M) or ``RealtimeTreeModel``
    (trees grown in the real env). The explorer keeps the epsilon schedule and counts how
    its searches end; the source does the rest, phi included.
    """

    Config = ETGreedyConfig
    variant_option = "model"  # shown as et-greedy:env, et-greedy:buffer, et-greedy:realtime

    @classmethod
    def budget_settings(cls, budget: int) -> dict[str, Any]:
        """``etgl coverage``'s budget N: the tree budget, ``budget`` nodes per search."""
        return {"budget": budget}

    def __init__(self, config: ETGreedyConfig, ctx: BuildContext) -> None:
        super().__init__(config, ctx)
        env_name = getattr(ctx, "env_name", "this environment")
        setup = TreeSetup(
            budget=int(config.budget),
            stop_unvisited=config.stop in ("unvisited", "both"),
            least=config.least,
            goal_fns=_goal_functions(config, ctx, env_name),
            rng=self.rng,
            low=self.low,
            high=self.high,
            random_action=self.random_action,
        )
        self.trees: TreeModel = TREE_MODELS[config.model](config, ctx, setup)
        self.searches = dict.fromkeys(SEARCH_ENDS, 0)

    @property
    def density(self) -> Any:
        """phi: the density the model source counts."""
        return self.trees.density

    @property
    def last_search(self) -> TreeResult | None:
        return self.trees.last_search

    def _count(self, ended: str) -> None:
        if ended:
            self.searches[ended] += 1

    # ----------------------------------------------------------------- options

    def continue_option(self, obs: Obs) -> ActionChoice | None:
        return self.trees.next_action(obs)

    def start_option(self, obs: Obs) -> ActionChoice:
        choice, ended = self.trees.start(obs)
        self._count(ended)
        return choice

    # ----------------------------------------------------------------- Explorer protocol

    def begin_episode(self, obs: Obs) -> None:
        self.trees.begin_episode()

    def observe(self, transition: Transition, stored: bool) -> None:
        self._count(self.trees.observe(transition, stored))

    def stats(self) -> dict[str, float]:
        out = super().stats()
        for reason, key in SEARCH_STATS.items():
            out[key] = float(self.searches[reason])
        return out

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        # every model's checkpoint holds these three (as before the models were split);
        # its source fills in its own
        state.update(queue=np.zeros((0, self.act_dim), np.float32), tree=None, tree_desired=None)
        state.update(self.trees.state_dict())
        state["searches"] = dict(self.searches)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.trees.load_state_dict(state)
        # checkpoints written before the counts existed resume from zero
        counts = state.get("searches", {})
        self.searches = {reason: int(counts.get(reason, 0)) for reason in SEARCH_ENDS}


TREE_MODELS: dict[str, Callable[[ETGreedyConfig, BuildContext, TreeSetup], TreeModel]] = {
    "env": EnvTreeModel,
    "buffer": BufferTreeModel,
    "realtime": RealtimeTreeModel,
}
"""The model source of each ``model``."""


def _goal_functions(
    config: ETGreedyConfig, ctx: BuildContext, env_name: str
) -> GoalFunctions | None:
    """The env's goal test where the search stops at the goal (None where it does not)."""
    if config.stop not in ("goal", "both"):
        return None
    goal_fns = getattr(ctx, "goal_fns", None)
    if goal_fns is None:
        raise UserError(
            f"explorer et-greedy with stop={config.stop!r} stops a search at a node "
            f"that reaches the desired goal, judged by the environment's "
            f"compute_terminated, which '{env_name}' does not offer. Use "
            "--set explorer.stop=unvisited (thesis Algorithm 1) instead."
        )
    env = getattr(ctx, "model", None) or getattr(ctx, "reversible", None)
    if getattr(env, "episodes_end_at_success", True) is False:
        raise UserError(
            f"explorer et-greedy with stop={config.stop!r} stops a search at a node that "
            f"reaches the desired goal, where an episode ends, but '{env_name}' is set to run "
            "past success (env.end_at_success = false), so no node would ever stop it. Use "
            "--set env.end_at_success=true, or --set explorer.stop=unvisited."
        )
    return goal_fns
