"""Options that follow the authors' code where it differs from the thesis text (issue 12).

- epsilon_t-greedy's stopping rule ``explorer.stop``: "unvisited" (thesis Algorithm 1), "goal"
  (the authors' code: no stop at phi = 0, a stop at the first node that reaches the desired
  goal) or "both", on every tree model, and the ``search_*`` counts of how searches end;
- D_beta's ``buffer.beta_retention = "random"`` (the authors' shuffled deque: a full buffer
  evicts at random, so it keeps mostly recent data).

Expected values are worked out by hand here, or by a plain loop written in the test.
"""

from __future__ import annotations

import copy
import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_explorers import GridWorld, counts_phi, grid_density, loop, make_ctx, zero_policy
from typer.testing import CliRunner

from conftest import make_episode
from etgl_cli.cli import app
from etgl_cli.errors import UserError
from etgl_cli.protocols import Transition
from etgl_cli.returns import GoalFunctions
from etgl_cli.storage import EpisodeStorage
from etgl_plugins.buffers.gdrb import GDRBConfig, GDRBuffer
from etgl_plugins.buffers.retention import (
    FIFORetention,
    RandomRetention,
    ReservoirRetention,
    make_retention,
)
from etgl_plugins.envs.wallmaze.env import WallMaze
from etgl_plugins.explorers.buffer_model import BufferModel
from etgl_plugins.explorers.buffer_trees import search_buffer
from etgl_plugins.explorers.env_trees import search_model
from etgl_plugins.explorers.et_greedy import EpsilonTGreedy, ETGreedyConfig
from etgl_plugins.explorers.realtime_trees import RealtimeMoves, RealtimeTree
from etgl_plugins.explorers.tree_search import SearchRules, draw_plan, least_node, path_to

SEARCH_KEYS = ["search_goal", "search_unvisited", "search_least_phi", "search_random"]

# --------------------------------------------------------------------------- fixtures


class GoalGrid(GridWorld):
    """GridWorld whose episode terminates at the goal cell (4, 4), with the goal functions."""

    goal = np.array([4.0, 4.0])

    def compute_terminated(self, achieved: Any, desired: Any, info: Any) -> np.ndarray:
        diff = np.asarray(achieved, np.float64) - np.asarray(desired, np.float64)
        return np.sqrt((diff * diff).sum(axis=-1)) < 0.5

    def compute_reward(self, achieved: Any, desired: Any, info: Any) -> np.ndarray:
        return np.where(self.compute_terminated(achieved, desired, info), 0.0, -1.0)

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, _, _, truncated, info = super().step(action)
        terminated = bool(self.compute_terminated(obs["achieved_goal"], self.goal, None))
        return obs, 0.0 if terminated else -1.0, terminated, truncated and not terminated, info


def goal_ctx(env: Any, seed: int = 0) -> Any:
    ctx = make_ctx(env, seed=seed)
    ctx.goal_fns = GoalFunctions(env.compute_reward, env.compute_terminated)
    return ctx


def at_cell(cell: tuple[int, int]) -> Any:
    """Goal test of a search whose desired goal is the grid cell ``cell``."""
    return lambda goals: np.all(np.asarray(goals) == np.asarray(cell, float), axis=-1)


# --------------------------------------------------------------------------- perfect model

# Root (2, 2), desired goal (4, 2). Node 1: root + up -> (2, 3), never visited; node 2: root +
# right -> (3, 2); node 3: node 2 + right -> (4, 2), the goal. Visited: (2,2) 5, (3,2) 3, (4,2) 4.
HAND_PARENTS = np.array([0, 0, 2])
HAND_ACTIONS = np.array([[0, 1], [1, 0], [1, 0.2]], np.float32)
HAND_COUNTS = {(2, 2): 5, (3, 2): 3, (4, 2): 4}


def hand_search(counts: dict, batch: str, **rules: Any) -> Any:
    """``search_model`` from (2, 2) on the hand plan (HAND_PARENTS, HAND_ACTIONS)."""
    return search_model(
        GridWorld(),
        [2, 2],
        [2, 2],
        HAND_PARENTS,
        HAND_ACTIONS,
        SearchRules(counts_phi(counts), **rules),
        np.random.default_rng(0),
        batch=batch,
    )


