"""Trees grown in the real environment (``explorer.model = "realtime"``, thesis 4.2,
Assumption 1): ``RealtimeTree`` is one tree, a state machine that yields one action at a time;
``RealtimeTreeModel`` is the model source that starts one at each decision to explore and
steps it through the loop.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from etgl_cli.errors import UserError
from etgl_cli.protocols import ActionChoice, Obs, Reversible, Transition
from etgl_plugins.explorers.tree_search import (
    SearchRules,
    TreeResult,
    TreeSetup,
    build_density,
    first_goal,
)

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext
    from etgl_plugins.explorers.et_greedy import ETGreedyConfig


@dataclass(frozen=True)
class RealtimeMoves:
    """How a real-time tree moves the agent: ``towards(state, target_state) -> action`` walks
    to a waypoint, reached within ``tolerance`` (L2 on the achieved goal) or given up after
    ``max_walk_steps`` actions; ``random_action()`` is an expansion's action."""

    towards: Callable[[np.ndarray, np.ndarray], np.ndarray]
    random_action: Callable[[], np.ndarray]
    tolerance: float
    max_walk_steps: int


class RealtimeTreeModel:
    """Real-time trees as a source of trees: one ``RealtimeTree`` at a time, walked and grown
    in the real env; its node states are the env's as ``get_state`` returns them (the
    observation where the env has no ``get_state``)."""

    last_search: TreeResult | None = None  # (a real-time tree is no search result)

    def __init__(self, config: ETGreedyConfig, ctx: BuildContext, setup: TreeSetup) -> None:
        env = _reversible_env(ctx, getattr(ctx, "env_name", "this environment"))
        self._get_state = getattr(env, "get_state", None)
        self.moves = RealtimeMoves(
            env.action_towards,
            setup.random_action,
            float(config.reach_tolerance),
            int(config.max_walk_steps),
        )
        self.setup = setup
        self.density = build_density(config.density, ctx)
        self.tree: RealtimeTree | None = None
        self.tree_desired: np.ndarray | None = None  # the desired goal of the tree's episode

    def _state(self, obs: Obs) -> np.ndarray:
        """The real env's current state, as ``action_towards`` takes it."""
        if self._get_state is not None:
            return self._get_state()
        return np.asarray(obs["observation"])

    def _rules(self) -> SearchRules:
        """The rules of the tree of ``tree_desired``'s episode."""
        return self.setup.rules(self.density.value, None, self.tree_desired)

    def begin_episode(self) -> None:
        self.tree = None

    def next_action(self, obs: Obs) -> ActionChoice | None:
        if self.tree is not None:
            step = self.tree.next_action(obs, self._state(obs))
            if step is not None:
                return ActionChoice(step[0], stored=step[1], exploratory=True)
            self.tree = None
        return None

    def start(self, obs: Obs) -> tuple[ActionChoice, str]:
        self.tree_desired = np.array(obs["desired_goal"], dtype=np.float64)
        rules = self._rules()
        root_goal = obs["achieved_goal"]
        phi_root = float(rules.phi(np.asarray(root_goal)[None])[0])
        state = self._state(obs)
        self.tree = RealtimeTree(state, root_goal, phi_root, rules, self.moves, self.setup.rng)
        step = self.tree.next_action(obs, state)
        assert step is not None  # a new tree always expands or walks first
        return ActionChoice(step[0], stored=step[1], exploratory=True), ""

    def observe(self, transition: Transition, stored: bool) -> str:
        """Grows the tree on an expansion step (phi read before this step's own visit
        counts), then counts a stored step's next achieved goal."""
        next_goal = np.asarray(transition.next_obs["achieved_goal"])[None]
        ended = ""
        if self.tree is not None and self.tree.expanding:
            phi = float(self.density.value(next_goal)[0])
            state = self._state(transition.next_obs)  # the env is at the next state now
            ended = self.tree.on_step(transition.next_obs, state, transition.action, phi)
        if stored:
            self.density.increment(next_goal)
        return ended

    def state_dict(self) -> dict[str, Any]:
        return {
            "density": self.density.state_dict(),
            "tree": None if self.tree is None else self.tree.state_dict(),
            "tree_desired": None if self.tree_desired is None else self.tree_desired.copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.density.load_state_dict(state["density"])
        desired = state.get("tree_desired")  # (absent from checkpoints older than the counts)
        self.tree_desired = None if desired is None else np.asarray(desired, np.float64)
        self.tree = None
        if state.get("tree") is not None:
            if self.setup.goal_fns is not None and self.tree_desired is None:
                raise ValueError("a real-time tree with the goal stop needs its desired goal")
            self.tree = RealtimeTree.restore(
                state["tree"], self._rules(), self.moves, self.setup.rng
            )


def _reversible_env(ctx: BuildContext, env_name: str) -> Reversible:
    """The env a real-time tree walks: ``ctx.reversible`` where the core gives it, else its
    model."""
    env = getattr(ctx, "reversible", None) or ctx.model
    caps = frozenset(getattr(ctx, "capabilities", ()))
    if "reversible" not in caps or (env is not None and not isinstance(env, Reversible)):
        raise UserError(
            f"explorer et-greedy with model=realtime needs a reversible environment "
            f"(Assumption 1) with action_towards(state, target_state) to walk back "
            f"along the tree, and '{env_name}' is not one. Use --set explorer.model=env "
            "(if it has model access) or --set explorer.model=buffer instead."
        )
    if env is None:
        raise UserError(
            f"explorer et-greedy with model=realtime needs to call the environment's "
            f"action_towards, but '{env_name}' offers no model access and the build "
            "context hands explorers no other handle on it. Use "
            "--set explorer.model=buffer instead."
        )
    return env


class RealtimeTree:
    """One tree grown in the real environment, one action at a time (thesis 4.2).

    The source calls ``next_action(obs, state)`` for every step while the tree is active
    and ``on_step(next_obs, next_state, action, phi_child)`` after every one; states are the
    env's as ``get_state`` returns them (what ``action_towards`` takes). Three kinds of step:

    - traversal: walking between tree nodes to reach the node to expand (``stored=False``:
      not stored, not frames, counted by the loop as tree steps);
    - expansion: the random action from the reached node (stored, exploratory; its next
      state becomes the child, and phi of it is read before the step's own visit counts);
    - the final option, once the budget is spent: the walk from the agent's node to s_min
      (stored, exploratory: it is the option Algorithm 2 executes).

    The tree ends when a child is unvisited (phi = 0: the agent is already there; only with
    ``rules.stop_unvisited``), when a child reaches the goal (``rules.reaches_goal``, None:
    never; the agent is there, and the real env has ended the episode on that stored step),
    when the option has been walked, or with the episode. Waypoints are reached with
    ``moves.towards(state, target_state)`` (``RealtimeMoves``), the walk going on from
    wherever the agent actually is (node states are the real states read after each
    expansion, so the tree stays consistent with the environment).
    """

    def __init__(
        self,
        root_state: np.ndarray,
        root_goal: np.ndarray,
        phi_root: float,
        rules: SearchRules,
        moves: RealtimeMoves,
        rng: np.random.Generator,
    ) -> None:
        self.rules, self.moves, self.rng = rules, moves, rng
        self.budget = rules.budget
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
        rules: SearchRules,
        moves: RealtimeMoves,
        rng: np.random.Generator,
    ) -> RealtimeTree:
        """A tree from ``state_dict()`` (a checkpoint), with the source's rules and moves
        (which a checkpoint does not hold; its budget is the checkpoint's)."""
        tree = cls.__new__(cls)
        tree.rules, tree.moves, tree.rng = rules, moves, rng
        tree.load_state_dict(state)
        return tree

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
        return float(np.sqrt(diff @ diff)) <= self.moves.tolerance

    # ----------------------------------------------------------------- stepping

    def next_action(
        self, obs: dict[str, np.ndarray], state: np.ndarray
    ) -> tuple[np.ndarray, bool] | None:
        """The next (action, stored) of the tree, or None when the tree is done.

        ``state`` is the real env's current state (what ``action_towards`` takes).
        """
        max_walk_steps = self.moves.max_walk_steps
        while self.walk:
            node = self.walk[0]
            if self._reached(obs, node) or self.walk_steps >= max_walk_steps:
                self.walk.popleft()
                self.current, self.walk_steps = node, 0
                continue
            self.walk_steps += 1
            action = np.asarray(self.moves.towards(state, self.states[node]), dtype=np.float32)
            self.last_kind = "option" if self.phase == "option" else "traversal"
            return action, self.phase == "option"
        if self.phase == "grow":
            self.expanding = True
            self.last_kind = "expansion"
            return self.moves.random_action(), True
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
        rules = self.rules
        if first_goal(rules.reaches_goal, self.goals[-1][None]):  # the agent is at the goal
            self.phase, self.reason = "done", "goal"
            return self.reason
        if phi == 0.0 and rules.stop_unvisited:  # the agent stands on an unvisited node: done
            self.phase, self.reason = "done", "unvisited"
            return self.reason
        least = self.phi[self.s_min]
        if phi < least or (rules.least == "last" and phi == least):
            self.s_min = child
        if self.iterations < self.budget:
            self._next_iteration()
            return ""
        return self._begin_option()

    def _begin_option(self) -> str:
        """The budget is spent: walk to s_min (a random non-root node where that is the root)."""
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
