"""Explorers: epsilon_t-greedy (three models), epsilon_z-greedy and the count bonus.

Expected values are worked out by hand in the tests (or by a naive loop written here), on a
tiny deterministic grid world and on Wall-maze.
"""

from __future__ import annotations

import copy
import csv
from collections import Counter
from typing import Any

import numpy as np
import pytest
import tomllib
from typer.testing import CliRunner

from etgl_cli import registry
from etgl_cli.build import BuildContext
from etgl_cli.cli import app
from etgl_cli.errors import UserError
from etgl_cli.protocols import Transition, env_capabilities
from etgl_plugins.envs.wallmaze.env import WallMaze
from etgl_plugins.explorers.buffer_model import BufferModel
from etgl_plugins.explorers.buffer_trees import search_buffer
from etgl_plugins.explorers.count_bonus import CountBonus, CountBonusConfig
from etgl_plugins.explorers.env_trees import search_model
from etgl_plugins.explorers.et_greedy import EpsilonTGreedy, ETGreedyConfig
from etgl_plugins.explorers.ez_greedy import EpsilonZGreedy, EZGreedyConfig
from etgl_plugins.explorers.gaussian import GaussianConfig, GaussianNoise
from etgl_plugins.explorers.tree_search import SearchRules, draw_plan, plan_draws

# --------------------------------------------------------------------------- fixtures


class GridWorld:
    """A 5 x 5 grid of integer cells; an action moves one cell along its larger component.

    Deterministic, with optional walls between neighbouring cells; a move into a wall or
    off the grid stays put. Model access, reversible, and ``action_towards``.
    """

    reversible = True
    size = 5

    def __init__(self, start=(0, 0), walls=(), max_steps=10_000):
        self.start = np.array(start, np.float64)
        self.walls = {frozenset(w) for w in walls}
        self.max_steps = max_steps
        self.pos = self.start.copy()
        self.steps = 0

    def move(self, x, y, dx, dy):
        if dx == 0 and dy == 0:
            return x, y
        sx, sy = (np.sign(dx), 0.0) if abs(dx) >= abs(dy) else (0.0, np.sign(dy))
        nx, ny = x + sx, y + sy
        if not (0 <= nx < self.size and 0 <= ny < self.size):
            return x, y
        if frozenset({(x, y), (nx, ny)}) in self.walls:
            return x, y
        return nx, ny

    def simulate(self, states, actions, rng):
        out = np.array(
            [
                self.move(*s, *a)
                for s, a in zip(np.asarray(states).tolist(), actions.tolist(), strict=True)
            ],
            np.float64,
        ).reshape(-1, 2)
        return out, out.copy()

    def get_state(self):
        return self.pos.copy()

    def set_state(self, state):
        self.pos = np.array(state, np.float64)

    def obs(self):
        p = self.pos.astype(np.float32)
        return {"observation": p, "achieved_goal": p.copy(), "desired_goal": np.array([4, 4], "f")}

    def reset(self, **_):
        self.pos, self.steps = self.start.copy(), 0
        return self.obs(), {}

    def step(self, action):
        self.pos = np.array(self.move(*self.pos.tolist(), *np.asarray(action).tolist()))
        self.steps += 1
        return self.obs(), -1.0, False, self.steps >= self.max_steps, {}

    def action_towards(self, state, target):
        return np.clip(np.asarray(target, np.float32) - state, -1, 1).astype(np.float32)


class NoModelMaze(WallMaze):
    """Wall-maze with its model access hidden."""

    simulate = None  # type: ignore[assignment]


class IrreversibleMaze(WallMaze):
    reversible = False  # type: ignore[misc]


class NoWalkMaze(WallMaze):
    """Wall-maze that cannot walk back to a state (no ``action_towards``)."""

    action_towards = None  # type: ignore[assignment]


class ZeroNoise:
    """A generator stand-in for the model's noise: every ``random`` draw is 0 (no push-back)."""

    def __init__(self, seed=0):
        self.rng = np.random.default_rng(seed)

    def random(self, size=None):
        return 0.0 if size is None else np.zeros(size)

    def integers(self, *args, **kwargs):
        return self.rng.integers(*args, **kwargs)


def make_ctx(env, seed=0, caps=None, low=None, high=None):
    if caps is None:
        caps = env_capabilities(env) if isinstance(env, WallMaze) else {"model", "reversible"}
    caps = frozenset(caps)
    if low is None:
        low = env.action_space.low if isinstance(env, WallMaze) else np.full(2, -1, "f")
        high = env.action_space.high if isinstance(env, WallMaze) else np.full(2, 1, "f")
    return BuildContext(
        env_name=type(env).__name__,
        seed=seed,
        gamma=0.99,
        obs_dim=2,
        goal_dim=2,
        act_dim=2,
        action_low=np.asarray(low, np.float32),
        action_high=np.asarray(high, np.float32),
        horizon=100,
        total_frames=100_000,
        capabilities=caps,
        goal_fns=None,
        model=env if "model" in caps else None,
    )


def grid_density(cell=1.0):
    return {"name": "grid", "cell": cell}


def zero_policy(obs):
    return np.zeros(2, np.float32)


def loop(explorer, env, steps, policy=zero_policy):
    """The trial loop's calls, yielding (obs, choice, next_obs) for ``steps`` env steps."""
    obs, _ = env.reset(seed=0)
    explorer.begin_episode(obs)
    for _ in range(steps):
        choice = explorer.act(obs, policy)
        nxt, reward, terminated, truncated, _ = env.step(choice.action)
        yield obs, choice, nxt
        explorer.observe(
            Transition(obs, choice.action, reward, nxt, terminated, truncated), choice.stored
        )
        if terminated or truncated:
            obs, _ = env.reset()
            explorer.begin_episode(obs)
        else:
            obs = nxt


def mark_visited(density, cells, amount=1.0):
    density.increment(np.asarray(cells, np.float64), amount)


# --------------------------------------------------------------------------- Algorithm 1