@pytest.mark.parametrize("batch", ["nodes", "levels"])
@pytest.mark.parametrize(
    ("stop", "target", "reason", "actions"),
    [
        ("unvisited", 1, "unvisited", [[0, 1]]),  # thesis: stops at node 1 (phi = 0)
        ("goal", 3, "goal", [[1, 0], [1, 0.2]]),  # code: grows on to the goal node
        ("both", 1, "unvisited", [[0, 1]]),  # whichever comes first: node 1
    ],
)
def test_goal_stop_by_hand(batch, stop, target, reason, actions):
    res = hand_search(
        HAND_COUNTS,
        batch,
        stop_unvisited=stop != "goal",
        reaches_goal=None if stop == "unvisited" else at_cell((4, 2)),
    )
    assert (res.target, res.reason) == (target, reason)
    np.testing.assert_allclose(res.actions, np.array(actions, np.float32))


@pytest.mark.parametrize("batch", ["nodes", "levels"])
def test_goal_before_an_unvisited_node_wins_under_both(batch):
    # node 1: root + right -> (3, 2); node 2: node 1 + right -> (4, 2) the goal, unvisited
    # too (counts as the goal); node 3 would be unvisited as well
    parents, actions = np.array([0, 1, 0]), np.array([[1, 0], [1, 0], [0, 1]], np.float32)
    counts = {(2, 2): 5, (3, 2): 3}
    for stop_unvisited in (True, False):
        rules = SearchRules(
            counts_phi(counts), stop_unvisited=stop_unvisited, reaches_goal=at_cell((4, 2))
        )
        res = search_model(
            GridWorld(), [2, 2], [2, 2], parents, actions, rules, np.random.default_rng(0),
            batch=batch,
        )  # fmt: skip
        assert (res.target, res.reason) == (2, "goal")
        assert res.actions.tolist() == [[1, 0], [1, 0]]


@pytest.mark.parametrize("batch", ["nodes", "levels"])
def test_goal_rule_without_a_goal_grows_n_nodes_and_takes_the_first_least_phi(batch):
    # No node reaches (0, 0): all 3 nodes are grown although node 1 is unvisited (phi = 0):
    # the least phi is 0, first reached at node 1 (node 3 at (4, 2) is unvisited too here).
    counts = {(2, 2): 5, (3, 2): 3}
    res = hand_search(counts, batch, stop_unvisited=False, reaches_goal=at_cell((0, 0)))
    assert (res.target, res.reason) == (1, "least-phi")
    assert not np.isnan(res.phi).any() and len(res.phi) == 4  # every node computed
    assert res.goals[1:].tolist() == [[2, 3], [3, 2], [4, 2]]


def naive_search(world, root, phi, reaches, parents, actions, stop, least="first"):
    """Algorithm 1 with the stop and least rules, one node at a time (deterministic model)."""
    nodes, best, best_phi = [np.asarray(root, float)], 0, phi([root])[0]
    for n, (p, a) in enumerate(zip(parents, actions, strict=True), start=1):
        child = world.simulate(nodes[p][None], a[None], None)[0][0]
        nodes.append(child)
        if stop != "unvisited" and reaches(child[None])[0]:
            return n, "goal"
        value = phi([child])[0]
        if stop != "goal" and value == 0:
            return n, "unvisited"
        if value < best_phi or (least == "last" and value <= best_phi):  # the code's <=
            best, best_phi = n, value
    return (best, "least-phi") if best else (None, "random")


@pytest.mark.parametrize("least", ["first", "last"])
@pytest.mark.parametrize("stop", ["unvisited", "goal", "both"])
def test_stop_rules_equal_a_plain_loop_on_random_plans(stop, least):
    world = GridWorld()
    plan_rng = np.random.default_rng(7)
    low, high = np.full(2, -1, "f"), np.full(2, 1, "f")
    reasons = set()
    for trial in range(150):
        counts = {(x, y): int(plan_rng.integers(0, 3)) for x in range(5) for y in range(5)}
        root = [int(v) for v in plan_rng.integers(0, 5, 2)]
        counts[tuple(root)] = 2
        goal = tuple(int(v) for v in plan_rng.integers(0, 5, 2))
        parents, actions = draw_plan(plan_rng, 12, low, high)
        phi, reaches = counts_phi(counts), at_cell(goal)
        expected = naive_search(world, root, phi, reaches, parents, actions, stop, least)
        for batch in ("nodes", "levels"):
            rules = SearchRules(
                phi,
                stop_unvisited=stop != "goal",
                reaches_goal=None if stop == "unvisited" else reaches,
                least=least,
            )
            res = search_model(
                world, root, root, parents, actions, rules, np.random.default_rng(trial),
                batch=batch,
            )  # fmt: skip
            assert res.reason == expected[1], (trial, batch)
            if expected[0] is not None:
                assert res.target == expected[0], (trial, batch)
        reasons.add(expected[1])
    assert "least-phi" in reasons and (stop == "goal") == ("unvisited" not in reasons)
    # The root's cell holds 2, the most any cell holds: under "last" some child always ties
    # with the root, so a random node is never needed; under "first" it often is.
    assert ("random" in reasons) == (least == "first")
    assert (stop != "unvisited") == ("goal" in reasons)


