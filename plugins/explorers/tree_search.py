"""What every tree of epsilon_t-greedy shares (thesis Algorithm 1 and section 4.2): the search's
rules as one value (``SearchRules``), its result (``TreeResult``), the plan of a perfect-model
search, the least-phi and goal choices, and the interface of a model source (``TreeModel``).

The searches themselves, one module per model source: ``env_trees`` (the perfect model),
``buffer_trees`` (B_M) and ``realtime_trees`` (trees grown in the real env). The decisions
behind them, with what was measured for them: docs/design-notes.md ("The tree search").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np

from etgl_cli.protocols import ActionChoice, Obs, Transition
from etgl_cli.returns import GoalFunctions
from etgl_plugins.explorers.options import OptionQueue

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

Phi = Callable[[np.ndarray], np.ndarray]
"""Density lookup: nodes' rows [N, ...] (achieved goals, or the points a source counts) -> [N]."""

PhiOne = Callable[[np.ndarray], float]
"""Scalar density lookup of one node's row [1, ...]."""

GoalTest = Callable[[np.ndarray], np.ndarray]
"""Goal test of one search: achieved goals [K, g] -> bool [K] (reaches the desired goal)."""

StopRule = Literal["unvisited", "goal", "both"]
"""When a search stops early: at an unvisited child (thesis), at the goal (authors' code), both."""

LeastRule = Literal["first", "last"]
"""Which node of least phi a full tree returns: the first, strictly below the root's phi (the
thesis's strict argmin), or the last, at most the root's (the authors' ``<=`` test)."""

SEARCH_ENDS = ("goal", "unvisited", "least-phi", "random", "frontier")
"""Every ``TreeResult.reason``, in the order the explorer reports them."""


@dataclass(frozen=True)
class SearchRules:
    """How one search grows and ends, the same on every model source.

    ``phi`` reads nodes' rows [K, ...] -> [K]; ``phi_one`` is its scalar form for one row
    [1, ...] (None: ``phi``'s first value); ``budget`` is N, the nodes a search adds (a
    perfect-model plan holds N draws); ``stop_unvisited`` stops at the first child with
    phi = 0; ``reaches_goal`` (None: no goal stop) at the first child at the desired goal;
    ``least`` picks the least-phi node of a full tree; ``exact_rows``: ``phi`` of many rows
    gives each row's ``one()`` bit for bit (the density's ``exact_rows``).
    """

    phi: Phi
    phi_one: PhiOne | None = None
    budget: int = 20
    stop_unvisited: bool = True
    reaches_goal: GoalTest | None = None
    least: LeastRule = "first"
    exact_rows: bool = False

    def one(self) -> PhiOne:
        """``phi_one``, or ``phi`` read for one row where the density has no scalar form."""
        if self.phi_one is not None:
            return self.phi_one
        phi = self.phi
        return lambda row: float(phi(row)[0])

    def rows(self, rows: np.ndarray) -> np.ndarray:
        """phi of every row of ``rows`` [K, ...] -> float64 [K], each row's number as
        ``one()`` reads it alone: in one ``phi`` call where that is exact, else row by row
        (a density's vectorised arithmetic may round differently from its one-row form)."""
        if self.exact_rows:
            return np.asarray(self.phi(rows), dtype=np.float64)
        one = self.one()
        return np.array([one(rows[i : i + 1]) for i in range(rows.shape[0])], dtype=np.float64)