def naive_algorithm_1(model, root, phi, parents, actions):
    """Algorithm 1 written plainly: one node per iteration, in order (deterministic model)."""
    nodes, par = [np.asarray(root, float)], [-1]
    best, best_phi = 0, phi(nodes[0])
    for n, (p, a) in enumerate(zip(parents, actions, strict=True)):
        child = model.simulate(nodes[p][None], a[None], None)[0][0]
        nodes.append(child)
        par.append(int(p))
        if phi(child) == 0:
            best = n + 1
            break
        if phi(child) < best_phi:
            best, best_phi = n + 1, phi(child)
    else:
        if best == 0:
            return None  # the random non-root rule applies
    path, node = [], best
    while node > 0:
        path.append(actions[node - 1])
        node = par[node]
    return np.array(path[::-1]), best


def counts_phi(counts):
    return lambda goals: np.array([counts.get(tuple(int(v) for v in g), 0) for g in goals], float)


@pytest.mark.parametrize("batch", ["nodes", "levels"])
def test_least_phi_by_hand(batch):
    # Root (2, 2). Node 1: root + right -> (3, 2); node 2: root + left -> (1, 2);
    # node 3: node 1 + right -> (4, 2). phi: root 10, (3,2) 5, (1,2) 7, (4,2) 3: least is node 3.
    world = GridWorld()
    counts = {(2, 2): 10, (3, 2): 5, (1, 2): 7, (4, 2): 3}
    parents = np.array([0, 0, 1])
    actions = np.array([[1, 0], [-1, 0], [1, 0.5]], np.float32)
    res = search_model(
        world,
        [2, 2],
        [2, 2],
        parents,
        actions,
        SearchRules(counts_phi(counts)),
        np.random.default_rng(0),
        batch=batch,
    )
    assert (res.target, res.reason) == (3, "least-phi")
    assert res.actions.tolist() == [[1, 0], [1, 0.5]]
    # A tie: (3, 2) and (1, 2) both 5 -> the first in iteration order (node 1).
    counts = {(2, 2): 10, (3, 2): 5, (1, 2): 5, (4, 2): 6}
    res = search_model(
        world,
        [2, 2],
        [2, 2],
        parents,
        actions,
        SearchRules(counts_phi(counts)),
        np.random.default_rng(0),
        batch=batch,
    )
    assert (res.target, res.reason) == (1, "least-phi")


@pytest.mark.parametrize("batch", ["nodes", "levels"])
def test_random_non_root_when_the_root_is_least(batch):
    world = GridWorld()
    counts = {(x, y): 5 for x in range(5) for y in range(5)}
    counts[(2, 2)] = 1  # the root is the least visited
    parents = np.array([0, 0, 1, 2])
    actions = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]], np.float32)
    seen = Counter()
    for seed in range(400):
        res = search_model(
            world,
            [2, 2],
            [2, 2],
            parents,
            actions,
            SearchRules(counts_phi(counts)),
            np.random.default_rng(seed),
            batch=batch,
        )
        assert res.reason == "random" and res.target != 0
        seen[res.target] += 1
        # the option is the path to that node
        end = np.array([2.0, 2.0])
        for a in res.actions:
            end = world.simulate(end[None], a[None], None)[0][0]
        assert end.tolist() == res.goals[res.target].tolist()
    assert set(seen) == {1, 2, 3, 4}
    assert all(60 < c < 140 for c in seen.values())  # uniform: 100 each


@pytest.mark.parametrize("batch", ["nodes", "levels"])
def test_first_unvisited_child_in_iteration_order(batch):
    # Node 1 (depth 1) is visited; node 2 is a grandchild ((4,2), unvisited) and node 3 a
    # child of the root ((1,2), unvisited). The first unvisited in iteration order is node 2,
    # although a level-by-level batch meets node 3 (depth 1) first.
    world = GridWorld()
    counts = {(2, 2): 3, (3, 2): 2}
    parents = np.array([0, 1, 0])
    actions = np.array([[1, 0], [1, 0], [-1, 0]], np.float32)
    res = search_model(
        world,
        [2, 2],
        [2, 2],
        parents,
        actions,
        SearchRules(counts_phi(counts)),
        np.random.default_rng(0),
        batch=batch,
    )
    assert (res.target, res.reason) == (2, "unvisited")
    assert res.actions.tolist() == [[1, 0], [1, 0]]


def test_batched_levels_equal_the_naive_algorithm_on_random_plans():
    walls = [((1, 1), (1, 2)), ((2, 2), (3, 2)), ((0, 3), (1, 3)), ((3, 0), (3, 1))]
    world = GridWorld(walls=walls)
    rng = np.random.default_rng(7)
    low, high = np.full(2, -1, np.float32), np.full(2, 1, np.float32)
    for trial in range(150):
        counts = {(x, y): int(rng.integers(0, 4)) for x in range(5) for y in range(5)}
        phi = counts_phi(counts)
        root = [int(rng.integers(5)), int(rng.integers(5))]
        counts[tuple(root)] = max(counts[tuple(root)], 1)
        parents, actions = draw_plan(rng, int(rng.integers(1, 30)), low, high)
        one = counts_phi(counts)
        expected = naive_algorithm_1(
            world, root, lambda g, f=one: f(np.array([g]))[0], parents, actions
        )
        for batch in ("nodes", "levels"):
            res = search_model(
                world, root, root, parents, actions, SearchRules(phi), rng, batch=batch
            )
            if expected is None:
                assert res.reason == "random", trial
            else:
                assert res.target == expected[1], (trial, batch)
                assert np.array_equal(res.actions, expected[0]), (trial, batch)


def test_perfect_model_finds_the_one_unvisited_cell_on_the_grid():
    world = GridWorld(start=(0, 0), walls=[((0, 0), (1, 0)), ((2, 1), (2, 2))])
    ex = EpsilonTGreedy(
        ETGreedyConfig(budget=400, decay=1.0, density=grid_density()), make_ctx(world)
    )
    mark_visited(ex.density, [(x, y) for x in range(5) for y in range(5) if (x, y) != (3, 1)])
    obs, _ = world.reset()
    ex.begin_episode(obs)
    first = ex.act(obs, zero_policy)
    res = ex.last_search
    assert res.reason == "unvisited" and first.exploratory and first.stored
    assert res.goals[res.target].tolist() == [3.0, 1.0]
    assert np.all(res.phi[1 : res.target] > 0)  # no earlier node was unvisited
    assert len(res.actions) >= 4  # (0,0) -> up, then 3 right (the wall blocks a first right)
    end = world.get_state()
    for a in res.actions:  # the option, simulated, ends in the unvisited cell
        end = world.simulate(end[None], a[None], None)[0][0]
    assert end.tolist() == [3.0, 1.0]
    assert np.array_equal(first.action, res.actions[0])