@pytest.mark.parametrize("batch", ["nodes", "levels"])
def test_goal_rule_on_raw_counts_chooses_as_counts_from_0_01(batch):
    # The authors' visit grid starts at 0.01: adding a constant changes neither the argmin nor
    # the strict comparison with the root, so raw counts (zeros included) choose the same.
    world = GridWorld()
    plan_rng = np.random.default_rng(3)
    low, high = np.full(2, -1, "f"), np.full(2, 1, "f")
    for trial in range(60):
        counts = {(x, y): int(plan_rng.integers(0, 3)) for x in range(5) for y in range(5)}
        parents, actions = draw_plan(plan_rng, 10, low, high)
        raw = counts_phi(counts)

        def shifted(goals, raw=raw):
            return raw(goals) + 0.01

        out = []
        for phi in (raw, shifted):
            rules = SearchRules(phi, stop_unvisited=False, reaches_goal=at_cell((4, 4)))
            res = search_model(
                world, [2, 2], [2, 2], parents, actions, rules, np.random.default_rng(trial),
                batch=batch,
            )  # fmt: skip
            out.append((res.target, res.reason, res.actions.tolist()))
        assert out[0] == out[1]


# Root (2, 2) visited 5 times; node 1 (2, 3) and node 3 (4, 2) are both least visited (1).
LEAST_COUNTS = {(2, 2): 5, (2, 3): 1, (3, 2): 2, (4, 2): 1}


@pytest.mark.parametrize("batch", ["nodes", "levels"])
@pytest.mark.parametrize(
    ("least", "counts", "target", "reason"),
    [
        ("first", LEAST_COUNTS, 1, "least-phi"),  # thesis: the first of the two
        ("last", LEAST_COUNTS, 3, "least-phi"),  # code: the last of the two
        ("first", {(2, 2): 3, (2, 3): 3, (3, 2): 4, (4, 2): 3}, None, "random"),
        ("last", {(2, 2): 3, (2, 3): 3, (3, 2): 4, (4, 2): 3}, 3, "least-phi"),  # ties the root
        ("last", {(2, 2): 2, (2, 3): 3, (3, 2): 4, (4, 2): 3}, None, "random"),  # all above it
    ],
)
def test_least_rule_by_hand(batch, least, counts, target, reason):
    for stop_unvisited in (True, False):  # no child is unvisited: the stop plays no part
        res = hand_search(counts, batch, stop_unvisited=stop_unvisited, least=least)
        assert res.reason == reason
        if target is not None:
            assert res.target == target
    if target == 3:  # root -> (3, 2) -> (4, 2)
        np.testing.assert_allclose(res.actions, HAND_ACTIONS[1:])


def test_least_node_by_hand():
    phi = np.array([2.0, 3.0, 1.0, 2.0, 1.0])
    assert (least_node(phi, "first"), least_node(phi, "last")) == (2, 4)
    tied = np.array([2.0, 2.0, 5.0, 2.0])
    assert (least_node(tied, "first"), least_node(tied, "last")) == (0, 3)
    above = np.array([1.0, 2.0, 5.0])
    assert (least_node(above, "first"), least_node(above, "last")) == (0, 0)


# --------------------------------------------------------------------------- B_M


