"""Trees on the perfect model (``explorer.model = "env"``): Algorithm 1 stepped through the
env's ``simulate``, which never touches the running episode: node by node, level by level, or
(where the model offers it) as a whole tree in one ``simulate_tree`` call.

``search_model`` grows one tree from a plan drawn up front (``draw_plan``); ``EnvTreeModel`` is
the model source that runs it at each decision to explore. With ``density_on = "model"`` each
node's row is [achieved goal | the point the model declares for its state] (``PointedModel``):
phi reads the point, the goal test the goal. Why ``auto`` is the default and what each mode
costs: docs/design-notes.md ("The tree search").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from etgl_cli.errors import UserError
from etgl_cli.protocols import Obs, Transition
from etgl_plugins.explorers.tree_search import (
    Phi,
    PhiOne,
    PlannedTrees,
    SearchRules,
    TreeResult,
    TreeSetup,
    build_density,
    density_lookup,
    draw_plan,
    finish,
    first_goal,
    plan_draws,
)

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext
    from etgl_plugins.explorers.et_greedy import ETGreedyConfig

Admit = Callable[[np.ndarray], bool]
"""Whether a tree keeps a child: its row [1, ...] -> bool."""

Batch = Literal["auto", "nodes", "levels"]
"""How a search steps the model (``explorer.batch``): ``auto`` is ``_search_tree`` where the
model steps trees (``whole_tree``), with the numbers of ``nodes``; ``nodes`` everywhere else."""


class EnvTreeModel(PlannedTrees):
    """The perfect model as a source of trees: each search a tree on ``ctx.model``."""

    def __init__(self, config: ETGreedyConfig, ctx: BuildContext, setup: TreeSetup) -> None:
        env_name = getattr(ctx, "env_name", "this environment")
        if "model" not in frozenset(getattr(ctx, "capabilities", ())) or ctx.model is None:
            raise UserError(
                f"explorer et-greedy with model=env needs the environment's model "
                f"(get_state/set_state/simulate), which '{env_name}' does not offer. Use "
                "--set explorer.model=buffer (the replay-buffer model B_M) instead."
            )
        self.model: Any = ctx.model  # what a search steps
        self.rows: GoalRows | PointedModel = GoalRows()
        self.admit: Admit | None = None
        self.batch: Batch = config.batch
        point_dim = None
        if config.density_on == "model":
            self.model = self.rows = PointedModel.of(ctx.model, ctx.goal_dim, env_name)
            point_dim = self.rows.point_dim
            if config.node_box == "model":
                self.admit = self.rows.admit
            if self.admit is not None and config.batch == "levels":
                raise UserError(
                    f"explorer et-greedy on '{env_name}' drops tree nodes outside the box "
                    "its model declares, which grows a tree node by node, not level by "
                    "level. Use --set explorer.batch=nodes, or --set explorer.node_box=none "
                    "to keep every node."
                )
        super().__init__(setup, build_density(config.density, ctx, point_dim))
        self.exact_rows = bool(getattr(self.density, "exact_rows", False))

    def search(self, obs: Obs) -> TreeResult:
        setup, rows = self.setup, self.rows
        phi_one = rows.phi_one(density_lookup(self.density))
        rules = setup.rules(rows.phi(self.density), phi_one, obs["desired_goal"], self.exact_rows)
        draw = draw_plan if self.admit is None else plan_draws  # (the same draws)
        parents, actions = draw(setup.rng, rules.budget, setup.low, setup.high)
        state = self.model.get_state()
        root = rows.root(obs, state)
        return search_model(
            self.model, state, root, parents, actions, rules, setup.rng,
            batch=self.batch, admit=self.admit,
        )  # fmt: skip

    def observe(self, transition: Transition, stored: bool) -> str:
        if stored:
            self.density.increment(self.rows.counted(transition.next_obs))
        return ""


class GoalRows:
    """Nodes' rows are their achieved goals, which phi counts."""

    def root(self, obs: Obs, state: np.ndarray) -> np.ndarray:
        return obs["achieved_goal"]

    def counted(self, next_obs: Obs) -> np.ndarray:
        """What phi counts for a stored step: its next achieved goal, [1, g]."""
        return np.asarray(next_obs["achieved_goal"])[None]

    def phi(self, density: Any) -> Phi:
        return density.value

    def phi_one(self, one: PhiOne | None) -> PhiOne | None:
        return one