def test_perfect_model_finds_the_one_unvisited_wallmaze_cell():
    maze = WallMaze()
    maze.reset(seed=0)
    density = ETGreedyConfig().density  # 0.5 cells
    ex = EpsilonTGreedy(ETGreedyConfig(budget=300, density=density), make_ctx(maze))
    # Every 0.5-cell of the maze box visited, except the four inside maze cell (1, 0):
    # x in [0.5, 1.5), y in [-0.5, 0.5) -> grid cells kx in {1, 2}, ky in {-1, 0}.
    centres = [
        ((kx + 0.5) * 0.5, (ky + 0.5) * 0.5)
        for kx in range(-1, 19)
        for ky in range(-1, 19)
        if not (kx in (1, 2) and ky in (-1, 0))
    ]
    mark_visited(ex.density, centres)
    noise = ZeroNoise()
    parents, actions = draw_plan(np.random.default_rng(1), 300, ex.low, ex.high)
    res = search_model(
        maze,
        maze.get_state(),
        maze.get_state(),
        parents,
        actions,
        SearchRules(ex.density.value, ex.density.value_one),
        noise,
        batch="nodes",
    )
    assert res.reason == "unvisited"
    assert WallMaze.cell_of(res.goals[res.target]) == (1, 0)
    assert all(WallMaze.cell_of(g) != (1, 0) for g in res.goals[: res.target])
    end = maze.get_state()
    for a in res.actions:
        end = maze.simulate(end[None], a[None], noise)[0][0]
    assert WallMaze.cell_of(end) == (1, 0)


def test_perfect_model_search_never_touches_the_running_episode():
    maze = WallMaze()
    maze.reset(seed=3)
    for _ in range(5):
        maze.step(np.array([0.3, 0.6], np.float32))
    before = (maze.get_state(), maze._steps, copy.deepcopy(maze.np_random.bit_generator.state))
    ex = EpsilonTGreedy(ETGreedyConfig(budget=20), make_ctx(maze))
    obs = maze._obs()
    for batch in ("nodes", "levels"):
        ex.trees.batch = batch
        for _ in range(30):
            ex.trees.queue.clear()
            ex.epsilon = 1.0
            ex.act(obs, zero_policy)
    assert np.array_equal(maze.get_state(), before[0]) and maze._steps == before[1]
    assert maze.np_random.bit_generator.state == before[2]


def test_tree_simulation_never_counts_in_phi():
    maze = WallMaze()
    ex = EpsilonTGreedy(ETGreedyConfig(budget=20), make_ctx(maze))
    stored = 0
    for _, choice, _ in loop(ex, maze, 120):
        stored += choice.stored
    assert ex.density.table.sum() == stored == 120  # one visit per real stored step


# --------------------------------------------------------------------------- schedule


def test_epsilon_decays_once_per_decision_not_per_step():
    world = GridWorld(start=(0, 0))
    cfg = ETGreedyConfig(budget=400, decay=0.5, floor=0.0, density=grid_density())
    ex = EpsilonTGreedy(cfg, make_ctx(world))
    # Only (2, 2) is unvisited: the option found is >= 4 steps long.
    mark_visited(ex.density, [(x, y) for x in range(5) for y in range(5) if (x, y) != (2, 2)])
    steps = loop(ex, world, 40)
    next(steps)
    length = len(ex.last_search.actions)
    assert ex.last_search.reason == "unvisited"
    assert length >= 4 and ex.epsilon == 0.5 and ex.options == 1
    for _ in range(length - 1):  # the rest of the option: no decision, no decay
        _, choice, _ = next(steps)
        assert choice.exploratory and ex.epsilon == 0.5
    _, choice, _ = next(steps)  # the next decision
    assert ex.epsilon == 0.25 and ex.decisions == 2


def test_greedy_steps_decay_every_step_down_to_the_floor():
    world = GridWorld()
    ex = EpsilonZGreedy(EZGreedyConfig(epsilon=1e-9, decay=0.5, floor=1e-10), make_ctx(world))
    choices = [c for _, c, _ in loop(ex, world, 5, policy=lambda o: np.full(2, 0.3, "f"))]
    assert all(
        not c.exploratory and np.array_equal(c.action, np.full(2, 0.3, "f")) for c in choices
    )
    assert ex.epsilon == 1e-10  # 1e-9 / 2^5 < floor
    assert ex.decisions == 5 and ex.options == 0


def test_ez_greedy_repeats_one_action_uniformly_1_to_n_times():
    world = GridWorld()
    ex = EpsilonZGreedy(EZGreedyConfig(budget=10, decay=1.0), make_ctx(world, seed=5))
    lengths, actions = [], []
    for _ in range(3000):
        ex.queue.clear()
        choice = ex.act(world.obs(), zero_policy)
        option = [choice.action, *ex.queue]
        assert choice.exploratory
        assert all(np.array_equal(a, option[0]) for a in option)
        lengths.append(len(option))
        actions.append(option[0])
    counts = np.bincount(lengths, minlength=11)[1:]
    assert counts.sum() == 3000 and min(lengths) >= 1 and max(lengths) <= 10
    chi2 = ((counts - 300.0) ** 2 / 300.0).sum()
    assert chi2 < 30.0  # 9 degrees of freedom: p(chi2 > 27.9) = 0.001
    acts = np.array(actions)
    assert np.all(np.abs(acts) <= 1.0) and acts.std(axis=0).min() > 0.5  # U[-1, 1]: 0.577