def test_buffer_model_least_rule_returns_the_last_tie_with_the_root():
    # Root (0, 0); node 1 is (1, 0) (the root's only move), node 2 is (1, 0) or (2, 0). Every
    # cell holds 2: the thesis rule finds no child below the root and takes a random node;
    # the code's <= takes node 2, the last tie.
    bm = chain_model()
    low, high = np.full(2, -1, "f"), np.full(2, 1, "f")
    root = np.array([0.0, 0.0])
    phi = counts_phi({(x, 0): 2 for x in range(4)})
    for seed in range(10):
        rules = SearchRules(phi, budget=2)
        first = search_buffer(bm, root, root, rules, low, high, np.random.default_rng(seed))
        rules = SearchRules(phi, budget=2, least="last")
        last = search_buffer(bm, root, root, rules, low, high, np.random.default_rng(seed))
        assert first.reason == "random" and first.target in (1, 2)
        assert (last.reason, last.target) == ("least-phi", 2)
        assert last.actions.tolist() == [[1.0, 0.0]] * len(path_to(last.parents, 2))


def test_realtime_least_rule_takes_the_last_tie_with_the_root():
    # Every cell holds 3, the root's too: the thesis rule walks to a random node, the code's
    # to the last child grown.
    counts = counts_phi({(x, y): 3 for x in range(5) for y in range(5)})
    for least, reason in (("first", "random"), ("last", "least-phi")):
        for seed in range(5):
            moves = iter(np.array([[1, 0], [0, 1], [1, 0]], np.float32))
            world = GridWorld(start=(1, 1))
            obs, _ = world.reset()
            tree = RealtimeTree(
                world.get_state(),
                obs["achieved_goal"],
                3.0,
                SearchRules(counts, budget=3, least=least),
                RealtimeMoves(world.action_towards, lambda moves=moves: next(moves), 0.1, 8),
                np.random.default_rng(seed),
            )
            decided = ""
            for _ in range(100):
                step = tree.next_action(obs, world.get_state())
                if step is None:
                    break
                obs, *_ = world.step(step[0])
                phi = float(counts(np.asarray(obs["achieved_goal"])[None])[0])
                decided = tree.on_step(obs, world.get_state(), step[0], phi) or decided
            assert decided == reason == tree.reason
            if least == "last":
                assert tree.s_min == 3


def chain_model() -> BufferModel:
    """Groups at (0, 0), (1, 0), (2, 0), each holding one move of +1 in x; none at (3, 0)."""
    bm = BufferModel(2, 2, 2, delta=0.1, max_group_size=8, max_groups=100, key_is_goal=True)
    rng = np.random.default_rng(0)
    for x in range(3):
        nxt = np.array([x + 1.0, 0.0], "f")
        bm.add(np.array([float(x), 0.0]), np.array([1.0, 0.0], "f"), nxt, nxt, rng)
    return bm


def test_buffer_model_goal_stop_beats_the_unvisited_stop_and_the_frontier():
    bm = chain_model()
    low, high = np.full(2, -1, "f"), np.full(2, 1, "f")
    root = np.array([0.0, 0.0])
    # every cell visited but (1, 0): the thesis rule stops at once (node 1 is (1, 0))
    phi = counts_phi({(0, 0): 4, (2, 0): 2, (3, 0): 3})
    for seed in range(10):
        rules = SearchRules(phi, budget=20)
        res = search_buffer(bm, root, root, rules, low, high, np.random.default_rng(seed))
        assert (res.target, res.reason) == (1, "unvisited")
    # The goal (3, 0): its node has no group, so expanding it would be a frontier, but the
    # search ends at the goal node first: the path is three +1 moves.
    goals = 0
    for seed in range(40):
        for stop_unvisited in (False, True):
            rules = SearchRules(
                phi if not stop_unvisited else counts_phi({(0, 0): 4, (1, 0): 1, (2, 0): 2}),
                budget=20,
                stop_unvisited=stop_unvisited,
                reaches_goal=at_cell((3, 0)),
            )
            res = search_buffer(bm, root, root, rules, low, high, np.random.default_rng(seed))
            reached = bool((res.goals[1:] == [3.0, 0.0]).all(axis=1).any())
            assert (res.reason == "goal") == reached, seed
            if reached:
                goals += 1
                assert res.actions.tolist() == [[1.0, 0.0]] * 3
                assert res.goals[res.target].tolist() == [3.0, 0.0]
    assert goals >= 70  # 20 nodes almost always reach depth 3


# --------------------------------------------------------------------------- the explorer


def test_stop_option_needs_the_goal_functions():
    maze = WallMaze()
    with pytest.raises(UserError, match=r"explorer\.stop=unvisited"):
        EpsilonTGreedy(ETGreedyConfig(stop="goal"), make_ctx(maze))  # goal_fns=None
    EpsilonTGreedy(ETGreedyConfig(stop="goal"), goal_ctx(maze))
    assert ETGreedyConfig().stop == "unvisited"  # the thesis text stays the default
    description = ETGreedyConfig.model_fields["stop"].description
    assert "thesis" in description and "authors' code" in description


