"""``simulate`` on many states (one native MuJoCo step for all rows) against the per-node path.

The tree search steps a tree either one node at a time (``simulate`` on one state: the
plain-float path, ``_simulate_one``) or one level at a time (``simulate`` on the level's
states: ``_simulate_rows``). Both must give the same numbers bit for bit, on every CPU: the
batched path runs the episode's own functions (``teleport``, ``_touches``, ``_collide``, libm's
cos/sin) on the same floats, and MuJoCo's batch steps each row as ``mj_step`` on one MjData.
"""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etgl_plugins.envs.point_robot import simulate as point_simulate
from etgl_plugins.envs.point_robot.motion import REACH, WallCollider
from etgl_plugins.envs.pointpush import PointPush, box_entry, inside, meets_any
from etgl_plugins.envs.umaze import UMaze
from etgl_plugins.explorers.tree_search import draw_plan

ENVS = {
    "umaze": lambda: UMaze(max_steps=10**6),
    "pointpush": lambda: PointPush(max_steps=10**6),
    "pointpush-original": lambda: PointPush(blocks="original", max_steps=10**6),
}


def driven_states(env, rng: np.random.Generator, steps: int) -> np.ndarray:
    """States of one long episode driven mostly at full speed with slowly changing turns: the
    robot runs into walls, slides along them and (Point-push) pushes blocks."""
    env.reset(seed=int(rng.integers(1 << 16)))
    out, turn = [], 0.0
    for t in range(steps):
        if t % 25 == 0:
            turn = float(rng.uniform(-0.3, 0.3))
        move = float(rng.choice([1.0, -1.0, rng.uniform(-1.0, 1.0)]))
        env.step(np.array([move, turn], np.float32))
        out.append(env.get_state())
    if isinstance(env, PointPush):  # up into block 1 at full speed: pushes (or contacts)
        state = env.get_state()
        nq, nv = env.model.nq, env.model.nv
        state[1:4] = (-8.0, 4.6, math.pi / 2)
        state[1 + nq : 1 + nq + nv] = 0.0
        state[4:8] = 0.0
        env.set_state(state)
        for _ in range(40):
            env.step(np.array([1.0, float(rng.uniform(-0.03, 0.03))], np.float32))
            out.append(env.get_state())
    return np.array(out)


def random_actions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Actions inside, on the edges of and beyond the box (clipped), float32 as the search's."""
    actions = rng.uniform(-1.3, 1.3, size=(n, 2)) * [1.0, 0.3]
    edges = rng.random((n, 2)) < 0.25
    actions[edges] = (np.sign(actions) * [1.0, 0.25])[edges]
    return actions.astype(np.float32)


