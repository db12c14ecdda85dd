"""epsilon_t-greedy (thesis 4.1-4.2, Algorithms 1-2): epsilon-greedy whose exploratory move is
an option found by a density tree search.

The decisions behind it, with what was measured for them: docs/design-notes.md
("epsilon_t-greedy").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field, field_validator

from etgl_cli.config import applies_when
from etgl_cli.errors import UserError
from etgl_cli.protocols import ActionChoice, Obs, Policy, Reversible, Transition
from etgl_cli.returns import GoalFunctions
from etgl_plugins.densities import DEFAULT_DENSITY, validate_density_spec
from etgl_plugins.explorers.buffer_model import BufferModel
from etgl_plugins.explorers.options import OptionExplorer, ScheduleFields
from etgl_plugins.explorers.tree_search import (
    SEARCH_ENDS,
    GoalTest,
    LeastRule,
    RealtimeTree,
    StopRule,
    TreeResult,
    draw_plan,
    plan_draws,
    search_buffer,
    search_model,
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
    batch: Literal["nodes", "levels"] = Field(
        "nodes",
        description="Perfect model: one simulate call per node, or per tree level (speculative).",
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
    """epsilon_t-greedy: with prob. epsilon an option from a density tree search, else greedy."""

    Config = ETGreedyConfig

    def __init__(self, config: ETGreedyConfig, ctx: BuildContext) -> None:
        super().__init__(config, ctx)
        self.mode = config.model
        self.budget = int(config.budget)
        self.batch = config.batch
        caps = frozenset(getattr(ctx, "capabilities", ()))
        env_name = getattr(ctx, "env_name", "this environment")
        self.stop = config.stop
        self.least = config.least
        self.stop_unvisited = config.stop in ("unvisited", "both")
        self.goal_fns = _goal_functions(config, ctx, env_name)
        self.searches = dict.fromkeys(SEARCH_ENDS, 0)
        self.model = None
        self.env = None
        self.admit: Callable[[np.ndarray], bool] | None = None
        if self.mode == "env":
            if "model" not in caps or ctx.model is None:
                raise UserError(
                    f"explorer et-greedy with model=env needs the environment's model "
                    f"(get_state/set_state/simulate), which '{env_name}' does not offer. Use "
                    "--set explorer.model=buffer (the replay-buffer model B_M) instead."
                )
            self.model = ctx.model
            if config.density_on == "model":
                self.model = _PointedModel.of(ctx.model, ctx.goal_dim, env_name)
                ctx = dataclasses.replace(ctx, goal_dim=self.model.point_dim, coverage=None)
                if config.node_box == "model":
                    self.admit = self.model.admit
                if self.admit is not None and config.batch == "levels":
                    raise UserError(
                        f"explorer et-greedy on '{env_name}' drops tree nodes outside the box "
                        "its model declares, which grows a tree node by node, not level by "
                        "level. Use --set explorer.batch=nodes, or --set explorer.node_box=none "
                        "to keep every node."
                    )
        elif self.mode == "realtime":
            self.env = env = _reversible_env(ctx, caps, env_name)
            self._get_state = getattr(env, "get_state", None)
            self.reach_tolerance = float(config.reach_tolerance)
            self.max_walk_steps = int(config.max_walk_steps)
        self.group_on = config.group_on
        self.bm: BufferModel | None = None
        # group_on=point: B_M's keys are the env's point of each observation, phi counts them
        self.observation_points: Callable[[np.ndarray], np.ndarray] | None = None
        if self.mode == "buffer":
            self.bm, self.observation_points = _buffer_model(config, ctx, env_name)
            if self.observation_points is not None:
                ctx = dataclasses.replace(ctx, goal_dim=self.bm.key_dim, coverage=None)
        self.density = ctx.build("densities", config.density)
        self.tree: RealtimeTree | None = None
        self.tree_desired: np.ndarray | None = None  # the desired goal of the tree's episode
        self.last_search: TreeResult | None = None

    # ----------------------------------------------------------------- searches

    def phi(self, goals: np.ndarray) -> np.ndarray:
        if isinstance(self.model, _PointedModel):  # search rows: [achieved goal | point]
            return self.density.value(np.asarray(goals)[..., self.model.goal_dim :])
        return self.density.value(goals)

    def _phi_one(self) -> Any:
        """The density's scalar lookup for one search (no visit is counted during a search)."""
        lookup = getattr(self.density, "scalar_lookup", None)
        one = lookup() if lookup is not None else getattr(self.density, "value_one", None)
        if one is None or not isinstance(self.model, _PointedModel):
            return one
        g = self.model.goal_dim
        return lambda row: one(row[:, g:])  # a node's [1, g + d] row

    def reaches_goal(self, desired_goal: np.ndarray) -> GoalTest | None:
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

    def make_option(self, obs: Obs) -> np.ndarray:
        reaches_goal = self.reaches_goal(obs["desired_goal"])
        if self.mode == "env":
            draw = draw_plan if self.admit is None else plan_draws  # (the same draws)
            parents, actions = draw(self.rng, self.budget, self.low, self.high)
            state = self.model.get_state()
            root = obs["achieved_goal"]
            if isinstance(self.model, _PointedModel):
                root = np.concatenate([root, self.model.points(state[None])[0]])
            result = search_model(
                self.model,
                state,
                root,
                self.phi,
                parents,
                actions,
                self.rng,
                batch=self.batch,
                phi_one=self._phi_one(),
                stop_unvisited=self.stop_unvisited,
                reaches_goal=reaches_goal,
                least=self.least,
                admit=self.admit,
            )
        else:
            assert self.bm is not None
            result = search_buffer(
                self.bm,
                self._key(obs),
                obs["achieved_goal"],
                self.phi,
                self.budget,
                self.low,
                self.high,
                self.rng,
                phi_one=self._phi_one(),
                stop_unvisited=self.stop_unvisited,
                reaches_goal=reaches_goal,
                least=self.least,
                phi_on_keys=self.observation_points is not None,
            )
        self.last_search = result
        self.searches[result.reason] += 1
        return result.actions

    def _key(self, obs: Obs) -> np.ndarray:
        """What B_M groups ``obs`` on: one of its entries, or the env's point of it."""
        if self.observation_points is not None:
            return self.observation_points(np.asarray(obs["observation"])[None])[0]
        return np.asarray(obs[self.group_on])

    def _state(self, obs: Obs) -> np.ndarray:
        """The real env's current state, as ``action_towards`` takes it."""
        if self._get_state is not None:
            return self._get_state()
        return np.asarray(obs["observation"])

    def _start_tree(self, obs: Obs) -> RealtimeTree:
        assert self.env is not None
        self.tree_desired = np.array(obs["desired_goal"], dtype=np.float64)
        return RealtimeTree(
            self._state(obs),
            obs["achieved_goal"],
            float(self.phi(np.asarray(obs["achieved_goal"])[None])[0]),
            self.budget,
            self.env.action_towards,
            self.random_action,
            self.rng,
            tolerance=self.reach_tolerance,
            max_walk_steps=self.max_walk_steps,
            stop_unvisited=self.stop_unvisited,
            reaches_goal=self.reaches_goal(self.tree_desired),
            least=self.least,
        )

    # ----------------------------------------------------------------- Explorer protocol

    def begin_episode(self, obs: Obs) -> None:
        super().begin_episode(obs)
        self.tree = None

    def act(self, obs: Obs, policy: Policy) -> ActionChoice:
        if self.mode != "realtime":
            return super().act(obs, policy)
        if self.tree is not None:
            step = self.tree.next_action(obs, self._state(obs))
            if step is not None:
                return ActionChoice(step[0], stored=step[1], exploratory=True)
            self.tree = None
        if self.decide():
            self.tree = self._start_tree(obs)
            step = self.tree.next_action(obs, self._state(obs))
            assert step is not None  # a new tree always expands or walks first
            return ActionChoice(step[0], stored=step[1], exploratory=True)
        # A greedy step takes the deterministic action (SAC: its mean, not a sample).
        return ActionChoice(np.asarray(getattr(policy, "greedy", policy)(obs), dtype=np.float32))

    def observe(self, transition: Transition, stored: bool) -> None:
        next_goal = np.asarray(transition.next_obs["achieved_goal"])[None]
        if self.tree is not None and self.tree.expanding:
            phi = float(self.phi(next_goal)[0])  # before this step's own visit counts
            state = self._state(transition.next_obs)  # the env is at the next state now
            reason = self.tree.on_step(transition.next_obs, state, transition.action, phi)
            if reason:
                self.searches[reason] += 1
        if not stored:
            return
        if isinstance(self.model, _PointedModel):  # the env is at the next state now
            next_goal = self.model.points(self.model.get_state()[None])
        next_key = None if self.bm is None else self._key(transition.next_obs)
        if self.observation_points is not None and next_key is not None:
            next_goal = next_key[None]  # phi counts the point B_M groups on
        self.density.increment(next_goal)
        if self.bm is not None:
            self.bm.add(
                self._key(transition.obs),
                transition.action,
                next_key,
                transition.next_obs["achieved_goal"],
                self.rng,
            )

    def stats(self) -> dict[str, float]:
        out = super().stats()
        for reason, key in SEARCH_STATS.items():
            out[key] = float(self.searches[reason])
        return out

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        state["density"] = self.density.state_dict()
        if self.bm is not None:
            state["bm"] = self.bm.state_dict()
        state["tree"] = None if self.tree is None else self.tree.state_dict()
        state["tree_desired"] = None if self.tree_desired is None else self.tree_desired.copy()
        state["searches"] = dict(self.searches)
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.density.load_state_dict(state["density"])
        if self.bm is not None:
            self.bm.load_state_dict(state["bm"])
        # checkpoints written before the counts existed resume from zero
        counts = state.get("searches", {})
        self.searches = {reason: int(counts.get(reason, 0)) for reason in SEARCH_ENDS}
        desired = state.get("tree_desired")
        self.tree_desired = None if desired is None else np.asarray(desired, np.float64)
        self.tree = None
        if state.get("tree") is not None:
            self.tree = self._start_tree_from_state(state["tree"])

    def _start_tree_from_state(self, tree_state: dict[str, Any]) -> RealtimeTree:
        assert self.env is not None
        reaches_goal = None
        if self.goal_fns is not None:
            if self.tree_desired is None:
                raise ValueError("a real-time tree with the goal stop needs its desired goal")
            reaches_goal = self.reaches_goal(self.tree_desired)
        return RealtimeTree.restore(
            tree_state,
            self.env.action_towards,
            self.random_action,
            self.rng,
            tolerance=self.reach_tolerance,
            max_walk_steps=self.max_walk_steps,
            stop_unvisited=self.stop_unvisited,
            reaches_goal=reaches_goal,
            least=self.least,
        )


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