def test_env_model_goal_options_reach_the_goal_and_are_counted():
    # Near Wall-maze's goal (8.85, 9.16), nothing visited: the thesis rule stops at the first
    # child (unvisited); the code's rule grows 20 nodes and stops where one reaches the goal,
    # else a random non-root node (every phi 0, as every count 0.01 in the code).
    maze = WallMaze(start=(8.3, 8.7))
    counts = {}
    for stop in ("unvisited", "goal", "both"):
        ex = EpsilonTGreedy(ETGreedyConfig(stop=stop), goal_ctx(maze, seed=3))
        obs, _ = maze.reset(seed=0)
        for episode in range(40):
            maze.reset(seed=episode)
            ex.start_option(obs)
            res = ex.last_search
            if res.reason == "goal":  # the perfect model's option replays to the goal
                terminated = False
                for action in res.actions:
                    terminated = maze.step(action)[2]
                assert terminated
        stats = ex.stats()
        assert sum(stats[k] for k in [*SEARCH_KEYS, "search_frontier"]) == 40
        counts[stop] = {k: stats[k] for k in SEARCH_KEYS}
    assert counts["unvisited"]["search_unvisited"] == 40
    assert counts["goal"]["search_goal"] >= 3 and counts["goal"]["search_unvisited"] == 0
    assert counts["goal"]["search_goal"] + counts["goal"]["search_random"] == 40
    assert counts["both"]["search_goal"] + counts["both"]["search_unvisited"] == 40


def test_realtime_goal_stop_ends_the_tree_on_a_stored_terminal_expansion():
    # Start next to the goal (4, 4); every cell visited but (3, 3) and the goal. The thesis
    # rule ends a tree at (3, 3) or (4, 4) (unvisited); the code's rule only at (4, 4).
    for stop in ("unvisited", "goal", "both"):
        ends, terminal = [], []
        for seed in range(12):
            world = GoalGrid(start=(3, 4))
            ex = EpsilonTGreedy(
                ETGreedyConfig(
                    model="realtime", stop=stop, budget=6, decay=1.0, density=grid_density()
                ),
                goal_ctx(world, seed=seed),
            )
            cells = [(x, y) for x in range(5) for y in range(5) if (x, y) not in {(3, 3), (4, 4)}]
            ex.density.increment(np.asarray(cells, float))
            obs, _ = world.reset()
            ex.begin_episode(obs)
            seed_ends = []
            for _ in range(300):  # the trial loop's calls, to the episode's end
                choice = ex.act(obs, zero_policy)
                nxt, reward, terminated, truncated, _ = world.step(choice.action)
                tree = ex.trees.tree
                kind = tree.last_kind
                ex.observe(
                    Transition(obs, choice.action, reward, nxt, terminated, truncated),
                    choice.stored or terminated,
                )
                if tree.phase == "done":  # ended by this step (goal or unvisited)
                    seed_ends.append(tree.reason)
                if terminated:
                    terminal.append((kind, choice.stored))
                    if kind == "expansion":  # the child is the goal: the tree ends there
                        assert tree.phase == "done" and tree.reason == (
                            "unvisited" if stop == "unvisited" else "goal"
                        )
                    break
                obs = nxt
            else:
                pytest.fail(f"seed {seed}: the goal next door was never reached")
            assert sum(ex.searches.values()) <= ex.options
            for reason in ("goal", "unvisited"):  # counted once each, when decided
                assert ex.searches[reason] == seed_ends.count(reason)
            ends += seed_ends
        assert ("goal" in ends) == (stop != "unvisited")
        assert ("unvisited" in ends) == (stop != "goal")
        # expansions (stored) end most of these episodes; the loop stores any terminal step
        assert ("expansion", True) in terminal
        assert all(stored or kind == "traversal" for kind, stored in terminal)


def _goal_explorers() -> dict[str, Any]:
    def maze(cfg: ETGreedyConfig):
        def build(env=None):
            env = env or WallMaze(max_steps=10_000, start=(7.7, 8.7))
            return EpsilonTGreedy(cfg, goal_ctx(env, seed=1)), env

        return build

    def grid(env=None):
        world = env or GoalGrid(start=(2, 2), max_steps=10_000)
        cfg = ETGreedyConfig(model="realtime", budget=8, stop="goal", density=grid_density())
        return EpsilonTGreedy(cfg, goal_ctx(world, seed=1)), world

    return {
        "env-goal": maze(ETGreedyConfig(stop="goal", decay=0.99)),
        "buffer-both": maze(ETGreedyConfig(model="buffer", stop="both")),
        "realtime-goal": grid,
    }


