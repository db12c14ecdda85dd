"""The perfect model's whole-tree search (``explorer.batch = "auto"``): where no search can
stop early it steps the tree in one ``simulate_tree`` call, and must pick what the node-by-node
search picks, draw for draw: the option, its target and reason, every draw from the explorer's
stream, and the tree's arrays. Both searches run here on the same machine, so the comparison
holds on any CPU (no recorded numbers)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from etgl_cli.build import BuildContext
from etgl_cli.protocols import Transition
from etgl_cli.returns import GoalFunctions
from etgl_plugins.densities.grid import GridConfig, GridDensity
from etgl_plugins.envs.pointpush import PointPush
from etgl_plugins.envs.umaze import UMaze
from etgl_plugins.explorers.env_trees import PointedModel, search_model
from etgl_plugins.explorers.et_greedy import EpsilonTGreedy, ETGreedyConfig
from etgl_plugins.explorers.tree_search import SearchRules, TreeResult, draw_plan


class DriftWorld:
    """A deterministic stand-in model: a state (x, y) moves by 0.7 x the action, clipped to
    [0, 6]^2 (corners and edges make repeated cells). ``simulate`` one row at a time (as the
    node search calls it), ``simulate_tree`` of a whole tree level by level, as the MuJoCo
    envs step it (``until`` included); ``density_points`` the state halved (a point of its
    own for ``PointedModel``)."""

    density_point_dim = 2

    def __init__(self) -> None:
        self.tree_calls = 0

    def step(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return np.clip(states + 0.7 * np.asarray(actions, np.float64), 0.0, 6.0)

    def simulate(self, states: Any, actions: Any, rng: Any) -> tuple[np.ndarray, np.ndarray]:
        nxt = self.step(np.asarray(states, np.float64), actions)
        return nxt, nxt.copy()

    def simulate_tree(
        self, root_state: Any, parents: np.ndarray, actions: np.ndarray, until: Any = None
    ) -> tuple[np.ndarray, np.ndarray]:
        self.tree_calls += 1
        n = parents.shape[0] + 1
        states = np.full((n, 2), np.nan)
        states[0] = root_state
        depth = [0]
        for parent in parents.tolist():
            depth.append(depth[parent] + 1)
        bound = n
        for d in range(1, max(depth) + 1):
            nodes = [k for k in range(1, n) if depth[k] == d and k < bound]
            if not nodes:
                break
            states[nodes] = self.step(
                states[parents[np.array(nodes) - 1]], actions[np.array(nodes) - 1]
            )
            if until is not None:
                bound = min(bound, until(nodes, states[nodes], states[nodes].copy()))
        # the row the model returns for the root is its own (the search replaces it)
        return states, states + 100.0 * (np.arange(n) == 0)[:, None]

    def density_points(self, states: np.ndarray) -> np.ndarray:
        return np.asarray(states)[:, :2] / 2.0


def grid(cell: float, rng: np.random.Generator, points: np.ndarray) -> GridDensity:
    """A grid density with random counts (0 to 3 visits, many ties) at ``points``."""
    density = GridDensity(GridConfig(cell=cell), BuildContext(**CTX, goal_dim=points.shape[1]))
    keep = points[rng.random(points.shape[0]) < 0.6]
    density.increment(keep)
    density.increment(keep[: keep.shape[0] // 2], float(rng.integers(1, 3)))
    return density


CTX: dict[str, Any] = {
    "env_name": "test",
    "seed": 0,
    "gamma": 0.99,
    "obs_dim": 2,
    "act_dim": 2,
    "action_low": np.full(2, -1, np.float32),
    "action_high": np.full(2, 1, np.float32),
    "horizon": 100,
    "total_frames": 1000,
    "capabilities": frozenset({"model"}),
    "goal_fns": None,
}


def goal_test(desired: np.ndarray, radius: float) -> Any:
    """Achieved goals [K, >= 2] -> within ``radius`` of ``desired`` (as a goal env's test)."""
    return lambda goals: np.linalg.norm(goals[:, :2] - desired, axis=1) <= radius


def assert_same_search(tree: TreeResult, nodes: TreeResult) -> None:
    assert (tree.target, tree.reason) == (nodes.target, nodes.reason)
    assert tree.actions.dtype == nodes.actions.dtype
    assert np.array_equal(tree.actions, nodes.actions)
    for name in ("parents", "goals", "phi", "states"):
        ours, theirs = getattr(tree, name), getattr(nodes, name)
        assert ours.dtype == theirs.dtype and np.array_equal(ours, theirs), name


def both_searches(
    model: Any, root: np.ndarray, goal: np.ndarray, plan: Any, rules: SearchRules, seed: int
) -> tuple[TreeResult, TreeResult]:
    """The search by ``auto`` and by ``nodes`` from one stream state each; the streams must
    end in the same state (the "random" end draws from it)."""
    ours, theirs = np.random.default_rng(seed), np.random.default_rng(seed)
    tree = search_model(model, root, goal, *plan, rules, ours, batch="auto")
    nodes = search_model(model, root, goal, *plan, rules, theirs, batch="nodes")
    assert ours.bit_generator.state == theirs.bit_generator.state
    return tree, nodes


@pytest.mark.parametrize("pointed", [False, True], ids=["goals", "density_points"])
def test_whole_tree_search_equals_the_node_search_on_random_trees(pointed: bool) -> None:
    rng = np.random.default_rng(11)
    world = DriftWorld()
    model: Any = PointedModel(world, 2, 2) if pointed else world
    low, high = np.full(2, -1.0), np.full(2, 1.0)
    ends = dict.fromkeys(["goal", "unvisited", "least-phi", "random"], 0)
    for trial in range(400):
        root = rng.uniform(0, 6, 2).round(1)
        cells = rng.uniform(0, 6, (60, 2))
        density = grid(float(rng.choice([0.5, 1.0, 2.0])), rng, cells / (2 if pointed else 1))
        desired = rng.uniform(0, 6, 2)
        phi = density.value if not pointed else lambda r, d=density: d.value(r[..., 2:])
        one = density.scalar_lookup()
        phi_one = one if not pointed else lambda r, f=one: f(r[:, 2:])
        rules = SearchRules(
            phi,
            phi_one,
            budget=int(rng.integers(1, 41)),
            stop_unvisited=bool(trial % 3),  # (and with a goal test: stop = "both")
            reaches_goal=goal_test(desired, float(rng.choice([0.0, 0.3, 1.0])))
            if trial % 3 != 1
            else None,
            least=rng.choice(["first", "last"]),
            exact_rows=bool(trial % 2),  # row by row, or one vectorised lookup
        )
        plan = draw_plan(rng, rules.budget, low, high)
        row = np.concatenate([root, root / 2]) if pointed else root
        calls = world.tree_calls
        tree, nodes = both_searches(model, root, row, plan, rules, trial)
        assert world.tree_calls == calls + 1  # auto stepped the tree in one call
        assert_same_search(tree, nodes)
        ends[tree.reason] += 1
    assert min(ends.values()) >= 10, ends  # every way a search ends, many times


def real_states(env: Any, rng: np.random.Generator, steps: int) -> np.ndarray:
    """States of episodes driven fast with slowly changing turns (into walls and blocks)."""
    env.reset(seed=int(rng.integers(2**31)))
    out, turn = [], 0.0
    for t in range(steps):
        if t % 25 == 0:
            turn = float(rng.uniform(-0.25, 0.25))
        _, _, terminated, truncated, _ = env.step(np.array([rng.choice([1.0, -1.0]), turn], "f"))
        out.append(env.get_state())
        if terminated or truncated:
            env.reset()
    return np.array(out)


@pytest.mark.parametrize("env_class", [UMaze, PointPush], ids=["umaze", "pointpush"])
def test_whole_tree_search_equals_the_node_search_on_the_mujoco_envs(env_class: Any) -> None:
    """Real roots (against walls and blocks), the presets' 40 nodes, the env's own goal test
    against goals near the roots, and phi from visits along the episodes."""
    env = env_class()
    rng = np.random.default_rng(5)
    states = real_states(env, rng, 400)
    xy = states[:, 1:3]  # mjSTATE_INTEGRATION: time, then qpos (x, y, ...)
    low, high = env.action_space.low, env.action_space.high
    reasons = set()
    for trial in range(36):
        root = states[rng.integers(states.shape[0])]
        density = grid(0.5, rng, xy + rng.normal(0, 0.3, xy.shape))
        desired = np.tile(root[1:3] + rng.normal(0, 1.0, 2), (41, 1))
        rules = SearchRules(
            density.value,
            density.scalar_lookup(),
            budget=40,
            stop_unvisited=trial % 3 != 0,
            reaches_goal=None
            if trial % 3 == 1
            else lambda g, d=desired: env.compute_terminated(g, d[: g.shape[0]], None),
            least=("first", "last")[trial % 2],
            exact_rows=True,
        )
        plan = draw_plan(rng, 40, low, high)
        tree, nodes = both_searches(env, root, root[1:3].astype("f"), plan, rules, trial)
        assert_same_search(tree, nodes)
        reasons.add(tree.reason)
    assert {"goal", "unvisited", "least-phi"} <= reasons, reasons


class CountingUMaze(UMaze):
    """U-maze counting the model calls the explorer makes."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = {"simulate": 0, "simulate_tree": 0}

    def simulate(self, *args: Any) -> Any:
        self.calls["simulate"] += 1
        return super().simulate(*args)

    def simulate_tree(self, *args: Any) -> Any:
        self.calls["simulate_tree"] += 1
        return super().simulate_tree(*args)


def run_explorer(batch: str, stop: str, steps: int = 300) -> tuple[list[Any], Any, Any]:
    """epsilon_t-greedy on U-maze for ``steps`` steps (the actions, its stream, the env)."""
    env = CountingUMaze()
    fns = GoalFunctions(env.compute_reward, env.compute_terminated)
    low, high = env.action_space.low, env.action_space.high
    ctx = BuildContext(
        **{**CTX, "action_low": low, "action_high": high, "goal_fns": fns}, goal_dim=2, model=env
    )
    config = ETGreedyConfig(budget=40, decay=0.995, stop=stop, batch=batch)
    explorer = EpsilonTGreedy(config, ctx)
    obs, _ = env.reset(seed=3)
    explorer.begin_episode(obs)
    actions = []
    for _ in range(steps):
        choice = explorer.act(obs, lambda o: np.array([0.5, 0.1], np.float32))
        nxt, reward, terminated, truncated, _ = env.step(choice.action)
        actions.append(choice.action)
        explorer.observe(Transition(obs, choice.action, reward, nxt, terminated, truncated), True)
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset()
            explorer.begin_episode(obs)
    return actions, explorer, env


def test_auto_is_the_default_and_runs_the_explorer_as_nodes_does() -> None:
    assert ETGreedyConfig().batch == "auto"
    auto, auto_explorer, auto_env = run_explorer("auto", "goal")
    nodes, nodes_explorer, nodes_env = run_explorer("nodes", "goal")
    assert auto_env.calls["simulate"] == 0 and auto_env.calls["simulate_tree"] > 20
    assert nodes_env.calls["simulate_tree"] == 0
    assert np.array_equal(np.array(auto), np.array(nodes))
    assert auto_explorer.rng.bit_generator.state == nodes_explorer.rng.bit_generator.state
    assert auto_explorer.searches == nodes_explorer.searches
    # and so where a search stops at the first unvisited child (the thesis's rule)
    auto, auto_explorer, auto_env = run_explorer("auto", "unvisited")
    nodes, nodes_explorer, _ = run_explorer("nodes", "unvisited")
    assert auto_env.calls["simulate"] == 0 and auto_env.calls["simulate_tree"] > 20
    assert np.array_equal(np.array(auto), np.array(nodes))
    assert auto_explorer.rng.bit_generator.state == nodes_explorer.rng.bit_generator.state
    assert auto_explorer.searches == nodes_explorer.searches
    assert auto_explorer.searches["unvisited"] > 5