def test_ez_greedy_zeta_durations():
    ex = EpsilonZGreedy(
        EZGreedyConfig(budget=3, distribution="zeta", mu=2.0), make_ctx(GridWorld())
    )
    z = np.array([1.0, 1 / 4, 1 / 9])
    assert np.allclose(ex.probabilities, z / z.sum())
    draws = Counter(ex.duration() for _ in range(4000))
    assert set(draws) == {1, 2, 3}
    assert abs(draws[1] / 4000 - 1 / (1 + 1 / 4 + 1 / 9)) < 0.03


def test_episode_start_drops_the_rest_of_an_option():
    ex = EpsilonZGreedy(EZGreedyConfig(budget=10, decay=1.0), make_ctx(GridWorld(), seed=2))
    while True:
        ex.act(GridWorld().obs(), zero_policy)
        if ex.queue:
            break
    ex.begin_episode(GridWorld().obs())
    assert not ex.queue


# --------------------------------------------------------------------------- B_M


def test_buffer_model_grouping_by_hand():
    bm = BufferModel(2, 2, 2, delta=0.1, max_group_size=80, max_groups=100, key_is_goal=True)
    rng = np.random.default_rng(0)
    a = np.zeros(2, np.float32)

    def add(x, y, nx=0.0, ny=0.0):
        return bm.add(np.array([x, y]), a, np.array([nx, ny], "f"), np.array([nx, ny], "f"), rng)

    assert add(0.0, 0.0) == 0  # first transition: new group 0, s_g = (0, 0)
    assert add(0.05, 0.0) == 0  # d = 0.05 < 0.1
    assert add(0.12, 0.0) == 1  # d(s, s_g0) = 0.12: new group, though near the last state
    assert add(0.07, 0.0) == 1  # d0 = 0.07, d1 = 0.05: the nearest group
    assert add(0.1, 0.0) == 1  # d0 = 0.1 is not < delta; d1 = 0.02
    assert add(0.0, -0.0999) == 0  # across a hash-cell border (cells of side delta)
    assert add(0.0, 0.2) == 2
    assert [bm.size(g) for g in range(bm.groups)] == [3, 3, 1]
    assert bm.find(np.array([0.04, 0.0]), rng) == 0  # 0.04 from g0, 0.08 from g1
    assert bm.find(np.array([5.0, 5.0]), rng) == -1  # a frontier


def test_buffer_model_ties_are_broken_at_random():
    bm = BufferModel(2, 2, 2, delta=0.1, max_group_size=8, max_groups=100, key_is_goal=True)
    rng = np.random.default_rng(0)
    z = np.zeros(2, "f")
    bm.add(np.array([0.0, 0.0]), z, z, z, rng)
    bm.add(np.array([0.16, 0.0]), z, z, z, rng)
    picks = Counter(bm.find(np.array([0.08, 0.0]), rng) for _ in range(200))
    assert set(picks) == {0, 1} and min(picks.values()) > 60


def test_buffer_model_reservoir_caps_a_group():
    bm = BufferModel(2, 1, 2, delta=0.5, max_group_size=4, max_groups=10, key_is_goal=True)
    rng = np.random.default_rng(0)
    kept = Counter()
    for _ in range(300):
        bm = BufferModel(2, 1, 2, delta=0.5, max_group_size=4, max_groups=10, key_is_goal=True)
        for i in range(20):
            bm.add(np.zeros(2), np.array([i], "f"), np.zeros(2, "f"), np.zeros(2, "f"), rng)
        assert bm.groups == 1 and bm.size(0) == 4 and bm.seen[0] == 20
        kept.update(bm.action[0, :, 0].astype(int).tolist())
    # each of the 20 transitions kept with probability 4/20: 60 of 300 trials
    assert set(kept) == set(range(20)) and all(30 < c < 95 for c in kept.values())


def test_buffer_search_children_come_from_the_nodes_group():
    bm = BufferModel(2, 2, 2, delta=0.1, max_group_size=8, max_groups=100, key_is_goal=True)
    rng = np.random.default_rng(0)
    act = np.array([0.5, 0.0], "f")
    bm.add(np.array([0.0, 0.0]), act, np.array([0.5, 0.0], "f"), np.array([0.5, 0.0], "f"), rng)
    counts = {(0, 0): 3, (1, 0): 1}  # cells of side 0.5: the child (0.5, 0) is cell (1, 0)

    def phi(goals):
        return np.array([counts.get(tuple(np.floor(g / 0.5).astype(int)), 0) for g in goals], float)

    low, high = np.full(2, -1, "f"), np.full(2, 1, "f")
    root = np.array([0.02, 0.01])
    res = search_buffer(bm, root, root, SearchRules(phi, budget=1), low, high, rng)
    # T(s_x, a) ~ T(s', a): the child is s'' = (0.5, 0), reached with a; phi 1 < 3.
    assert (res.target, res.reason) == (1, "least-phi")
    assert res.actions.tolist() == [[0.5, 0.0]] and res.goals[1].tolist() == [0.5, 0.0]
    # With budget 5, the child (0.5, 0) has no group: expanding it is a frontier, where the
    # option ends with one random action after the path to it.
    for seed in range(20):
        rules = SearchRules(phi, budget=5)
        res = search_buffer(bm, root, root, rules, low, high, np.random.default_rng(seed))
        if res.reason == "frontier":
            assert len(res.actions) == 2 and res.actions[0].tolist() == [0.5, 0.0]
            assert np.all(np.abs(res.actions[1]) <= 1)
            break
    else:
        pytest.fail("no frontier met in 20 searches")
    # A root with no group at all: the option is one random action.
    far = np.array([3.0, 3.0])
    res = search_buffer(bm, far, far, SearchRules(phi, budget=5), low, high, rng)
    assert res.reason == "frontier" and res.actions.shape == (1, 2)