@pytest.mark.parametrize("name", list(_goal_explorers()))
def test_state_dict_round_trip_keeps_the_counts_and_the_next_actions(name):
    factory = _goal_explorers()[name]
    ex, env = factory()
    obs = None
    for _, _, nxt in loop(ex, env, 150, zero_policy):
        obs = nxt
    assert sum(ex.stats()[k] for k in SEARCH_KEYS) > 0
    snapshot = copy.deepcopy(ex.state_dict())
    stats_at_snapshot = ex.stats()
    env_state = env.get_state()
    steps = getattr(env, "_steps", getattr(env, "steps", 0))
    rng_state = copy.deepcopy(getattr(env, "np_random", None) and env.np_random.bit_generator.state)

    def follow(explorer: Any, obs: Any) -> list[Any]:
        out = []
        for _ in range(60):
            choice = explorer.act(obs, zero_policy)
            nxt, reward, term, trunc, _ = env.step(choice.action)
            explorer.observe(
                Transition(obs, choice.action, reward, nxt, term, trunc), choice.stored
            )
            out.append((choice.action.tolist(), choice.stored))
            if term or trunc:
                break
            obs = nxt
        return [*out, explorer.stats()]

    first = follow(ex, obs)
    fresh, _ = factory(env)
    fresh.load_state_dict(copy.deepcopy(snapshot))
    assert fresh.stats() == stats_at_snapshot
    env.set_state(env_state)
    if hasattr(env, "_steps"):
        env._steps = steps
        env.np_random.bit_generator.state = rng_state
    else:
        env.steps = steps
    assert follow(fresh, obs) == first


def test_counts_resume_from_an_older_checkpoint_at_zero():
    ex = EpsilonTGreedy(ETGreedyConfig(), make_ctx(WallMaze()))
    state = ex.state_dict()
    del state["searches"], state["tree_desired"]
    ex.searches["least-phi"] = 5
    ex.load_state_dict(state)
    assert all(ex.stats()[k] == 0.0 for k in SEARCH_KEYS)


# --------------------------------------------------------------------------- random retention


def fill(retention_cls: Any, seed: int, episodes: int, length: int, capacity: int) -> Any:
    storage = EpisodeStorage(capacity, 2, 2, 2, length)
    retention = retention_cls(storage, np.random.default_rng(seed))
    for tag in range(episodes):
        retention.add(make_episode([float(tag)] * length))
    return storage


def stored_tags(storage: EpisodeStorage) -> np.ndarray:
    """The arrival index of every stored episode (each episode's reward is its tag)."""
    eps = storage.live_episodes()
    return np.array([storage.reward[storage.episode_slots(int(ep))[0]] for ep in eps])


def test_random_retention_keeps_mostly_recent_data_unlike_the_reservoir():
    # 1000 episodes of 10 steps into 1000 places (E = 100 episodes). Random eviction: each
    # insertion evicts one of the 100 stored, so an episode inserted j insertions ago survives
    # with probability 0.99^j; stored ages follow 0.99^j / 100: mean 0.99 / 0.01 = 99, and
    # P(age >= 200) = 0.99^200 = 0.134. A reservoir keeps a uniform 100 of all 1000: mean age
    # 499.5, P(age >= 200) = 0.8.
    ages = {"random": [], "reservoir": []}
    for seed in range(20):
        for name, cls in (("random", RandomRetention), ("reservoir", ReservoirRetention)):
            if name == "reservoir" and seed >= 5:
                continue  # five runs already tell a mean age of ~500 (sd ~13) from ~100
            storage = fill(cls, seed, episodes=1000, length=10, capacity=1000)
            assert len(storage) == 1000 and storage.num_episodes == 100
            ages[name].append(999 - stored_tags(storage))
    rand, res = np.concatenate(ages["random"]), np.concatenate(ages["reservoir"])
    assert abs(rand.mean() - 99) < 8  # per-run means vary by ~7: 20 runs, ~1.5
    assert abs((rand >= 200).mean() - 0.99**200) < 0.04
    assert (rand == 0).sum() == 20  # the newest episode always enters
    assert abs(res.mean() - 499.5) < 60 and abs((res >= 200).mean() - 0.8) < 0.06


