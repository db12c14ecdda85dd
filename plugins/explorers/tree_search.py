"""Tree growth of epsilon_t-greedy (thesis Algorithm 1 and section 4.2), on three model sources.

The decisions behind it, with what was measured for them: docs/design-notes.md
("The tree search").
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from functools import cached_property
from typing import Any, Literal

import numpy as np

Phi = Callable[[np.ndarray], np.ndarray]
"""Density lookup: achieved goals [N, g] -> counts [N]."""

GoalTest = Callable[[np.ndarray], np.ndarray]
"""Goal test of one search: achieved goals [K, g] -> bool [K] (reaches the desired goal)."""

StopRule = Literal["unvisited", "goal", "both"]
"""When a search stops early: at an unvisited child (thesis), at the goal (authors' code), both."""

LeastRule = Literal["first", "last"]
"""Which node of least phi a full tree returns: the first, strictly below the root's phi (the
thesis's strict argmin), or the last, at most the root's (the authors' ``<=`` test)."""

SEARCH_ENDS = ("goal", "unvisited", "least-phi", "random", "frontier")
"""Every ``TreeResult.reason``, in the order the explorer reports them."""


class TreeResult:
    """The option a search returns and the tree it grew (for tests and diagnostics).

    ``actions`` float32 [L, act_dim] (root -> target); ``target`` the node the option leads
    to (-1: past a frontier node, or none kept); ``reason`` "goal" | "unvisited" |
    "least-phi" | "random" | "frontier" (``SEARCH_ENDS``); ``parents`` int64 [nodes]
    (parents[0] = -1); ``goals`` [nodes, g] and ``phi`` [nodes] of the computed nodes (NaN
    phi where a node was never computed);
    ``states`` [nodes, S] (perfect model only). The tree arrays are built on first access:
    the explorer only needs ``actions``.
    """

    def __init__(
        self,
        actions: np.ndarray,
        target: int,
        reason: str,
        parents: Any,
        goals: Any,
        phi: Any,
        states: Any = None,
    ) -> None:
        self.actions, self.target, self.reason = actions, target, reason
        self._parents, self._goals, self._phi, self._states = parents, goals, phi, states

    @cached_property
    def parents(self) -> np.ndarray:
        return np.asarray(self._parents, dtype=np.int64)

    @cached_property
    def goals(self) -> np.ndarray:
        g = self._goals
        return np.concatenate(g) if isinstance(g, list) else np.asarray(g)

    @cached_property
    def phi(self) -> np.ndarray:
        return np.asarray(self._phi, dtype=np.float64)

    @cached_property
    def states(self) -> np.ndarray | None:
        s = self._states
        return np.concatenate(s) if isinstance(s, list) else s


def path_to(parents: np.ndarray, node: int) -> list[int]:
    """Nodes from the root's child down to ``node`` (empty for the root)."""
    path = []
    while node > 0:
        path.append(node)
        node = int(parents[node])
    return path[::-1]


def draw_plan(
    rng: np.random.Generator, budget: int, low: np.ndarray, high: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Parents (node n+1's parent uniform on 0..n) and iid uniform actions, float32 [N, A]."""
    # floor(u * (n + 1)) for u ~ U[0, 1): uniform on 0..n (rng.integers with an array of
    # bounds is ~10x slower)
    parent_draws, actions = plan_draws(rng, budget, low, high)
    return (parent_draws * np.arange(1, budget + 1)).astype(np.int64), actions


def plan_draws(
    rng: np.random.Generator, budget: int, low: np.ndarray, high: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``draw_plan``'s draws before they become parents: u ~ U[0, 1) per iteration (its parent
    is floor(u * nodes so far), uniform over the tree grown until then) and the actions."""
    draws = rng.random(budget * (1 + low.shape[0]))
    span = np.asarray(high, np.float64) - low
    actions = (low + span * draws[budget:].reshape(budget, -1)).astype(np.float32)
    return draws[:budget], actions


def least_node(phi: np.ndarray, least: LeastRule = "first") -> int:
    """The node of least phi among children 1.. of ``phi`` [nodes] (0: none qualifies).

    ``"first"``: the first child of least phi, if strictly below the root's (``phi[0]``);
    ``"last"``: the last child of least phi, if at most the root's.
    """
    children = phi[1:]
    low = float(children.min())
    if least == "first":
        return 1 + int(np.argmin(children)) if low < phi[0] else 0
    return int(np.flatnonzero(children == low)[-1]) + 1 if low <= phi[0] else 0


def first_goal(reaches_goal: GoalTest | None, goals: np.ndarray) -> int:
    """Index (from 1) of the first of ``goals`` [K, g] (nodes 1..K) at the goal; 0 if none."""
    if reaches_goal is None or not goals.shape[0]:
        return 0
    hits = np.flatnonzero(reaches_goal(goals))
    return int(hits[0]) + 1 if hits.shape[0] else 0


def _finish(
    parents: np.ndarray,
    edge_actions: np.ndarray,
    phi: np.ndarray,
    stop: int,
    rng: np.random.Generator,
    goal: int = 0,
    least: LeastRule = "first",
) -> tuple[np.ndarray, int, str]:
    """Option actions, target and reason, given the first unvisited node ``stop`` (or none,
    ``stop`` >= nodes), the first node at the goal ``goal`` (or none, 0) and the ``least``
    rule."""
    n_nodes = parents.shape[0]
    if goal and goal <= stop:
        target, reason = goal, "goal"
    elif stop < n_nodes:
        target, reason = stop, "unvisited"
    else:
        child = least_node(phi, least)
        if child:
            target, reason = child, "least-phi"
        else:
            target, reason = int(rng.integers(1, n_nodes)), "random"
    nodes = path_to(parents, target)
    return edge_actions[np.asarray(nodes, dtype=np.int64) - 1], target, reason


def search_model(
    model: Any,
    root_state: np.ndarray,
    root_goal: np.ndarray,
    phi: Phi,
    parents: np.ndarray,
    actions: np.ndarray,
    rng: np.random.Generator,
    *,
    batch: Literal["levels", "nodes"] = "levels",
    phi_one: Callable[[np.ndarray], float] | None = None,
    stop_unvisited: bool = True,
    reaches_goal: GoalTest | None = None,
    least: LeastRule = "first",
    admit: Callable[[np.ndarray], bool] | None = None,
) -> TreeResult:
    """Algorithm 1 on a perfect model, with the plan from ``draw_plan`` (see module doc).

    ``phi_one(goal [1, g]) -> float`` is an optional scalar form of ``phi`` for ``nodes``.
    ``stop_unvisited`` stops at the first child with phi = 0; ``reaches_goal`` (None: no goal
    stop) stops at the first child at the goal; ``least`` picks the least-phi node. With
    ``admit(goal [1, g]) -> bool`` a child it refuses is not added (its iteration is spent),
    node by node; ``parents`` are then ``plan_draws``' uniforms, not node indices.
    """
    rules: dict[str, Any] = {
        "stop_unvisited": stop_unvisited,
        "reaches_goal": reaches_goal,
        "least": least,
    }
    if admit is not None:
        one = phi_one if phi_one is not None else (lambda goal: float(phi(goal)[0]))
        return _search_admitted(
            model, root_state, root_goal, one, parents, actions, rng, admit, **rules
        )
    if batch == "nodes":
        one = phi_one if phi_one is not None else (lambda goal: float(phi(goal)[0]))
        return _search_nodes(model, root_state, root_goal, one, parents, actions, rng, **rules)
    return _search_levels(model, root_state, root_goal, phi, parents, actions, rng, **rules)


def _levels(tree_parents: np.ndarray) -> list[np.ndarray]:
    """The non-root nodes of a tree level by level (depth 1 first), by index within a level."""
    depth = np.zeros(tree_parents.shape[0], dtype=np.int64)
    for node in range(1, tree_parents.shape[0]):
        depth[node] = depth[tree_parents[node]] + 1
    order = np.argsort(depth[1:], kind="stable") + 1  # by depth, then index
    bounds = np.searchsorted(depth[order], np.arange(1, int(depth.max()) + 2))
    return [order[bounds[level] : bounds[level + 1]] for level in range(bounds.shape[0] - 1)]


def _search_levels(
    model: Any,
    root_state: np.ndarray,
    root_goal: np.ndarray,
    phi: Phi,
    parents: np.ndarray,
    actions: np.ndarray,
    rng: np.random.Generator,
    *,
    stop_unvisited: bool,
    reaches_goal: GoalTest | None,
    least: LeastRule,
) -> TreeResult:
    """Algorithm 1 one batched ``simulate`` call per tree level."""
    n_nodes = parents.shape[0] + 1
    tree_parents = np.concatenate([[-1], parents]).astype(np.int64)
    root_state = np.asarray(root_state, dtype=np.float64)
    root_goal = np.asarray(root_goal, dtype=np.float64)
    states = np.empty((n_nodes, root_state.shape[0]), dtype=np.float64)
    goals = np.empty((n_nodes, root_goal.shape[0]), dtype=np.float64)
    values = np.full(n_nodes, np.nan)
    states[0], goals[0] = root_state, root_goal
    values[0] = float(phi(root_goal[None])[0])
    stop = n_nodes  # index of the first unvisited child found so far
    goal = n_nodes  # index of the first child at the goal found so far
    for level in _levels(tree_parents):
        idx = level[level < min(stop, goal)]
        if not idx.shape[0]:
            break  # deeper nodes before the stop would need a parent on this level
        nxt, level_goals = model.simulate(states[tree_parents[idx]], actions[idx - 1], rng)
        states[idx], goals[idx] = nxt, level_goals
        values[idx] = phi(goals[idx])
        if stop_unvisited:
            zero = idx[values[idx] == 0.0]
            if zero.shape[0]:
                stop = min(stop, int(zero.min()))
        if reaches_goal is not None:
            hit = idx[np.asarray(reaches_goal(goals[idx]), dtype=bool)]
            if hit.shape[0]:
                goal = min(goal, int(hit.min()))
    option, target, reason = _finish(
        tree_parents, actions, values, stop, rng, goal if goal < n_nodes else 0, least
    )
    return TreeResult(option, target, reason, tree_parents, goals, values, states)


def _search_nodes(
    model: Any,
    root_state: np.ndarray,
    root_goal: np.ndarray,
    phi_one: Callable[[np.ndarray], float],
    parents: np.ndarray,
    actions: np.ndarray,
    rng: np.random.Generator,
    *,
    stop_unvisited: bool = True,
    reaches_goal: GoalTest | None = None,
    least: LeastRule = "first",
) -> TreeResult:
    """Algorithm 1 one ``simulate`` call per node, in plain Python lists.

    Per node this costs the model step plus ~1 us: numpy bookkeeping per node would cost as
    much as a Wall-maze step. ``goals``/``phi``/``states`` of the result hold the computed
    nodes only (those up to the first unvisited one). The goal test runs once, on every
    computed child, after the loop (see the module doc).
    """
    root_state = np.asarray(root_state, dtype=np.float64)[None]
    root_goal = np.asarray(root_goal, dtype=np.float64)[None]
    parent_of = parents.tolist()
    rows, goal_rows = [root_state], [root_goal]
    values = [phi_one(root_goal)]
    best, best_value = 0, values[0]
    # float64 rows: the model converts float32 actions on every call otherwise (exact either
    # way: the real step converts the same float32 action the same way)
    action_rows = actions.astype(np.float64)[:, None, :]
    simulate = model.simulate
    stop = 0
    last = least == "last"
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
    at_goal = 0
    if reaches_goal is not None:
        at_goal = first_goal(reaches_goal, np.concatenate(goal_rows[1:]))
    option, target, reason = _nodes_option(parent_of, actions, rng, at_goal, stop, best)
    return TreeResult(option, target, reason, [-1, *parent_of], goal_rows, values, rows)


def _search_admitted(
    model: Any,
    root_state: np.ndarray,
    root_goal: np.ndarray,
    phi_one: Callable[[np.ndarray], float],
    parent_draws: np.ndarray,
    actions: np.ndarray,
    rng: np.random.Generator,
    admit: Callable[[np.ndarray], bool],
    *,
    stop_unvisited: bool = True,
    reaches_goal: GoalTest | None = None,
    least: LeastRule = "first",
) -> TreeResult:
    """``_search_nodes`` where a child ``admit`` refuses is dropped, as the authors' RRT drops
    a node out of its observation box: the iteration is spent, and each iteration's parent is
    uniform over the nodes kept so far (floor(u * kept)). With every child admitted it grows
    ``_search_nodes``' tree. If none is kept, the option is the plan's first action (uniform,
    as theirs)."""
    rows = [np.asarray(root_state, dtype=np.float64)[None]]
    goal_rows = [np.asarray(root_goal, dtype=np.float64)[None]]
    values = [phi_one(goal_rows[0])]
    best, best_value = 0, values[0]
    action_rows = actions.astype(np.float64)[:, None, :]
    parent_of: list[int] = []
    kept: list[int] = []  # the plan's action of each kept node
    stop = 0
    last = least == "last"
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
    at_goal = 0
    if reaches_goal is not None:
        at_goal = first_goal(reaches_goal, np.concatenate(goal_rows[1:]))
    node_actions = actions[np.asarray(kept, dtype=np.int64)]
    option, target, reason = _nodes_option(parent_of, node_actions, rng, at_goal, stop, best)
    return TreeResult(option, target, reason, [-1, *parent_of], goal_rows, values, rows)


def _nodes_option(
    parent_of: list[int],
    actions: np.ndarray,
    rng: np.random.Generator,
    at_goal: int,
    stop: int,
    best: int,
) -> tuple[np.ndarray, int, str]:
    """The option of a node-by-node search: the path to the first node at the goal, else to the
    first unvisited one, else to the least-phi one (a random one when that is the root)."""
    if at_goal:  # before (or at) any unvisited stop: only computed children are tested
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
    return actions[path[::-1]], target, reason


def search_buffer(
    bm: Any,
    root_key: np.ndarray,
    root_goal: np.ndarray,
    phi: Phi,
    budget: int,
    low: np.ndarray,
    high: np.ndarray,
    rng: np.random.Generator,
    *,
    phi_one: Callable[[np.ndarray], float] | None = None,
    stop_unvisited: bool = True,
    reaches_goal: GoalTest | None = None,
    least: LeastRule = "first",
    phi_on_keys: bool = False,
) -> TreeResult:
    """Algorithm 1 on B_M (``next_state_from_buffer``), node by node, arguments as in
    ``search_model`` (``phi_on_keys``: phi reads a node's key, not its goal); the goal test
    runs once, when the search ends (budget, unvisited child or frontier), on its children."""
    one = phi_one if phi_one is not None else (lambda goal: float(phi(goal)[0]))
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
        option, target, reason = _finish(
            parents[: last + 1], edge_actions, values[: last + 1], stop, rng, at_goal, least
        )
        return TreeResult(
            option, target, reason, parents[: last + 1], goals[: last + 1], values[: last + 1]
        )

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
        if stop_unvisited and values[child] == 0.0:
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


class RealtimeTree:
    """One tree grown in the real environment, one action at a time (thesis 4.2).

    The explorer calls ``next_action(obs, state)`` for every step while the tree is active
    and ``on_step(next_obs, next_state, action, phi_child)`` after every one; states are the
    env's as ``get_state`` returns them (what ``action_towards`` takes). Three kinds of step:

    - traversal: walking between tree nodes to reach the node to expand (``stored=False``:
      not stored, not frames, counted by the loop as tree steps);
    - expansion: the random action from the reached node (stored, exploratory; its next
      state becomes the child, and phi of it is read before the step's own visit counts);
    - the final option, once the budget is spent: the walk from the agent's node to s_min
      (stored, exploratory: it is the option Algorithm 2 executes).

    The tree ends when a child is unvisited (phi = 0: the agent is already there; only with
    ``stop_unvisited``), when a child reaches the goal (``reaches_goal``, None: never; the
    agent is there, and the real env has ended the episode on that stored step), when the
    option has been walked, or with the episode. Waypoints are reached with
    ``action_towards(state, target_state)``; a waypoint counts as reached within
    ``tolerance`` (L2 on the achieved goal) and is given up after ``max_walk_steps`` actions,
    the walk going on from wherever the agent actually is (node states are the real states
    read after each expansion, so the tree stays consistent with the environment).
    """

    def __init__(
        self,
        root_state: np.ndarray,
        root_goal: np.ndarray,
        phi_root: float,
        budget: int,
        towards: Callable[[np.ndarray, np.ndarray], np.ndarray],
        random_action: Callable[[], np.ndarray],
        rng: np.random.Generator,
        *,
        tolerance: float,
        max_walk_steps: int,
        stop_unvisited: bool = True,
        reaches_goal: GoalTest | None = None,
        least: LeastRule = "first",
    ) -> None:
        self._configure(
            towards, random_action, rng, tolerance, max_walk_steps, stop_unvisited, reaches_goal
        )
        self.least = least
        self.budget = budget
        self.states = [np.array(root_state, dtype=np.float64)]  # env states (get_state)
        self.goals = [np.array(root_goal, dtype=np.float64)]
        self.parents = [-1]
        self.phi = [float(phi_root)]
        self.edge_actions: list[np.ndarray] = [np.zeros(0, np.float32)]
        self.current = 0  # node the agent is at (tree-wise)
        self.walk: deque[int] = deque()
        self.walk_steps = 0
        self.phase = "grow"  # grow | option | done
        self.expanding = False  # the last action was an expansion
        self.last_kind = ""  # traversal | expansion | option
        self.iterations = 0
        self.s_min = 0
        self.reason = ""  # how the tree ended, once decided (``SEARCH_ENDS``)
        self._next_iteration()

    @classmethod
    def restore(
        cls,
        state: dict[str, Any],
        towards: Callable[[np.ndarray, np.ndarray], np.ndarray],
        random_action: Callable[[], np.ndarray],
        rng: np.random.Generator,
        *,
        tolerance: float,
        max_walk_steps: int,
        stop_unvisited: bool = True,
        reaches_goal: GoalTest | None = None,
        least: LeastRule = "first",
    ) -> RealtimeTree:
        """A tree from ``state_dict()`` (a checkpoint), with the explorer's callables and rules
        (which a checkpoint does not hold)."""
        tree = cls.__new__(cls)
        tree._configure(
            towards, random_action, rng, tolerance, max_walk_steps, stop_unvisited, reaches_goal
        )
        tree.least = least
        tree.load_state_dict(state)
        return tree

    def _configure(
        self,
        towards: Callable[[np.ndarray, np.ndarray], np.ndarray],
        random_action: Callable[[], np.ndarray],
        rng: np.random.Generator,
        tolerance: float,
        max_walk_steps: int,
        stop_unvisited: bool,
        reaches_goal: GoalTest | None,
    ) -> None:
        self.towards, self.random_action, self.rng = towards, random_action, rng
        self.tolerance, self.max_walk_steps = tolerance, max_walk_steps
        self.stop_unvisited, self.reaches_goal = stop_unvisited, reaches_goal

    # ----------------------------------------------------------------- tree helpers

    def ancestors(self, node: int) -> list[int]:
        out = [node]
        while node > 0:
            node = self.parents[node]
            out.append(node)
        return out

    def route(self, start: int, goal: int) -> list[int]:
        """Waypoints from ``start`` up to the common ancestor, then down to ``goal``."""
        up, down = self.ancestors(start), self.ancestors(goal)
        common = set(up) & set(down)
        lca = next(n for n in up if n in common)
        ups = up[1 : up.index(lca) + 1]
        downs = down[: down.index(lca)][::-1]
        return ups + downs

    def _next_iteration(self) -> None:
        target = int(self.rng.integers(len(self.states)))  # s_x ~ Uniform(nodes)
        self.walk = deque(self.route(self.current, target))
        self.walk_steps = 0

    def _reached(self, obs: dict[str, np.ndarray], node: int) -> bool:
        diff = np.asarray(obs["achieved_goal"], np.float64) - self.goals[node]
        return float(np.sqrt(diff @ diff)) <= self.tolerance

    # ----------------------------------------------------------------- stepping

    def next_action(
        self, obs: dict[str, np.ndarray], state: np.ndarray
    ) -> tuple[np.ndarray, bool] | None:
        """The next (action, stored) of the tree, or None when the tree is done.

        ``state`` is the real env's current state (what ``action_towards`` takes).
        """
        while self.walk:
            node = self.walk[0]
            if self._reached(obs, node) or self.walk_steps >= self.max_walk_steps:
                self.walk.popleft()
                self.current, self.walk_steps = node, 0
                continue
            self.walk_steps += 1
            action = np.asarray(self.towards(state, self.states[node]), dtype=np.float32)
            self.last_kind = "option" if self.phase == "option" else "traversal"
            return action, self.phase == "option"
        if self.phase == "grow":
            self.expanding = True
            self.last_kind = "expansion"
            return self.random_action(), True
        self.phase = "done"
        return None

    def on_step(
        self, next_obs: dict[str, np.ndarray], state: np.ndarray, action: np.ndarray, phi: float
    ) -> str:
        """After an expansion step: the child is the real ``state`` (and goal) it reached;
        ``phi`` is the density at its achieved goal before the step's own visit counts.

        Returns the tree's ``reason`` when this step decided how it ends, else "".
        """
        if not self.expanding:
            return ""
        self.expanding = False
        child = len(self.states)
        self.states.append(np.array(state, dtype=np.float64))
        self.goals.append(np.array(next_obs["achieved_goal"], dtype=np.float64))
        self.parents.append(self.current)
        self.phi.append(float(phi))
        self.edge_actions.append(np.asarray(action, dtype=np.float32).copy())
        self.current = child
        self.iterations += 1
        if first_goal(self.reaches_goal, self.goals[-1][None]):  # the agent is at the goal
            self.phase, self.reason = "done", "goal"
            return self.reason
        if phi == 0.0 and self.stop_unvisited:  # the agent stands on an unvisited node: done
            self.phase, self.reason = "done", "unvisited"
            return self.reason
        if phi < self.phi[self.s_min] or (self.least == "last" and phi == self.phi[self.s_min]):
            self.s_min = child
        if self.iterations < self.budget:
            self._next_iteration()
            return ""
        target, self.reason = self.s_min, "least-phi"
        if target == 0:
            target, self.reason = int(self.rng.integers(1, len(self.states))), "random"
        self.phase = "option"
        self.walk = deque(self.route(self.current, target))
        self.walk_steps = 0
        return self.reason

    # ----------------------------------------------------------------- state

    def state_dict(self) -> dict[str, Any]:
        return {
            "budget": self.budget,
            "states": np.array(self.states),
            "goals": np.array(self.goals),
            "parents": np.array(self.parents, dtype=np.int64),
            "phi": np.array(self.phi),
            "edge_actions": [a.copy() for a in self.edge_actions],
            "current": self.current,
            "walk": list(self.walk),
            "walk_steps": self.walk_steps,
            "phase": self.phase,
            "expanding": self.expanding,
            "last_kind": self.last_kind,
            "iterations": self.iterations,
            "s_min": self.s_min,
            "reason": self.reason,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.budget = int(state["budget"])
        self.states = [np.asarray(s, np.float64) for s in state["states"]]
        self.goals = [np.asarray(g, np.float64) for g in state["goals"]]
        self.parents = [int(p) for p in state["parents"]]
        self.phi = [float(v) for v in state["phi"]]
        self.edge_actions = [np.asarray(a, np.float32) for a in state["edge_actions"]]
        self.current = int(state["current"])
        self.walk = deque(int(n) for n in state["walk"])
        self.walk_steps = int(state["walk_steps"])
        self.phase = str(state["phase"])
        self.expanding = bool(state["expanding"])
        self.last_kind = str(state["last_kind"])
        self.iterations = int(state["iterations"])
        self.s_min = int(state["s_min"])
        self.reason = str(state["reason"])