def test_buffer_search_can_count_the_key_where_the_goal_stays_put():
    """B_M grouped on a hand (key) while the achieved goal, an object, stays at (9, 9): phi
    read on the goal sees every node alike, phi read on the key sees the hand move."""
    bm = BufferModel(2, 2, 2, delta=0.1, max_group_size=8, max_groups=100, key_is_goal=False)
    rng = np.random.default_rng(0)
    act = np.array([0.5, 0.0], "f")
    still = np.array([9.0, 9.0], "f")
    bm.add(np.array([0.0, 0.0]), act, np.array([0.5, 0.0], "f"), still, rng)
    counts = {(0, 0): 3, (1, 0): 1, (18, 18): 5}  # cells of side 0.5

    def phi(points):
        return np.array(
            [counts.get(tuple(np.floor(p / 0.5).astype(int)), 0) for p in points], float
        )

    low, high = np.full(2, -1, "f"), np.full(2, 1, "f")
    root_key, root_goal = np.array([0.02, 0.01]), np.array([9.0, 9.0])
    rules = SearchRules(phi, budget=1)
    on_keys = search_buffer(bm, root_key, root_goal, rules, low, high, rng, phi_on_keys=True)
    # the root's hand is in cell (0, 0), phi 3; its child's at (0.5, 0), cell (1, 0), phi 1
    assert on_keys.phi.tolist() == [3.0, 1.0]
    assert (on_keys.target, on_keys.reason) == (1, "least-phi")
    assert on_keys.goals.tolist() == [[9.0, 9.0], [9.0, 9.0]]  # the goal test still sees goals
    on_goals = search_buffer(bm, root_key, root_goal, rules, low, high, rng)
    assert on_goals.phi.tolist() == [5.0, 5.0]  # no node below the root's phi
    assert on_goals.reason == "random"


def test_grouping_on_a_point_needs_the_env_to_declare_it():
    with pytest.raises(UserError, match=r"group_on=point.*does not declare"):
        EpsilonTGreedy(ETGreedyConfig(model="buffer", group_on="point"), make_ctx(WallMaze()))


def test_buffer_explorer_builds_bm_from_what_it_observes():
    maze = WallMaze()
    ex = EpsilonTGreedy(ETGreedyConfig(model="buffer", delta=0.1), make_ctx(maze))
    transitions = 0
    for _, choice, _ in loop(ex, maze, 300):
        transitions += choice.stored
        assert choice.stored
    bm = ex.trees.bm
    assert int(bm.seen[: bm.groups].sum()) == transitions == 300  # every one offered
    assert bm.transitions() == sum(min(int(n), 80) for n in bm.seen[: bm.groups])
    assert ex.options > 0 and ex.last_search is not None
    # every group's first state is at least delta from every other one
    first = bm.first[: bm.groups]
    d = np.linalg.norm(first[:, None] - first[None], axis=-1) + np.eye(len(first)) * 9
    assert d.min() >= 0.1


# --------------------------------------------------------------------------- real-time


def test_realtime_traversal_is_not_stored_and_the_tree_stays_consistent():
    world = GridWorld(start=(2, 2), walls=[((2, 2), (3, 2)), ((1, 1), (1, 2))])
    cfg = ETGreedyConfig(model="realtime", budget=12, decay=1.0, density=grid_density())
    ex = EpsilonTGreedy(cfg, make_ctx(world, seed=4))
    kinds = Counter()
    trees = 0
    for obs, choice, _ in loop(ex, world, 600):
        tree = ex.trees.tree
        assert tree is not None  # epsilon = 1: always in a tree
        kind = tree.last_kind
        kinds[kind, choice.stored] += 1
        assert choice.exploratory
        if kind == "traversal":
            assert not choice.stored
        else:
            assert choice.stored  # expansions and the final option are stored
        if kind == "expansion":
            # the agent really stands on the node it expands
            assert obs["observation"].tolist() == tree.states[tree.current].tolist()
            trees += tree.iterations == 0
    assert set(kinds) == {("traversal", False), ("expansion", True), ("option", True)}
    # node states are the real states observed, and every edge is a real move
    tree = ex.trees.tree
    for node in range(1, len(tree.states)):
        parent = tree.states[tree.parents[node]]
        moved = world.simulate(parent[None], tree.edge_actions[node][None], None)[0][0]
        assert moved.tolist() == tree.states[node].tolist()
    assert ex.options >= trees > 1


def test_realtime_tree_stops_on_an_unvisited_child_and_walks_to_s_min():
    world = GridWorld(start=(0, 0))
    cfg = ETGreedyConfig(model="realtime", budget=3, decay=1.0, density=grid_density())
    ex = EpsilonTGreedy(cfg, make_ctx(world, seed=0))
    obs, _ = world.reset()
    ex.begin_episode(obs)
    # nothing visited: the first expansion lands on an unvisited cell (or stays at (0,0),
    # also unvisited), so the tree ends at once with no option
    choice = ex.act(obs, zero_policy)
    nxt = world.step(choice.action)[0]
    ex.observe(Transition(obs, choice.action, -1.0, nxt, False, False), True)
    assert ex.trees.tree.phase == "done" and ex.trees.tree.reason == "unvisited"
    # all cells visited, (0, 0) least: the budget runs out, s_min is the root -> a random
    # non-root node, and the option walks there (stored)
    world.reset()
    mark_visited(ex.density, [(x, y) for x in range(5) for y in range(5)] * 3)
    mark_visited(ex.density, [(0, 0)], -2.0)
    obs, _ = world.reset()
    ex.begin_episode(obs)
    choice = ex.act(obs, zero_policy)
    tree = ex.trees.tree
    for _ in range(200):
        nxt = world.step(choice.action)[0]
        ex.observe(Transition(obs, choice.action, -1.0, nxt, False, False), choice.stored)
        obs = nxt
        choice = ex.act(obs, zero_policy)
        if ex.trees.tree is not tree:  # the tree is done: this act was a new decision
            break
    assert tree.phase == "done" and tree.iterations == 3
    assert tree.reason in ("random", "least-phi")
    assert tree.current == (tree.s_min if tree.reason == "least-phi" else tree.current)
    assert obs["observation"].tolist() == tree.states[tree.current].tolist()


def test_realtime_on_wallmaze_with_a_walk_method():
    maze = WallMaze(max_steps=100)
    ex = EpsilonTGreedy(ETGreedyConfig(model="realtime", budget=10), make_ctx(maze))
    traversal = stored = near = expansions = 0
    for obs, choice, _ in loop(ex, maze, 500):
        traversal += not choice.stored
        stored += choice.stored
        tree = ex.trees.tree
        if tree is not None and tree.expanding:
            # the expansion starts where its node is (within the tolerance), unless a walk
            # was given up on a wall
            expansions += 1
            near += np.linalg.norm(obs["achieved_goal"] - tree.goals[tree.current]) <= 0.05
    assert traversal > 0 and stored > 0 and expansions > 20
    assert near >= 0.9 * expansions
    assert ex.density.table.sum() == stored  # traversal steps never count in phi