def mixed_lengths(evict_by_length: bool, seed: int) -> tuple[float, float, float]:
    """Alternating 24- and 8-step episodes into 1000 places: (share of stored transitions in
    24-step episodes, mean age of stored 24-step episodes, of 8-step ones), ages in episodes."""
    storage = EpisodeStorage(1000, 2, 2, 2, 24)
    rng = np.random.default_rng(seed)
    retention = RandomRetention(storage, rng)
    for tag in range(1000):
        episode = make_episode([float(tag)] * (24 if tag % 2 == 0 else 8))
        if not evict_by_length:
            retention.add(episode)
            continue
        while not storage.fits(len(episode)):  # a random transition's episode
            eps = storage.live_episodes()
            weight = storage.episode_length[eps] / storage.episode_length[eps].sum()
            storage.evict(int(rng.choice(eps, p=weight)))
        storage.insert(episode)
    eps = storage.live_episodes()
    lengths = storage.episode_length[eps]
    ages = 999 - stored_tags(storage)
    share = lengths[lengths == 24].sum() / lengths.sum()
    return float(share), float(ages[lengths == 24].mean()), float(ages[lengths == 8].mean())


def test_random_retention_does_not_favour_short_episodes():
    # Uniform draws over episodes evict every transition at the same rate, so the stored
    # transitions keep the inserted mix: 24 / (24 + 8) = 0.75 in long episodes, and long and
    # short episodes are as old (mean about 1000 / 16 - 1 = 61.5 episodes). Drawing by length
    # (a random transition's episode) evicts long ones 3x as fast: 3 short per long stored,
    # a share of 24 / (24 + 3 * 8) = 0.5, and short episodes older.
    uniform = np.array([mixed_lengths(False, seed) for seed in range(20)]).mean(axis=0)
    assert abs(uniform[0] - 0.75) < 0.03
    assert abs(uniform[1] / uniform[2] - 1) < 0.15 and abs(uniform[1] - 61.5) < 8
    weighted = np.array([mixed_lengths(True, seed) for seed in range(5)]).mean(axis=0)
    assert abs(weighted[0] - 0.5) < 0.06 and weighted[2] > 2 * weighted[1]


def test_retentions_by_name_and_gdrb_uses_them(ctx):
    storage = EpisodeStorage(100, 2, 2, 2, 10)
    rng = np.random.default_rng(0)
    assert isinstance(make_retention("fifo", storage, rng), FIFORetention)
    assert isinstance(make_retention("reservoir", storage, rng), ReservoirRetention)
    assert isinstance(make_retention("random", storage, rng), RandomRetention)
    # D_beta of 50 transitions, 10-step episodes: random keeps the newest and 4 others
    config = GDRBConfig(beta_capacity=50, beta_retention="random", e_capacity=30)
    buffer = GDRBuffer(config, ctx)
    assert isinstance(buffer.retention, RandomRetention) and buffer.retention.rng is buffer.rng
    for tag in range(30):
        buffer.add_episode(make_episode([float(tag)] * 10, success=tag % 3 == 0))
    tags = stored_tags(buffer.beta).tolist()
    assert len(buffer.beta) == 50 and tags[-1] == 29.0 and len(tags) == 5
    assert stored_tags(buffer.e).tolist() == [21.0, 24.0, 27.0]  # D_e: FIFO of successes
    # the draws come from the buffer's own seeded stream: the same seed, the same contents
    again = GDRBuffer(config, ctx)
    for tag in range(30):
        again.add_episode(make_episode([float(tag)] * 10, success=tag % 3 == 0))
    assert stored_tags(again.beta).tolist() == tags
    described = GDRBConfig.model_fields["beta_retention"].description
    assert "thesis" in described and "authors' code" in described and "random" in described
    assert "1e6" in GDRBConfig.model_fields["beta_capacity"].description


# --------------------------------------------------------------------------- CLI

runner = CliRunner()
SHORT = [
    "--env",
    "wallmaze",
    "--frames",
    "600",
    "--set",
    "schedule.warmup=300",
    "--eval-every",
    "600",
    "--set",
    "schedule.eval_episodes=1",
    "--set",
    "schedule.updates_per_episode=2",
    "--quiet",
]


