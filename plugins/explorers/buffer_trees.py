"""Trees on B_M, the replay-buffer model (``explorer.model = "buffer"``, thesis Eq. 4.1).

``search_buffer`` grows one tree node by node: a child is the s'' of a uniformly drawn
transition of its parent's group (``buffer_model.BufferModel``); a node with no group is a
frontier, where the option ends with one uniformly random action (authors' code), unless an
earlier node already reached the goal. ``BufferTreeModel`` is the model source: it builds B_M
from the stored transitions it observes and runs a search at each decision to explore.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from etgl_cli.errors import UserError
from etgl_cli.protocols import Obs, Transition
from etgl_plugins.explorers.buffer_model import BufferModel
from etgl_plugins.explorers.tree_search import (
    PlannedTrees,
    SearchRules,
    TreeResult,
    TreeSetup,
    build_density,
    density_lookup,
    finish,
    first_goal,
    path_to,
)

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext
    from etgl_plugins.explorers.et_greedy import ETGreedyConfig

Points = Callable[[np.ndarray], np.ndarray]
"""The env's ``observation_points``: observations [N, o] -> points [N, d]."""


class BufferTreeModel(PlannedTrees):
    """B_M as a source of trees, keyed as ``group_on`` says; with ``group_on = "point"``
    its keys are the env's point of each observation, and phi counts them too."""

    def __init__(self, config: ETGreedyConfig, ctx: BuildContext, setup: TreeSetup) -> None:
        env_name = getattr(ctx, "env_name", "this environment")
        self.group_on = config.group_on
        self.observation_points: Points | None = None
        if config.group_on == "point":
            self.observation_points, key_dim = _observation_points(ctx, env_name)
        else:
            key_dim = ctx.goal_dim if config.group_on == "achieved_goal" else ctx.obs_dim
        self.bm = BufferModel(
            key_dim,
            ctx.act_dim,
            ctx.goal_dim,
            config.delta,
            config.max_group_size,
            config.max_groups,
            key_is_goal=config.group_on == "achieved_goal",
        )
        point_dim = None if self.observation_points is None else key_dim
        super().__init__(setup, build_density(config.density, ctx, point_dim))

    def key(self, obs: Obs) -> np.ndarray:
        """What B_M groups ``obs`` on: one of its entries, or the env's point of it."""
        if self.observation_points is not None:
            return self.observation_points(np.asarray(obs["observation"])[None])[0]
        return np.asarray(obs[self.group_on])

    def search(self, obs: Obs) -> TreeResult:
        setup, density = self.setup, self.density
        rules = setup.rules(density.value, density_lookup(density), obs["desired_goal"])
        root_key, root_goal = self.key(obs), obs["achieved_goal"]
        return search_buffer(
            self.bm, root_key, root_goal, rules, setup.low, setup.high, setup.rng,
            phi_on_keys=self.observation_points is not None,
        )  # fmt: skip

    def observe(self, transition: Transition, stored: bool) -> str:
        """A stored step: phi counts its next achieved goal (or next key, where keys are the
        points phi counts) and B_M gets the transition."""
        if not stored:
            return ""
        next_key = self.key(transition.next_obs)  # (computed once: it may be the env's point)
        next_goal = transition.next_obs["achieved_goal"]
        counted = next_key if self.observation_points is not None else np.asarray(next_goal)
        self.density.increment(counted[None])
        self.bm.add(
            self.key(transition.obs), transition.action, next_key, next_goal, self.setup.rng
        )
        return ""

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "bm": self.bm.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.bm.load_state_dict(state["bm"])


def _observation_points(ctx: BuildContext, env_name: str) -> tuple[Points, int]:
    """The env's ``observation_points`` and the points' dimension d."""
    points = getattr(ctx.model, "observation_points", None)
    if not callable(points):
        raise UserError(
            f"explorer et-greedy with group_on=point groups B_M's transitions on the point "
            f"the environment declares in its observation (observation_points, e.g. a hand), "
            f"which '{env_name}' does not declare. Use --set explorer.group_on=achieved_goal "
            "or --set explorer.group_on=observation."
        )
    return points, int(ctx.model.density_point_dim)


def search_buffer(
    bm: Any,
    root_key: np.ndarray,
    root_goal: np.ndarray,
    rules: SearchRules,
    low: np.ndarray,
    high: np.ndarray,
    rng: np.random.Generator,
    *,
    phi_on_keys: bool = False,
) -> TreeResult:
    """Algorithm 1 on B_M (``next_state_from_buffer``) under ``rules``, node by node
    (``phi_on_keys``: phi reads a node's key, not its goal); the goal test runs once, when
    the search ends (budget, unvisited child or frontier), on its children."""
    one, budget, reaches_goal = rules.one(), rules.budget, rules.reaches_goal
    n_nodes = budget + 1
    keys = np.empty((n_nodes, np.asarray(root_key).shape[0]), dtype=np.float64)
    goals = np.empty((n_nodes, np.asarray(root_goal).shape[0]), dtype=np.float64)
    parents = np.full(n_nodes, -1, dtype=np.int64)
    edge_actions = np.zeros((budget, low.shape[0]), dtype=np.float32)
    values = np.full(n_nodes, np.nan)
    keys[0], goals[0] = root_key, root_goal
    counted = keys if phi_on_keys else goals
    values[0] = one(counted[:1])
    group_of: dict[int, int] = {}

    def result(last: int, stop: int) -> TreeResult:
        """The option of a tree of nodes 0..last whose first unvisited node is ``stop``."""
        at_goal = first_goal(reaches_goal, goals[1 : last + 1])
        nodes = slice(0, last + 1)
        option, target, reason = finish(
            parents[nodes], edge_actions, values[nodes], stop, rng, at_goal, rules.least
        )
        return TreeResult(option, target, reason, parents[nodes], goals[nodes], values[nodes])

    for n in range(budget):
        x = int(rng.random() * (n + 1))  # uniform over the n + 1 nodes so far
        if (group := group_of.get(x)) is None:  # (a node's group is looked up once)
            group = group_of[x] = bm.find(keys[x], rng)
        if group < 0:  # a frontier: the option ends at s_x with one random action
            if first_goal(reaches_goal, goals[1 : n + 1]):  # an earlier child is at the goal
                return result(n, n + 1)
            option = _frontier_option(parents, edge_actions, x, low, high, rng)
            return TreeResult(
                option, -1, "frontier", parents[: n + 1], goals[: n + 1], values[: n + 1]
            )
        action, next_key, next_goal = bm.sample(group, rng)
        child = n + 1
        parents[child], edge_actions[n] = x, action
        keys[child], goals[child] = next_key, next_goal
        values[child] = one(counted[child : child + 1])
        if rules.stop_unvisited and values[child] == 0.0:
            return result(child, child)
    return result(budget, n_nodes)


def _frontier_option(
    parents: np.ndarray,
    edge_actions: np.ndarray,
    node: int,
    low: np.ndarray,
    high: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """The path to a frontier node, then one uniformly random action from it."""
    step = (low + (np.asarray(high, np.float64) - low) * rng.random(low.shape[0])).astype(
        np.float32
    )
    nodes = np.asarray(path_to(parents, node), dtype=np.int64)
    return np.concatenate([edge_actions[nodes - 1], step[None]])