def test_realtime_on_umaze_walks_with_simulator_states():
    from etgl_plugins.envs.umaze import UMaze

    env = UMaze()
    ctx = make_ctx(env, low=env.action_space.low, high=env.action_space.high, caps=None)
    ctx.obs_dim = env.observation_space["observation"].shape[0]
    ctx.capabilities = env_capabilities(env)
    ex = EpsilonTGreedy(ETGreedyConfig(model="realtime", budget=40, delta=0.2), ctx)
    near = expansions = traversal = 0
    for obs, choice, _ in loop(ex, env, 1400):
        tree = ex.trees.tree
        traversal += not choice.stored
        if tree is not None and tree.expanding:
            expansions += 1
            near += np.linalg.norm(obs["achieved_goal"] - tree.goals[tree.current]) <= 0.1
            # nodes hold MuJoCo's integration states (what action_towards takes)
            assert tree.states[tree.current].shape == env.get_state().shape
    assert traversal > 0 and expansions > 100 and near >= 0.8 * expansions


# --------------------------------------------------------------------------- capabilities


def test_capability_errors_name_the_alternative():
    hidden = NoModelMaze()
    assert "model" not in env_capabilities(hidden)
    with pytest.raises(UserError, match="model=buffer"):
        EpsilonTGreedy(ETGreedyConfig(model="env"), make_ctx(hidden))
    EpsilonTGreedy(ETGreedyConfig(model="buffer"), make_ctx(hidden))  # works without a model
    with pytest.raises(
        UserError, match=r"is not one\. Use --set explorer\.model=env .*explorer\.model=buffer"
    ):
        EpsilonTGreedy(ETGreedyConfig(model="realtime"), make_ctx(IrreversibleMaze()))
    assert "reversible" not in env_capabilities(NoWalkMaze())
    with pytest.raises(UserError, match="action_towards"):
        EpsilonTGreedy(ETGreedyConfig(model="realtime"), make_ctx(NoWalkMaze()))
    EpsilonTGreedy(ETGreedyConfig(model="realtime"), make_ctx(WallMaze()))
    with pytest.raises(ValueError, match="budget"):
        ETGreedyConfig(budget=0)
    with pytest.raises(UserError, match="Unknown density estimator"):
        ETGreedyConfig(density={"name": "gird"})


# --------------------------------------------------------------------------- count bonus


def test_count_bonus_formula_and_cap_by_hand():
    maze = WallMaze()
    ctx = make_ctx(maze)
    bonus = CountBonus(CountBonusConfig(beta=25.0, increment=0.001, cap=0.1), ctx)
    raw = CountBonus(CountBonusConfig(beta=25.0, increment=0.001, cap="none"), make_ctx(maze))
    for b in (bonus, raw):
        mark_visited(b.density, [(1.2, 1.2)] * 3, 0.001)  # three visits of cell (2, 2)
    goals = np.array([[[1.1, 1.3], [5.0, 5.0]]], np.float32)  # [B=1, K=2, g]
    # visited: N = 0.01 + 3 * 0.001 = 0.013; unvisited: N = 0.01
    assert raw.reward_bonus(goals) == pytest.approx(np.array([[25 / 0.013**0.5, 250.0]]))
    assert bonus.reward_bonus(goals) == pytest.approx(np.array([[0.1, 0.1]]))  # capped
    small = CountBonus(CountBonusConfig(beta=1.0, increment=1.0, cap=0.1), make_ctx(maze))
    mark_visited(small.density, [(1.2, 1.2)] * 399)
    out = small.reward_bonus(goals)
    assert out.dtype == np.float32 and out.shape == (1, 2)
    assert out[0, 0] == pytest.approx(1 / 399.01**0.5) and out[0, 1] == pytest.approx(0.1)


def test_count_bonus_counts_stored_steps_and_acts_like_gaussian():
    maze = WallMaze()
    bonus = CountBonus(CountBonusConfig(sigma=0.2), make_ctx(maze, seed=9))
    plain = GaussianNoise(GaussianConfig(sigma=0.2), make_ctx(maze, seed=9))
    obs = maze.reset(seed=0)[0]
    for _ in range(20):
        assert np.array_equal(
            bonus.act(obs, zero_policy).action, plain.act(obs, zero_policy).action
        )
    t = Transition(obs, np.zeros(2, "f"), -1.0, obs, False, False)
    bonus.observe(t, stored=False)
    assert bonus.density.visited() == 0
    bonus.observe(t, stored=True)
    assert bonus.density.value(obs["achieved_goal"][None])[0] == pytest.approx(0.001)


def test_count_bonus_is_wired_into_the_return_estimators():
    from etgl_cli.build import build_components
    from etgl_cli.config import resolve

    config = resolve(set_data={"explorer": {"name": "count-bonus"}}, flag_data={"preset": "ddpg"})
    comps = build_components(config)
    assert comps.ctx.reward_bonus == comps.explorer.reward_bonus
    assert comps.returns.bonus == comps.explorer.reward_bonus


# --------------------------------------------------------------------------- state


def _explorers():
    """name -> factory(env=None) -> (explorer, env); pass env to share one environment."""

    def grid_rt(env=None):
        world = env or GridWorld(start=(2, 2))
        cfg = ETGreedyConfig(model="realtime", budget=8, decay=0.99, density=grid_density())
        return EpsilonTGreedy(cfg, make_ctx(world, seed=1)), world

    def maze(cls, cfg):
        def build(env=None):
            env = env or WallMaze(max_steps=10_000)
            return cls(cfg, make_ctx(env, seed=1)), env

        return build

    return {
        "et-greedy-env": maze(EpsilonTGreedy, ETGreedyConfig(decay=0.99)),
        "et-greedy-levels": maze(EpsilonTGreedy, ETGreedyConfig(batch="levels")),
        "et-greedy-buffer": maze(EpsilonTGreedy, ETGreedyConfig(model="buffer")),
        "et-greedy-realtime": grid_rt,
        "ez-greedy": maze(EpsilonZGreedy, EZGreedyConfig(decay=0.99)),
        "count-bonus": maze(CountBonus, CountBonusConfig()),
    }