def _train(
    tmp_path: Path, *args: str, preset: str = "etgl-model"
) -> tuple[dict[str, str], list[dict[str, str]]]:
    out = tmp_path / "run"
    result = runner.invoke(app, ["train", "--preset", preset, *SHORT, *args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    with (out / "metrics.csv").open() as fh:
        metrics = list(csv.DictReader(fh))
    with (out / "episodes.csv").open() as fh:
        episodes = list(csv.DictReader(fh))
    return metrics[-1], episodes


@pytest.mark.parametrize("stop", ["unvisited", "goal", "both"])
def test_each_stop_rule_trains_from_the_cli_and_reports_how_searches_end(tmp_path, stop):
    row, episodes = _train(tmp_path, "--set", f"explorer.stop={stop}")
    counts = {k: float(row[k]) for k in [*SEARCH_KEYS, "search_frontier"]}
    assert sum(counts.values()) == float(row["options"]) > 0  # every search ends one way
    assert (counts["search_unvisited"] > 0) == (stop != "goal")
    assert counts["search_frontier"] == 0  # the perfect model has no frontier
    assert all(k in episodes[-1] for k in SEARCH_KEYS)
    counts_by_episode = [float(e["search_least_phi"]) + float(e["search_random"]) for e in episodes]
    assert counts_by_episode == sorted(counts_by_episode)  # cumulative over training


@pytest.mark.parametrize("stop", ["goal", "both"])
def test_buffer_model_stop_rules_train_from_the_cli(tmp_path, stop):
    row, _ = _train(tmp_path, "--set", f"explorer.stop={stop}", preset="etgl-buffer")
    counts = [float(row[k]) for k in [*SEARCH_KEYS, "search_frontier"]]
    assert sum(counts) == float(row["options"]) > 0 and float(row["search_frontier"]) > 0


def test_realtime_goal_stop_from_the_cli_stores_the_terminal_step(tmp_path):
    # Started 0.7 from Wall-maze's goal, real-time trees reach it within a few episodes
    # (4 of 22 in 600 frames when this was written). Rewards are -1 a step and +10 at the
    # goal, so a successful episode whose terminal step was stored returns 10 - (length - 1).
    row, episodes = _train(
        tmp_path,
        "--set",
        "explorer.model=realtime",
        "--set",
        "explorer.stop=goal",
        "--set",
        "env.start=[8.3, 8.7]",
    )
    assert float(row["search_goal"]) > 0 and float(row["search_unvisited"]) == 0
    wins = [e for e in episodes if e["success"] == "1"]
    assert wins
    for e in wins:
        assert math.isclose(float(e["return"]), 10 - (int(e["length"]) - 1))


@pytest.mark.parametrize("preset", ["etgl-model", "etgl-buffer"])
def test_the_code_least_rule_trains_from_the_cli(tmp_path, preset):
    row, _ = _train(tmp_path, "--set", "explorer.least=last", preset=preset)
    assert float(row["search_least_phi"]) > 0
    result = runner.invoke(app, ["train", "--set", "explorer.least=middle", "--print-config"])
    assert result.exit_code == 2 and "explorer.least" in result.output


def test_random_beta_retention_trains_from_the_cli(tmp_path):
    # D_beta of 300 transitions fills in 3 episodes: random eviction runs from then on
    row, episodes = _train(
        tmp_path, "--set", "buffer.beta_retention=random", "--set", "buffer.beta_capacity=300"
    )
    assert int(row["frames"]) >= 600 and len(episodes) >= 6


def test_table_5_2_and_code_capacities_are_reachable_by_set():
    for value, expected in (
        ("500000", 500_000),
        ("1000000", 1_000_000),
        ("1_000_000", 1_000_000),
        ("1e6", 1_000_000),  # an exponent without a decimal point is a whole number
    ):
        result = runner.invoke(
            app,
            ["train", "--set", f"buffer.beta_capacity={value}", "--print-config"],
        )
        assert result.exit_code == 0, result.output
        assert f"beta_capacity = {expected}" in result.output
    # A decimal point makes a float, which a count refuses, saying how to write it.
    result = runner.invoke(app, ["train", "--set", "buffer.beta_capacity=1.5e6", "--print-config"])
    assert result.exit_code == 2 and "without a decimal point" in result.output
    result = runner.invoke(
        app, ["train", "--set", "buffer.beta_retention=newest", "--print-config"]
    )
    assert result.exit_code == 2 and "buffer.beta_retention" in result.output
    assert "'random'" in result.output