def _buffer_model(
    config: ETGreedyConfig, ctx: BuildContext, env_name: str
) -> tuple[BufferModel, Callable[[np.ndarray], np.ndarray] | None]:
    """B_M keyed as ``group_on`` says, and the env's ``observation_points`` where it keys on
    them (None otherwise)."""
    points = None
    if config.group_on == "point":
        points, key_dim = _observation_points(ctx, env_name)
    else:
        key_dim = ctx.goal_dim if config.group_on == "achieved_goal" else ctx.obs_dim
    bm = BufferModel(
        key_dim,
        ctx.act_dim,
        ctx.goal_dim,
        config.delta,
        config.max_group_size,
        config.max_groups,
        key_is_goal=config.group_on == "achieved_goal",
    )
    return bm, points


def _observation_points(
    ctx: BuildContext, env_name: str
) -> tuple[Callable[[np.ndarray], np.ndarray], int]:
    """The env's ``observation_points`` (observations [N, o] -> points [N, d]) and d."""
    points = getattr(ctx.model, "observation_points", None)
    if not callable(points):
        raise UserError(
            f"explorer et-greedy with group_on=point groups B_M's transitions on the point "
            f"the environment declares in its observation (observation_points, e.g. a hand), "
            f"which '{env_name}' does not declare. Use --set explorer.group_on=achieved_goal "
            "or --set explorer.group_on=observation."
        )
    return points, int(ctx.model.density_point_dim)