def per_node(env, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rows = [
        env.simulate(s[None].copy(), a[None].astype(np.float64), None)
        for s, a in zip(states, actions, strict=True)
    ]
    return np.concatenate([r[0] for r in rows]), np.concatenate([r[1] for r in rows])


def tree_levels(parents: np.ndarray) -> list[np.ndarray]:
    depth = [0]
    for parent in parents.tolist():
        depth.append(depth[parent] + 1)
    depth_of = np.array(depth[1:])
    return [np.flatnonzero(depth_of == d) + 1 for d in range(1, depth_of.max() + 1)]


def check_trees(env, starts: np.ndarray, rng: np.random.Generator, count: int) -> None:
    """Trees as epsilon_t-greedy grows them, stepped level by level and node by node."""
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    left_out = 0
    for _ in range(count):
        budget = int(rng.choice([1, 2, 10, 40, 40, 120, 300]))
        parents, actions = draw_plan(rng, budget, low * 1.2, high * 1.2)  # edges clipped too
        tree_parents = np.concatenate([[0], parents])
        by_node = np.empty((budget + 1, env.state_size))
        by_level = np.empty_like(by_node)
        # half the roots among the last states: Point-push's pushes of block 1
        pool = starts[-40:] if rng.random() < 0.5 else starts
        by_node[0] = by_level[0] = pool[rng.integers(len(pool))]
        for node, parent in enumerate(parents.tolist(), start=1):
            by_node[node] = env.simulate(by_node[parent][None], actions[node - 1][None], None)[0]
        for idx in tree_levels(parents):
            nxt, goals = env.simulate(by_level[tree_parents[idx]], actions[idx - 1], None)
            by_level[idx] = nxt
            assert np.array_equal(goals, nxt[:, 1:3])
        assert np.array_equal(by_level, by_node)
        whole, goals = env.simulate_tree(by_node[0], parents, actions)
        assert np.array_equal(whole, by_node) and np.array_equal(goals, by_node[:, 1:3])
        left_out += check_bounded_tree(
            env, by_node, parents, actions, int(rng.integers(1, budget + 1))
        )
    assert left_out > count  # the bound saves steps


def check_bounded_tree(env, by_node, parents, actions, bound: int) -> int:
    """``simulate_tree`` with ``until`` answering ``bound`` once a level holds a node at or
    past it: each level reported in order, ascending, with its own rows; every node below the
    bound computed as node by node; the levels after the answer step no node at or past it."""
    seen: list[int] = []
    told = [len(by_node)]

    def until(nodes, rows, goals):
        assert nodes == sorted(nodes) and not set(nodes) & set(seen)
        assert np.array_equal(rows, by_node[nodes]) and np.array_equal(goals, rows[:, 1:3])
        assert all(node < told[0] for node in nodes)
        seen.extend(nodes)
        if max(nodes) >= bound:
            told[0] = bound
        return told[0]

    whole, goals = env.simulate_tree(by_node[0], parents, actions, until)
    assert np.array_equal(whole[:bound], by_node[:bound])
    assert set(range(1, bound)) <= set(seen)
    left_out = sorted(set(range(1, len(by_node))) - set(seen))
    assert np.isnan(whole[left_out]).all() and np.isnan(goals[left_out]).all()
    return len(left_out)


@pytest.mark.parametrize("name", sorted(ENVS))
def test_random_trees_step_exactly_as_node_by_node(name):
    """Level by level (``simulate`` on each level) and whole (``simulate_tree``)."""
    env = ENVS[name]()
    rng = np.random.default_rng(7)
    starts = driven_states(env, rng, 1500)
    check_trees(env, starts, rng, count=25)


@pytest.mark.parametrize("name", sorted(ENVS))
def test_batches_of_1_to_300_rows_equal_the_rows_one_by_one(name):
    """Every size class: one row, a few, the exact-size batches' limit (64) and past it."""
    env = ENVS[name]()
    rng = np.random.default_rng(3)
    starts = driven_states(env, rng, 1500)
    for n in (1, 2, 3, 7, 40, 63, 64, 65, 128, 129, 300):
        states = starts[rng.integers(len(starts), size=n)]
        actions = random_actions(rng, n)
        batch, goals = env.simulate(states, actions, None)
        one_by_one, one_goals = per_node(env, states, actions)
        assert batch.shape == states.shape and goals.shape == (n, 2)
        assert np.array_equal(batch, one_by_one) and np.array_equal(goals, one_goals)


def test_without_mujocos_batch_module_a_loop_steps_the_same(monkeypatch):
    """MuJoCo 3.x (the Meta-World venv) has no ``mujoco.batch``: the rows are stepped by a loop
    of mj_setState / mj_step / mj_getState, with the same numbers."""
    env, fallback = PointPush(max_steps=10**6), PointPush(max_steps=10**6)
    rng = np.random.default_rng(5)
    starts = driven_states(env, rng, 800)
    monkeypatch.setattr(point_simulate, "_native_batch", lambda: None)
    for n in (2, 9, 70):
        states = starts[rng.integers(len(starts), size=n)]
        actions = random_actions(rng, n)
        looped = fallback.simulate(states, actions, None)
        assert fallback._rows_for(n)._batch is None
        assert np.array_equal(looped[0], per_node(env, states, actions)[0])


def test_a_tree_needs_earlier_parents_and_an_action_each():
    env = UMaze()
    env.reset(seed=2)
    root = env.get_state()
    with pytest.raises(ValueError, match="node 2's parent 2 is not an earlier node"):
        env.simulate_tree(root, np.array([0, 2]), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="3 parents but 2 actions"):
        env.simulate_tree(root, np.array([0, 0, 1]), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="NaN"):
        env.simulate_tree(root, np.array([0, 1]), np.array([[0.5, 0.0], [np.nan, 0.0]]))
    states, goals = env.simulate_tree(root, np.zeros(0, np.int64), np.zeros((0, 2)))
    assert np.array_equal(states, root[None]) and goals.shape == (1, 2)
    assert np.array_equal(env.get_state(), root)


def test_batch_inputs_refused_and_the_episode_untouched():
    env = UMaze()
    env.reset(seed=1)
    before = env.get_state()
    states = np.repeat(before[None], 4, axis=0)
    with pytest.raises(ValueError, match="NaN"):
        env.simulate(states, np.array([[0.5, 0.0], [0.5, 0.0], [np.nan, 0.0], [0.1, 0.1]]), None)
    with pytest.raises(ValueError, match="4 states but 3 actions"):
        env.simulate(states, np.zeros((3, 2)), None)
    empty, goals = env.simulate(states[:0], np.zeros((0, 2)), None)
    assert empty.shape == (0, env.state_size) and goals.shape == (0, 2)
    env.simulate(states, np.ones((4, 2)), None)
    assert np.array_equal(env.get_state(), before)


def test_an_env_that_simulated_a_batch_still_pickles_and_copies():
    env = PointPush()
    env.reset(seed=6)
    states = np.repeat(env.get_state()[None], 5, axis=0)
    actions = random_actions(np.random.default_rng(1), 5)
    before = env.simulate(states, actions, None)[0]
    for twin in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        assert np.array_equal(twin.simulate(states, actions, None)[0], before)
        assert np.array_equal(twin.get_state(), env.get_state())


# --------------------------------------------------------------------------- the cheap tests


def near(values: list[float]):
    """Floats on, next to and around the given coordinates (lines, faces)."""
    exact = st.sampled_from(values)
    return st.one_of(
        exact,
        exact.map(lambda c: math.nextafter(c, math.inf)),
        exact.map(lambda c: math.nextafter(c, -math.inf)),
        st.tuples(exact, st.floats(-1.5, 1.5)).map(sum),
    )


UMAZE_WALLS = WallCollider(UMaze.LAYOUT)
LINES = sorted(set(UMAZE_WALLS._h_cs) | set(UMAZE_WALLS._v_cs))


@settings(max_examples=400, deadline=None)
@given(near(LINES), near(LINES), near(LINES), near(LINES))
def test_a_move_with_no_line_between_its_ends_crosses_no_segment(ox, oy, nx, ny):
    if not UMAZE_WALLS.may_cross(ox, oy, nx, ny):
        assert UMAZE_WALLS.first_hit(ox, oy, nx, ny) == (2.0, -1, 0.0)


FACES = [c + d for c in (-8.0, 4.0, 8.0, 20.0) for d in (-REACH, REACH)]


@settings(max_examples=400, deadline=None)
@given(near(FACES), near(FACES), near(FACES), near(FACES), near([-8.0, 4.0]), near([8.0, 20.0]))
def test_a_move_whose_box_misses_a_block_neither_enters_nor_ends_in_it(ox, oy, nx, ny, bx, by):
    if not meets_any(ox, oy, nx, ny, [(bx, by)]):
        assert box_entry(ox, oy, nx, ny, bx, by) is None
        assert not inside(nx, ny, bx, by) and not inside(ox, oy, bx, by)