@dataclass(frozen=True)
class TreeSetup:
    """What every model source takes from the explorer: the options a search's rules are made
    of (``budget``, ``stop``, ``least``; ``goal_fns`` where a search stops at the goal), the
    explorer's stream ``rng`` (every draw of a search comes from it) and its action box."""

    budget: int
    stop_unvisited: bool
    least: LeastRule
    goal_fns: GoalFunctions | None
    rng: np.random.Generator
    low: np.ndarray
    high: np.ndarray
    random_action: Callable[[], np.ndarray]

    def rules(
        self, phi: Phi, phi_one: PhiOne | None, desired_goal: Any, exact_rows: bool = False
    ) -> SearchRules:
        """The rules of one search towards ``desired_goal`` (None only without the goal
        stop), reading ``phi`` as it stands."""
        return SearchRules(
            phi,
            phi_one,
            self.budget,
            self.stop_unvisited,
            self.goal_test(desired_goal),
            self.least,
            exact_rows,
        )

    def goal_test(self, desired_goal: Any) -> GoalTest | None:
        """The goal test of one search (None without the goal stop): achieved goals [K, g]
        -> bool [K], by the env's ``compute_terminated`` against ``desired_goal``."""
        fns = self.goal_fns
        if fns is None:
            return None
        # one row per node, sliced per call: goal functions take equal shapes (as in
        # ``returns.py``), and slicing costs less than broadcast_to (~0.3 us against ~6 us)
        goal = np.asarray(desired_goal, dtype=np.float64).reshape(-1)
        desired = np.empty((self.budget + 1, goal.shape[0]))
        desired[:] = goal
        compute_terminated = fns.compute_terminated
        g = goal.shape[0]

        def test(goals: np.ndarray) -> np.ndarray:
            achieved = np.asarray(goals, dtype=np.float64)[:, :g]  # (rows may carry points)
            done = compute_terminated(achieved, desired[: achieved.shape[0]], None)
            return np.asarray(done, dtype=bool).reshape(achieved.shape[0])

        return test


class TreeModel(Protocol):
    """One source of epsilon_t-greedy's trees (``explorer.model``: the perfect model, B_M,
    real-time trees), chosen once when the explorer is built. The explorer's calls::

        trees.begin_episode()                        # at every episode start
        choice = trees.next_action(obs)              # the option or tree under way, if any
        if choice is None and explorer.decide():     # with probability epsilon:
            choice, ended = trees.start(obs)         #   a search from obs, its first action
        if choice is None: the greedy action
        ...env.step...
        ended = trees.observe(transition, stored)    # after every step

    ``ended`` is how a search ended (``SEARCH_ENDS``) where that call decided it, else "".
    A source counts its own phi, ``density`` (every stored step's next point, never a tree
    node); ``last_search`` is its last search's tree (None where it keeps none).
    """

    density: Any
    last_search: TreeResult | None

    def begin_episode(self) -> None: ...

    def next_action(self, obs: Obs) -> ActionChoice | None: ...

    def start(self, obs: Obs) -> tuple[ActionChoice, str]: ...

    def observe(self, transition: Transition, stored: bool) -> str: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class PlannedTrees:
    """A model source whose search returns a whole option at once (the perfect model, B_M),
    run open-loop. Subclasses implement ``search(obs) -> TreeResult`` and ``observe``."""

    def __init__(self, setup: TreeSetup, density: Any) -> None:
        self.setup = setup
        self.density = density
        self.queue = OptionQueue()
        self.last_search: TreeResult | None = None

    def search(self, obs: Obs) -> TreeResult:
        raise NotImplementedError

    def begin_episode(self) -> None:
        self.queue.clear()

    def next_action(self, obs: Obs) -> ActionChoice | None:
        return self.queue.next_choice()

    def start(self, obs: Obs) -> tuple[ActionChoice, str]:
        result = self.last_search = self.search(obs)
        return self.queue.start(result.actions), result.reason

    def state_dict(self) -> dict[str, Any]:
        act_dim = self.setup.low.shape[0]
        return {"queue": self.queue.state(act_dim), "density": self.density.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.queue.load(state["queue"])
        self.density.load_state_dict(state["density"])


def build_density(spec: dict[str, Any], ctx: BuildContext, point_dim: int | None = None) -> Any:
    """phi's density: over achieved goals, or over points of ``point_dim`` (then with no
    coverage spec, which describes achieved goals)."""
    if point_dim is not None:
        ctx = dataclasses.replace(ctx, goal_dim=point_dim, coverage=None)
    return ctx.build("densities", spec)


def density_lookup(density: Any) -> PhiOne | None:
    """The density's scalar lookup for one search (no visit is counted during a search)."""
    lookup = getattr(density, "scalar_lookup", None)
    return lookup() if lookup is not None else getattr(density, "value_one", None)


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


def finish(
    parents: np.ndarray,
    edge_actions: np.ndarray,
    phi: np.ndarray,
    stop: int,
    rng: np.random.Generator,
    goal: int,
    least: LeastRule,
) -> tuple[np.ndarray, int, str]:
    """Option actions, target and reason of a tree held in arrays, given the first unvisited
    node ``stop`` (or none, ``stop`` >= nodes), the first node at the goal ``goal`` (or none,
    0) and the ``least`` rule."""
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