def _env_state(env):
    if isinstance(env, WallMaze):
        return env.get_state(), env._steps, copy.deepcopy(env.np_random.bit_generator.state)
    return env.get_state(), env.steps, None


def _restore(env, state):
    env.set_state(state[0])
    if isinstance(env, WallMaze):
        env._steps = state[1]
        env.np_random.bit_generator.state = state[2]
    else:
        env.steps = state[1]


def _policy(obs):
    return np.tanh(obs["observation"] - 3.0).astype(np.float32)


def _run(explorer, env, n, policy=zero_policy):
    """n steps of the loop (observing each); returns the current observation."""
    obs = None
    for _, _, nxt in loop(explorer, env, n, policy):
        obs = nxt
    return obs


@pytest.mark.parametrize("name", list(_explorers()))
def test_state_dict_round_trip_reproduces_the_next_actions(name):
    factory = _explorers()[name]
    ex, env = factory()
    start = _run(ex, env, 137, _policy)
    snapshot = copy.deepcopy(ex.state_dict())
    env_snap = _env_state(env)
    keys = set(ex.stats())

    def follow(explorer, obs):
        out = []
        for _ in range(60):
            choice = explorer.act(obs, _policy)
            nxt, reward, term, trunc, _ = env.step(choice.action)
            explorer.observe(
                Transition(obs, choice.action, reward, nxt, term, trunc), choice.stored
            )
            out.append((choice.action.tolist(), choice.stored, choice.exploratory))
            obs = nxt
        return out

    first = follow(ex, start)
    fresh, _ = factory(env)
    fresh.load_state_dict(copy.deepcopy(snapshot))
    _restore(env, env_snap)
    assert follow(fresh, start) == first
    assert set(fresh.stats()) == keys == set(ex.stats())


def test_stats_keys_are_fixed_from_construction():
    for factory in _explorers().values():
        ex, env = factory()
        keys = list(ex.stats())
        for _ in loop(ex, env, 50):
            pass
        assert list(ex.stats()) == keys
    assert set(EpsilonTGreedy(ETGreedyConfig(), make_ctx(WallMaze())).stats()) == {
        "epsilon",
        "options",
        "search_goal",
        "search_unvisited",
        "search_least_phi",
        "search_random",
        "search_frontier",
    }


# --------------------------------------------------------------------------- CLI

runner = CliRunner()
SHORT = [
    "--preset",  # explicit: the default preset may change
    "ddpg",
    "--env",
    "wallmaze",
    "--frames",
    "400",
    "--set",
    "schedule.warmup=200",
    "--eval-every",
    "400",
    "--set",
    "schedule.eval_episodes=1",
    "--set",
    "schedule.updates_per_episode=2",
    "--set",
    "buffer.capacity=5000",
    "--quiet",
]