def _reversible_env(ctx: BuildContext, caps: frozenset[str], env_name: str) -> Reversible:
    """The env a real-time tree walks: ``ctx.reversible`` where the core gives it, else its
    model."""
    env = getattr(ctx, "reversible", None) or ctx.model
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


class _PointedModel:
    """The env's model with each node's density point after its achieved goal (``density_on
    = "model"``): the search's phi reads the point, its goal test the goal."""

    def __init__(self, model: Any, goal_dim: int, point_dim: int) -> None:
        self.model = model
        self.goal_dim = goal_dim
        self.point_dim = point_dim
        self.points = model.density_points
        box = getattr(model, "density_point_box", None)
        self.admit = None if box is None else _box_test(goal_dim, *box)

    @staticmethod
    def of(model: Any, goal_dim: int, env_name: str) -> _PointedModel:
        if not callable(getattr(model, "density_points", None)):
            raise UserError(
                f"explorer et-greedy with density_on=model needs the environment's model to "
                f"declare the point phi counts (density_points(states)), which '{env_name}' "
                "does not. Use --set explorer.density_on=achieved_goal."
            )
        return _PointedModel(model, goal_dim, int(model.density_point_dim))

    def get_state(self) -> np.ndarray:
        return self.model.get_state()

    def set_state(self, state: np.ndarray) -> None:
        self.model.set_state(state)

    def simulate(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        nxt, goals = self.model.simulate(states, actions, rng)
        return nxt, np.concatenate([goals, self.points(nxt)], axis=1)


def _box_test(goal_dim: int, low: Any, high: Any) -> Callable[[np.ndarray], bool]:
    """A node row [1, g + d] -> whether its point lies in [low, high] (bounds included)."""
    lo = [float(v) for v in low]
    hi = [float(v) for v in high]

    def inside(row: np.ndarray) -> bool:
        point = row[0, goal_dim:].tolist()
        return all(a <= v <= b for a, v, b in zip(lo, point, hi, strict=True))

    return inside