class PointedModel:
    """The env's model with each node's density point after its achieved goal (``density_on
    = "model"``): the search's phi reads the point, its goal test the goal."""

    def __init__(self, model: Any, goal_dim: int, point_dim: int) -> None:
        self.model = model
        self.goal_dim = goal_dim
        self.point_dim = point_dim
        self.points = model.density_points
        box = getattr(model, "density_point_box", None)
        self.admit = None if box is None else _box_test(goal_dim, *box)
        if callable(getattr(model, "simulate_tree", None)):  # offered where the model has it
            self.simulate_tree = self._simulate_tree

    @staticmethod
    def of(model: Any, goal_dim: int, env_name: str) -> PointedModel:
        if not callable(getattr(model, "density_points", None)):
            raise UserError(
                f"explorer et-greedy with density_on=model needs the environment's model to "
                f"declare the point phi counts (density_points(states)), which '{env_name}' "
                "does not. Use --set explorer.density_on=achieved_goal."
            )
        return PointedModel(model, goal_dim, int(model.density_point_dim))

    def get_state(self) -> np.ndarray:
        return self.model.get_state()

    def set_state(self, state: np.ndarray) -> None:
        self.model.set_state(state)

    def simulate(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        nxt, goals = self.model.simulate(states, actions, rng)
        return nxt, np.concatenate([goals, self.points(nxt)], axis=1)

    def _simulate_tree(
        self, root_state: np.ndarray, parents: np.ndarray, actions: np.ndarray, until: Any = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The model's ``simulate_tree``, each node's point after its goal (in ``until``'s
        rows too)."""
        pointed = None
        if until is not None:
            points = self.points

            def pointed(nodes: list[int], rows: np.ndarray, goals: np.ndarray) -> int:
                return until(nodes, rows, np.concatenate([goals, points(rows)], axis=1))

        states, goals = self.model.simulate_tree(root_state, parents, actions, pointed)
        return states, np.concatenate([goals, self.points(states)], axis=1)

    # ----------------------------------------------------------------- rows [goal | point]

    def root(self, obs: Obs, state: np.ndarray) -> np.ndarray:
        return np.concatenate([obs["achieved_goal"], self.points(state[None])[0]])

    def counted(self, next_obs: Obs) -> np.ndarray:
        """What phi counts for a stored step: the point of the env's state (now the next)."""
        return self.points(self.model.get_state()[None])

    def phi(self, density: Any) -> Phi:
        g = self.goal_dim
        return lambda rows: density.value(np.asarray(rows)[..., g:])

    def phi_one(self, one: PhiOne | None) -> PhiOne | None:
        if one is None:
            return None
        g = self.goal_dim
        return lambda row: one(row[:, g:])  # a node's [1, g + d] row


def _box_test(goal_dim: int, low: Any, high: Any) -> Admit:
    """A node row [1, g + d] -> whether its point lies in [low, high] (bounds included)."""
    lo = [float(v) for v in low]
    hi = [float(v) for v in high]

    def inside(row: np.ndarray) -> bool:
        point = row[0, goal_dim:].tolist()
        return all(a <= v <= b for a, v, b in zip(lo, point, hi, strict=True))

    return inside


# --------------------------------------------------------------------------- the search


def search_model(
    model: Any,
    root_state: np.ndarray,
    root_goal: np.ndarray,
    parents: np.ndarray,
    actions: np.ndarray,
    rules: SearchRules,
    rng: np.random.Generator,
    *,
    batch: Batch = "levels",
    admit: Admit | None = None,
) -> TreeResult:
    """Algorithm 1 on a perfect model under ``rules``, with the plan from ``draw_plan``
    (``parents``, ``actions``; its length is the budget).

    ``batch``: one ``simulate`` call per tree level, or per node; ``auto``: one
    ``simulate_tree`` call where the model offers it (``whole_tree``; the numbers of
    ``nodes``), else ``nodes``. With ``admit(row [1, ...]) -> bool`` a child it refuses is
    not added (its iteration is spent), node by node; ``parents`` are then ``plan_draws``'
    uniforms, not node indices.
    """
    if admit is not None:
        return _search_admitted(model, root_state, root_goal, parents, actions, rules, rng, admit)
    if batch == "auto" and whole_tree(model):
        return _search_tree(model, root_state, root_goal, parents, actions, rules, rng)
    if batch != "levels":
        return _search_nodes(model, root_state, root_goal, parents, actions, rules, rng)
    return _search_levels(model, root_state, root_goal, parents, actions, rules, rng)


def whole_tree(model: Any) -> bool:
    """Whether a search may step the model as a tree (``_search_tree``) with the numbers of
    ``batch = "nodes"``: where the model offers ``simulate_tree`` (a model with noise of its
    own offers none: a level would draw it in another order)."""
    return callable(getattr(model, "simulate_tree", None))


def _search_tree(
    model: Any,
    root_state: np.ndarray,
    root_goal: np.ndarray,
    parents: np.ndarray,
    actions: np.ndarray,
    rules: SearchRules,
    rng: np.random.Generator,
) -> TreeResult:
    """Algorithm 1 in one ``simulate_tree`` call (one native step a tree level), with the
    result, the arrays and every draw from ``rng`` of ``_search_nodes`` (a test checks).

    Without the unvisited stop the node search computes every node: one phi for all the
    nodes. With it, phi is read level by level (``simulate_tree``'s ``until``) and the levels
    after the first unvisited child step only the nodes before it; the nodes after it are
    left out of the result, as the node search never computes them. The goal test runs once,
    on the children kept, as the node search runs it."""
    n_nodes = parents.shape[0] + 1
    goal = np.asarray(root_goal, dtype=np.float64).reshape(-1)
    stop = n_nodes  # the first unvisited child (n_nodes: none)
    until = None
    if rules.stop_unvisited:
        one = rules.one()
        values = np.empty(n_nodes)
        values[0] = one(goal[None])

        def until(nodes: list[int], rows: np.ndarray, goals: np.ndarray) -> int:
            nonlocal stop
            for i, node in enumerate(nodes):  # ascending: the first unvisited one counts
                value = values[node] = one(goals[i : i + 1])
                if value == 0.0 and node < stop:
                    stop = node
            return stop

    states, goals = model.simulate_tree(root_state, parents, actions, until)
    goals[0] = goal  # (the model's row 0 is its own: the root's position in float64)
    if until is None:
        values = rules.rows(goals)
    end = stop + 1 if stop < n_nodes else n_nodes  # the nodes computed node by node
    at_goal = first_goal(rules.reaches_goal, goals[1:end])
    tree_parents = np.empty(n_nodes, dtype=np.int64)  # (the whole plan's, as theirs)
    tree_parents[0], tree_parents[1:] = -1, parents
    option, target, reason = finish(
        tree_parents, actions, values[:end], stop, rng, at_goal, rules.least
    )
    return TreeResult(option, target, reason, tree_parents, goals[:end], values[:end], states[:end])


def _levels(tree_parents: np.ndarray) -> list[np.ndarray]:
    """The non-root nodes of a tree level by level (depth 1 first), by index within a level."""
    depth = np.zeros(tree_parents.shape[0], dtype=np.int64)
    for node in range(1, tree_parents.shape[0]):
        depth[node] = depth[tree_parents[node]] + 1
    order = np.argsort(depth[1:], kind="stable") + 1  # by depth, then index
    bounds = np.searchsorted(depth[order], np.arange(1, int(depth.max()) + 2))
    return [order[bounds[level] : bounds[level + 1]] for level in range(bounds.shape[0] - 1)]


def _step_level(
    model: Any,
    idx: np.ndarray,
    tree_parents: np.ndarray,
    actions: np.ndarray,
    states: np.ndarray,
    goals: np.ndarray,
    rng: np.random.Generator,
) -> None:
    """Simulate the nodes ``idx`` of one level from their parents, in one ``simulate`` call:
    their states and goals are written into ``states`` and ``goals``."""
    nxt, level_goals = model.simulate(states[tree_parents[idx]], actions[idx - 1], rng)
    states[idx], goals[idx] = nxt, level_goals


def _search_levels(
    model: Any,
    root_state: np.ndarray,
    root_goal: np.ndarray,
    parents: np.ndarray,
    actions: np.ndarray,
    rules: SearchRules,
    rng: np.random.Generator,
) -> TreeResult:
    """Algorithm 1 one batched ``simulate`` call per tree level (``_step_level``)."""
    n_nodes = parents.shape[0] + 1
    tree_parents = np.concatenate([[-1], parents]).astype(np.int64)
    root_state = np.asarray(root_state, dtype=np.float64)
    root_goal = np.asarray(root_goal, dtype=np.float64)
    states = np.empty((n_nodes, root_state.shape[0]), dtype=np.float64)
    goals = np.empty((n_nodes, root_goal.shape[0]), dtype=np.float64)
    values = np.full(n_nodes, np.nan)
    states[0], goals[0] = root_state, root_goal
    phi, reaches_goal = rules.phi, rules.reaches_goal
    values[0] = float(phi(root_goal[None])[0])
    stop = n_nodes  # index of the first unvisited child found so far
    goal = n_nodes  # index of the first child at the goal found so far
    for level in _levels(tree_parents):
        idx = level[level < min(stop, goal)]
        if not idx.shape[0]:
            break  # deeper nodes before the stop would need a parent on this level
        _step_level(model, idx, tree_parents, actions, states, goals, rng)
        values[idx] = phi(goals[idx])
        if rules.stop_unvisited:
            zero = idx[values[idx] == 0.0]
            if zero.shape[0]:
                stop = min(stop, int(zero.min()))
        if reaches_goal is not None:
            hit = idx[np.asarray(reaches_goal(goals[idx]), dtype=bool)]
            if hit.shape[0]:
                goal = min(goal, int(hit.min()))
    option, target, reason = finish(
        tree_parents, actions, values, stop, rng, goal if goal < n_nodes else 0, rules.least
    )
    return TreeResult(option, target, reason, tree_parents, goals, values, states)


def _search_nodes(
    model: Any,
    root_state: np.ndarray,
    root_goal: np.ndarray,
    parents: np.ndarray,
    actions: np.ndarray,
    rules: SearchRules,
    rng: np.random.Generator,
) -> TreeResult:
    """Algorithm 1 one ``simulate`` call per node, in plain Python lists.

    Per node this costs the model step plus ~1 us: numpy bookkeeping per node would cost as
    much as a Wall-maze step. ``goals``/``phi``/``states`` of the result hold the computed
    nodes only (those up to the first unvisited one). The goal test runs once, on every
    computed child, after the loop (see docs/design-notes.md).
    """
    root_state = np.asarray(root_state, dtype=np.float64)[None]
    root_goal = np.asarray(root_goal, dtype=np.float64)[None]
    phi_one = rules.one()
    parent_of = parents.tolist()
    rows, goal_rows = [root_state], [root_goal]
    values = [phi_one(root_goal)]
    best, best_value = 0, values[0]
    # float64 rows: the model converts float32 actions on every call otherwise (exact either
    # way: the real step converts the same float32 action the same way)
    action_rows = actions.astype(np.float64)[:, None, :]
    simulate = model.simulate
    stop = 0
    stop_unvisited, last = rules.stop_unvisited, rules.least == "last"
    for node, parent in enumerate(parent_of, start=1):
        nxt, goal = simulate(rows[parent], action_rows[node - 1], rng)
        rows.append(nxt)
        goal_rows.append(goal)
        value = phi_one(goal)
        values.append(value)
        if value == 0.0 and stop_unvisited:  # the first unvisited child: stop
            stop = node
            break
        if value < best_value or (last and value == best_value):
            best, best_value = node, value
    return _nodes_result(parent_of, actions, rules, rng, stop, best, rows, goal_rows, values)


def _search_admitted(
    model: Any,
    root_state: np.ndarray,
    root_goal: np.ndarray,
    parent_draws: np.ndarray,
    actions: np.ndarray,
    rules: SearchRules,
    rng: np.random.Generator,
    admit: Admit,
) -> TreeResult:
    """``_search_nodes`` where a child ``admit`` refuses is dropped, as the authors' RRT drops
    a node out of its observation box: the iteration is spent, and each iteration's parent is
    uniform over the nodes kept so far (floor(u * kept)). With every child admitted it grows
    ``_search_nodes``' tree. If none is kept, the option is the plan's first action (uniform,
    as theirs)."""
    phi_one = rules.one()
    rows = [np.asarray(root_state, dtype=np.float64)[None]]
    goal_rows = [np.asarray(root_goal, dtype=np.float64)[None]]
    values = [phi_one(goal_rows[0])]
    best, best_value = 0, values[0]
    action_rows = actions.astype(np.float64)[:, None, :]
    parent_of: list[int] = []
    kept: list[int] = []  # the plan's action of each kept node
    stop = 0
    stop_unvisited, last = rules.stop_unvisited, rules.least == "last"
    for i, u in enumerate(parent_draws.tolist()):
        parent = int(u * len(rows))
        nxt, goal = model.simulate(rows[parent], action_rows[i], rng)
        if not admit(goal):
            continue
        rows.append(nxt)
        goal_rows.append(goal)
        parent_of.append(parent)
        kept.append(i)
        node = len(rows) - 1
        value = phi_one(goal)
        values.append(value)
        if value == 0.0 and stop_unvisited:
            stop = node
            break
        if value < best_value or (last and value == best_value):
            best, best_value = node, value
    if not kept:  # the authors' code: one uniform random action (the plan's first is one)
        return TreeResult(actions[:1], -1, "random", [-1], goal_rows, values, rows)
    node_actions = actions[np.asarray(kept, dtype=np.int64)]
    return _nodes_result(parent_of, node_actions, rules, rng, stop, best, rows, goal_rows, values)


def _nodes_result(
    parent_of: list[int],
    actions: np.ndarray,
    rules: SearchRules,
    rng: np.random.Generator,
    stop: int,
    best: int,
    rows: list[np.ndarray],
    goal_rows: list[np.ndarray],
    values: list[float],
) -> TreeResult:
    """The result of a node-by-node search (node n's parent ``parent_of[n - 1]``, its action
    ``actions[n - 1]``; ``stop`` the unvisited node it stopped at, or 0; ``best`` its least-phi
    node): the path to the first node at the goal, else to ``stop``, else to ``best`` (a random
    non-root node when that is the root). The goal test runs here, once, on every child."""
    at_goal = 0  # before (or at) any unvisited stop: only computed children are tested
    if rules.reaches_goal is not None:
        at_goal = first_goal(rules.reaches_goal, np.concatenate(goal_rows[1:]))
    if at_goal:
        target, reason = at_goal, "goal"
    elif stop:
        target, reason = stop, "unvisited"
    elif best:
        target, reason = best, "least-phi"
    else:  # the root is least visited: a uniformly random non-root node (authors' code)
        target, reason = int(rng.integers(1, len(parent_of) + 1)), "random"
    path = []
    node = target
    while node > 0:
        path.append(node - 1)
        node = parent_of[node - 1]
    option = actions[path[::-1]]
    return TreeResult(option, target, reason, [-1, *parent_of], goal_rows, values, rows)