def _train(tmp_path, *args: str) -> dict[str, Any]:
    out = tmp_path / "run"
    result = runner.invoke(app, ["train", *SHORT, *args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    with (out / "metrics.csv").open() as fh:
        return list(csv.DictReader(fh))[-1]


@pytest.mark.parametrize("name", registry.names("explorers"))
def test_every_explorer_trains_on_wallmaze_from_the_cli(tmp_path, name):
    row = _train(tmp_path, "--explore", name)
    assert int(row["frames"]) == 400


@pytest.mark.parametrize("model", ["buffer", "realtime"])
def test_et_greedy_models_train_from_the_cli(tmp_path, model):
    # --set explorer.name (not --explore): see the report on --explore dropping --set options
    row = _train(tmp_path, "--set", "explorer.name=et-greedy", "--set", f"explorer.model={model}")
    assert int(row["frames"]) >= 400 and float(row["options"]) > 0  # whole episodes
    assert (int(row["tree_steps"]) > 0) == (model == "realtime")


PRESETS = ["etgl-model", "etgl-buffer", "etgl-realtime", "ddpg-count", "ddpg-ez"]


@pytest.mark.parametrize("preset", PRESETS)
def test_presets_resolve(preset):
    result = runner.invoke(app, ["train", "--preset", preset, "--print-config"])
    assert result.exit_code == 0, result.output
    data = tomllib.loads(result.stdout)
    explorer = data["explorer"]
    expected = {
        "etgl-model": ("et-greedy", {"model": "env", "budget": 20, "delta": 0.1}),
        "etgl-buffer": ("et-greedy", {"model": "buffer", "budget": 20}),
        "etgl-realtime": ("et-greedy", {"model": "realtime"}),
        "ddpg-count": ("count-bonus", {"beta": 25.0, "increment": 0.001, "cap": 0.1}),
        "ddpg-ez": ("ez-greedy", {"budget": 10, "distribution": "uniform"}),
    }[preset]
    assert explorer["name"] == expected[0]
    assert expected[1].items() <= explorer.items()
    if "density" in explorer:
        assert explorer["density"] == {
            "name": "grid",
            "cell": 0.5,
            "origin": 0.0,
            "max_cells": 1 << 22,
        }


@pytest.mark.parametrize("preset", PRESETS)
def test_presets_build_on_wallmaze(preset):
    from etgl_cli.build import build_components
    from etgl_cli.config import resolve

    comps = build_components(resolve(flag_data={"preset": preset, "env": {"name": "wallmaze"}}))
    searches = {f"search_{r}" for r in ("goal", "unvisited", "least_phi", "random", "frontier")}
    assert set(comps.explorer.stats()) <= {"epsilon", "options", *searches}


def test_bad_explorer_settings_exit_2():
    for args, needle in (
        (["--set", "explorer.name=et-greedy", "--set", "explorer.budget=0"], "explorer.budget"),
        (
            ["--set", "explorer.name=et-greedy", "--set", "explorer.density.name=nope"],
            "Unknown density estimator 'nope'",
        ),
        (
            ["--set", "explorer.name=ez-greedy", "--set", "explorer.distribution=pareto"],
            "explorer.distribution",
        ),
    ):
        result = runner.invoke(app, ["train", *args, "--print-config"])
        assert result.exit_code == 2 and needle in result.output, result.output


class PointedMaze(WallMaze):
    """Wall-maze whose model declares another point for phi: the state moved by (100, 100)."""

    density_point_dim = 2

    def density_points(self, states):
        return np.asarray(states, dtype=np.float64).reshape(-1, 2)[:, :2] + 100.0


def test_density_on_model_counts_the_point_the_model_declares():
    """phi reads the model's point (Meta-World: the hand), the goal test the achieved goal."""
    env = PointedMaze()
    config = ETGreedyConfig(model="env", density_on="model", density=grid_density(), budget=8)
    explorer = EpsilonTGreedy(config, make_ctx(env))
    steps = list(loop(explorer, env, 30))
    density = explorer.density
    for _, _, next_obs in steps:
        point = np.asarray(next_obs["achieved_goal"]) + 100.0
        assert density.value(point[None])[0] >= 1  # counted at the declared point
        assert density.value(np.asarray(next_obs["achieved_goal"])[None])[0] == 0
    search = explorer.last_search
    assert search is not None and search.goals.shape[1] == 4  # [achieved goal | point]
    np.testing.assert_allclose(search.goals[:, 2:], search.goals[:, :2] + 100.0)
    with pytest.raises(UserError, match="density_on=achieved_goal"):
        EpsilonTGreedy(config, make_ctx(WallMaze()))


class LineModel:
    """A 1-D model by hand: a state x moves to x + a; its achieved goal is x."""

    def simulate(self, states, actions, rng):
        nxt = np.asarray(states, dtype=np.float64) + np.asarray(actions, dtype=np.float64)
        return nxt, nxt.copy()


def test_a_tree_drops_children_its_box_refuses_and_draws_parents_over_the_kept_nodes():
    """The authors' RRT skips a node out of its box (the iteration spent) and picks each
    parent uniformly among the nodes kept: floor(u * kept). Worked by hand below."""
    draws = np.array([0.0, 0.9, 0.6, 0.99])
    actions = np.array([[1.0], [-5.0], [2.0], [0.5]], dtype=np.float32)
    phi = {0.0: 5.0, 1.0: 3.0, 3.0: 1.0}

    def search(admit):
        rules = SearchRules(
            lambda g: np.zeros(len(g)), lambda g: phi.get(float(g[0, 0]), 9.0),
            stop_unvisited=False,
        )  # fmt: skip
        return search_model(
            LineModel(), np.zeros(1), np.zeros(1), draws, actions, rules,
            np.random.default_rng(0), batch="nodes", admit=admit,
        )  # fmt: skip

    # x = 0 -> (u 0.0: parent 0) 1 kept -> (u 0.9: parent floor(1.8) = 1) -4 dropped ->
    # (u 0.6: parent floor(1.2) = 1) 3 kept -> (u 0.99: parent floor(2.97) = 2) 3.5 dropped
    result = search(lambda g: -2.0 <= float(g[0, 0]) <= 3.0)
    assert result.parents.tolist() == [-1, 0, 1]
    assert result.goals[:, 0].tolist() == [0.0, 1.0, 3.0]
    assert (result.reason, result.target) == ("least-phi", 2)
    assert result.actions[:, 0].tolist() == [1.0, 2.0]  # iterations 0 and 2
    none = search(lambda g: False)  # nothing kept: the plan's first (uniform) action
    assert (none.reason, none.target, none.actions.tolist()) == ("random", -1, [[1.0]])


def test_a_box_that_keeps_every_node_grows_the_unboxed_tree():
    env = WallMaze()
    obs, _ = env.reset(seed=3)
    root_state, root_goal = env.get_state(), obs["achieved_goal"]
    low, high = env.action_space.low, env.action_space.high

    def phi_one(goal):
        return float(np.floor(goal[0]).sum() % 3)

    for seed in range(5):
        parents, actions = draw_plan(np.random.default_rng(seed), 25, low, high)
        draws, same_actions = plan_draws(np.random.default_rng(seed), 25, low, high)
        rules = SearchRules(None, phi_one)  # (a node search reads phi_one alone)
        plain = search_model(
            env, root_state, root_goal, parents, actions, rules, np.random.default_rng(0),
            batch="nodes",
        )  # fmt: skip
        boxed = search_model(
            env, root_state, root_goal, draws, same_actions, rules, np.random.default_rng(0),
            batch="nodes", admit=lambda goal: True,
        )  # fmt: skip
        kept = boxed.parents.shape[0]  # (a node search lists its whole plan's parents)
        assert boxed.parents.tolist() == plain.parents[:kept].tolist()
        np.testing.assert_array_equal(boxed.goals, plain.goals[:kept])
        assert (boxed.reason, boxed.target) == (plain.reason, plain.target)
        np.testing.assert_array_equal(boxed.actions, plain.actions)


class BoxedMaze(PointedMaze):
    """PointedMaze whose model also declares a box for the points (x + 100 at most 101)."""

    density_point_box = ((-1000.0, -1000.0), (101.0, 1000.0))


def test_the_explorer_keeps_its_tree_in_the_box_the_model_declares():
    env = BoxedMaze()
    config = ETGreedyConfig(model="env", density_on="model", density=grid_density(), budget=30)
    explorer = EpsilonTGreedy(config, make_ctx(env))
    searches = 0
    for _ in loop(explorer, env, 60):
        search = explorer.last_search
        if search is not None and search.goals.shape[0] > 1:
            searches += 1
            assert (search.goals[1:, 2] <= 101.0).all()  # children: points in the box
    assert searches
    config = ETGreedyConfig(
        model="env", density_on="model", density=grid_density(), budget=30, node_box="none"
    )
    explorer = EpsilonTGreedy(config, make_ctx(env))
    assert explorer.trees.admit is None
    levels = ETGreedyConfig(
        model="env", density_on="model", density=grid_density(), budget=30, batch="levels"
    )
    with pytest.raises(UserError, match="node by node"):
        EpsilonTGreedy(levels, make_ctx(env))
