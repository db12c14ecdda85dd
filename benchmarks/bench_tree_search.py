"""Tree search on the MuJoCo envs: the model's own steps against the Python around them.

For ``--trees`` realistic trees (the presets' budget of nodes, a plan drawn as epsilon_t-greedy
draws it, roots from real episodes that drive into walls and blocks), tree by tree:

- ``mj_step``: MuJoCo's step alone, once per node, on MjData already holding the state the
  node's step starts from (the floor: what any search on this model must spend);
- ``simulate per node``: ``env.simulate`` on one state at a time, as ``batch = "nodes"`` calls it;
- ``simulate per level``: ``env.simulate`` on all the nodes of a tree level at once (one native
  step of the level: ``StateRows``), as ``batch = "levels"`` calls it;
- ``simulate_tree``: the whole tree in one call (``env.simulate_tree``: the same level steps,
  without a call and its copies per level);
- ``search nodes`` / ``search levels`` / ``search auto``: the whole ``search_model`` in each
  mode, under the main job's rules (stop at the goal, so every node is computed), with a
  stand-in phi (a few float operations: a density's own lookups are not timed); ``auto`` is
  the default, here one ``simulate_tree`` call, one phi and one goal test a tree, checked to
  pick the options the node-by-node search picks, draw for draw;
- ``unvisited: nodes`` / ``unvisited: auto``: the same under the presets' rule (the thesis's
  stop at the first unvisited child), phi a grid of 0.5 cells counted at every
  ``--visit-every``-th driven state, so that some trees stop early; ``auto`` then reads phi
  level by level and steps no node past the first unvisited child's level that it does not
  need (some of a level's nodes are stepped for nothing), also checked against the node search.

- ``level steps on T threads`` (``--threads``): each tree level's native step alone (MuJoCo's
  ``batch.Batch`` of the level's rows, from the states ``simulate_tree`` steps) on T threads,
  in process CPU (all threads) and wall time, each level's best of ``--rounds``; the stepped
  rows are checked to be the same numbers on every thread count.

Times are CPU seconds of the calling thread (``time.thread_time``), for each tree the best of
``--rounds`` runs, summed over the trees, so the load of a shared machine inflates them less
than wall time. Each line is a ratio to ``mj_step`` (a tight loop, caches warm) and to the
run's own steps (``mujoco.mj_step`` and ``StateRows.step`` timed inside the run, in a separate
pass: the steps as the run makes them, between its Python). The per-node, per-level and
whole-tree results are checked to be the same numbers before timing.

    python benchmarks/bench_tree_search.py [--trees 100] [--budget 40] [--rounds 10]
        [--threads 1,2]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import mujoco
import numpy as np

from etgl_plugins.densities.grid import GridConfig, GridDensity
from etgl_plugins.envs.point_robot.motion import VELOCITY_LIMIT, teleport
from etgl_plugins.envs.point_robot.simulate import StateRows
from etgl_plugins.envs.pointpush import PointPush
from etgl_plugins.envs.umaze import UMaze
from etgl_plugins.explorers.env_trees import search_model
from etgl_plugins.explorers.tree_search import SearchRules, draw_plan

ENVS: dict[str, Callable[[], Any]] = {"umaze": UMaze, "pointpush": PointPush}
INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION


class Tree:
    """One search's inputs and every node's state (node 0 the root)."""

    def __init__(self, env: Any, root: np.ndarray, plan: tuple[np.ndarray, np.ndarray]) -> None:
        self.root = root
        self.goal = root[1:3].copy()
        self.parents, self.actions = plan
        self.action_rows = self.actions.astype(np.float64)[:, None, :]
        self.tree_parents = np.concatenate([[0], self.parents])
        self.search_parents = np.concatenate([[-1], self.parents])
        depth = [0]
        for parent in self.parents.tolist():
            depth.append(depth[parent] + 1)
        order = np.argsort(depth[1:], kind="stable") + 1
        counts = np.bincount(depth)[1:]
        self.levels = np.split(order, np.cumsum(counts)[:-1])
        self.states = per_node(env, self)
        self.pre_step = pre_step(env, self)


def real_states(env: Any, rng: np.random.Generator, steps: int) -> np.ndarray:
    """States of episodes driven mostly at full speed with slowly changing turns: the robot
    runs into walls (and Point-push's blocks) and slides along them."""
    env.reset(seed=int(rng.integers(2**31)))
    out, turn = [], 0.0
    for t in range(steps):
        if t % 30 == 0:
            turn = float(rng.uniform(-0.3, 0.3))
        move = float(rng.choice([1.0, -1.0, rng.uniform(-1.0, 1.0)]))
        _, _, terminated, truncated, _ = env.step(np.array([move, turn], np.float32))
        out.append(env.get_state())
        if terminated or truncated:
            env.reset()
    return np.array(out)


def per_node(env: Any, tree: Tree) -> np.ndarray:
    rows = [tree.root[None]]
    simulate, rng = env.simulate, None
    for node, parent in enumerate(tree.parents.tolist()):
        rows.append(simulate(rows[parent], tree.action_rows[node], rng)[0])
    return np.concatenate(rows)


def per_level(env: Any, tree: Tree) -> np.ndarray:
    states = np.empty((tree.parents.shape[0] + 1, tree.root.shape[0]))
    states[0] = tree.root
    for idx in tree.levels:
        states[idx] = env.simulate(states[tree.tree_parents[idx]], tree.actions[idx - 1], None)[0]
    return states


def pre_step(env: Any, tree: Tree) -> np.ndarray:
    """What each node's mj_step starts from: its parent's state after the kinematic move and
    the velocity clip (``_advance`` before ``mj_step``)."""
    states = tree.states[tree.parents].copy()
    nq, nv = env.model.nq, env.model.nv
    for state, (move, turn) in zip(states, tree.actions.astype(np.float64).tolist(), strict=True):
        state[1:4] = teleport(*state[1:4].tolist(), move, turn)
        np.clip(
            state[1 + nq : 1 + nq + nv],
            -VELOCITY_LIMIT,
            VELOCITY_LIMIT,
            out=state[1 + nq : 1 + nq + nv],
        )
    return states


def time_steps(env: Any, tree: Tree, pool: list[Any]) -> float:
    """mj_step alone: each node's step from the state ``simulate`` steps, loaded untimed."""
    model, step = env.model, mujoco.mj_step
    for data, state in zip(pool, tree.pre_step, strict=True):
        mujoco.mj_setState(model, data, state, INTEGRATION)
    start = time.thread_time()
    for data in pool:
        step(model, data)
    return time.thread_time() - start


def time_call(run: Callable[[Tree], Any], tree: Tree) -> float:
    start = time.thread_time()
    run(tree)
    return time.thread_time() - start


class StepClock:
    """While entered, adds up the CPU time of MuJoCo's own steps inside a run: each
    ``mujoco.mj_step`` (the per-node path) and each native ``StateRows.step`` (a level)."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self._saved: tuple[Any, Any] = (mujoco.mj_step, StateRows.step)

    def __enter__(self) -> StepClock:
        mj_step, rows_step = self._saved
        clock = time.thread_time

        def timed_mj_step(model: Any, data: Any) -> None:
            start = clock()
            mj_step(model, data)
            self.seconds += clock() - start

        def timed_rows_step(rows: StateRows, n: int) -> None:
            mujoco.mj_step = mj_step  # (a loop of mj_step without MuJoCo's batch: once)
            start = clock()
            rows_step(rows, n)
            self.seconds += clock() - start
            mujoco.mj_step = timed_mj_step

        mujoco.mj_step, StateRows.step = timed_mj_step, timed_rows_step  # type: ignore[method-assign]
        return self

    def __exit__(self, *exc: object) -> None:
        mujoco.mj_step, StateRows.step = self._saved  # type: ignore[method-assign]


def own_steps(run: Callable[[Tree], Any], tree: Tree) -> float:
    """The CPU time of the model's steps inside ``run(tree)`` (timed apart from the run)."""
    with StepClock() as clock:
        run(tree)
    return clock.seconds


def phi(goals: np.ndarray) -> np.ndarray:
    """A stand-in density (1..5 by x; never 0): the least-phi node varies from tree to tree."""
    return np.floor(goals[:, 0] * 2.0) % 5.0 + 1.0


def phi_one(goal: np.ndarray) -> float:
    """``phi`` of one goal [1, g] in plain floats (as a density's scalar lookup)."""
    return float(math.floor(goal[0, 0] * 2.0) % 5 + 1)


def goal_test(env: Any) -> Callable[[np.ndarray], np.ndarray]:
    desired = np.tile(np.asarray(env.GOAL, dtype=np.float64), (4096, 1))
    return lambda goals: env.compute_terminated(goals, desired[: goals.shape[0]], None)


def visits(env: Any, points: np.ndarray) -> GridDensity:
    """The presets' phi (0.5 cells) with one visit at each of ``points`` [K, 2]."""
    ctx = SimpleNamespace(goal_dim=2, coverage=None)
    density = GridDensity(GridConfig(cell=0.5), ctx)  # type: ignore[arg-type]
    density.increment(points)
    return density


def searches(
    env: Any, rng: np.random.Generator, budget: int, visited: np.ndarray
) -> dict[str, Callable[[Tree], Any]]:
    """The searches timed: under the main job's rules (stop at the goal; a stand-in phi) and
    under the presets' (the thesis's stop at the first unvisited child; phi a grid counted at
    ``visited``, so that some trees stop early)."""
    goal = SearchRules(
        phi, phi_one, budget, stop_unvisited=False, reaches_goal=goal_test(env), exact_rows=True
    )
    grid = visits(env, visited)
    unvisited = SearchRules(grid.value, grid.scalar_lookup(), budget, exact_rows=True)

    def search(batch: str, rules: SearchRules) -> Callable[[Tree], Any]:
        return lambda tree: search_model(
            env,
            tree.root,
            tree.goal,
            tree.parents,
            tree.actions,
            rules,
            rng,
            batch=batch,  # type: ignore[arg-type]
        )

    return {
        "search nodes": search("nodes", goal),
        "search levels": search("levels", goal),
        "search auto": search("auto", goal),
        "unvisited: nodes": search("nodes", unvisited),
        "unvisited: auto": search("auto", unvisited),
    }


def check_search_auto(env: Any, trees: list[Tree], seed: int, visited: np.ndarray) -> float:
    """``auto`` picks the option ``nodes`` picks, random draws included, under both rules;
    returns the share of the trees that stop at an unvisited child."""
    ours, theirs = np.random.default_rng(seed), np.random.default_rng(seed)
    auto = searches(env, ours, len(trees[0].parents), visited)
    nodes = searches(env, theirs, len(trees[0].parents), visited)
    stops = 0
    for tree in trees:
        for a, b in (("search auto", "search nodes"), ("unvisited: auto", "unvisited: nodes")):
            result, expected = auto[a](tree), nodes[b](tree)
            assert (result.target, result.reason) == (expected.target, expected.reason)
            assert np.array_equal(result.actions, expected.actions)
            stops += result.reason == "unvisited"
    assert ours.bit_generator.state == theirs.bit_generator.state
    return stops / len(trees)


def level_steps(env: Any, trees: list[Tree], threads: list[int], rounds: int) -> None:
    """Each tree level's native step on each thread count: process CPU and wall time (each
    level's best of ``rounds``), the stepped rows the same numbers on every count."""
    from mujoco.batch import Batch

    nodes = sum(len(tree.parents) for tree in trees)
    stepped: list[np.ndarray] | None = None
    base = (0.0, 0.0)
    for nthread in threads:
        batches: dict[int, Any] = {}
        cpu = wall = 0.0
        rows_out = []
        for tree in trees:
            for idx in tree.levels:
                if len(idx) not in batches:
                    batches[len(idx)] = Batch(env.model, len(idx), nthread=nthread)
                batch, best = batches[len(idx)], (math.inf, math.inf)
                for _ in range(rounds):
                    batch.state[:] = tree.pre_step[idx - 1]
                    c, w = time.process_time(), time.perf_counter()
                    batch.step()
                    best = (
                        min(best[0], time.process_time() - c),
                        min(best[1], time.perf_counter() - w),
                    )
                cpu, wall = cpu + best[0], wall + best[1]
                rows_out.append(batch.state.copy())
        if stepped is None:
            stepped, base = rows_out, (cpu, wall)
        assert all(map(np.array_equal, rows_out, stepped)), "threads changed the numbers"
        print(
            f"  level steps on {nthread} thread{'s' if nthread > 1 else ' '}  CPU "
            f"{cpu / nodes * 1e6:6.2f} us a node ({cpu / base[0]:.2f}x), wall "
            f"{wall / nodes * 1e6:6.2f} us a node ({wall / base[1]:.2f}x)"
        )


def bench(name: str, args: argparse.Namespace) -> None:
    env = ENVS[name]()
    rng = np.random.default_rng(args.seed)
    starts = real_states(env, rng, args.states)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    roots = starts[rng.integers(0, len(starts), args.trees)]
    trees = [Tree(env, root, draw_plan(rng, args.budget, low, high)) for root in roots]
    for tree in trees:
        assert np.array_equal(per_level(env, tree), tree.states), "per level != per node"
        whole = env.simulate_tree(tree.root, tree.parents, tree.actions)[0]
        assert np.array_equal(whole, tree.states), "simulate_tree != per node"
    visited = starts[:, 1:3][:: args.visit_every]
    early = check_search_auto(env, trees, args.seed, visited)
    sizes = [len(level) for tree in trees for level in tree.levels]
    pool = [mujoco.MjData(env.model) for _ in range(args.budget)]
    calls: dict[str, Callable[[Tree], Any]] = {
        "simulate per node": lambda tree: per_node(env, tree),
        "simulate per level": lambda tree: per_level(env, tree),
        "simulate_tree": lambda tree: env.simulate_tree(tree.root, tree.parents, tree.actions),
        **searches(env, rng, args.budget, visited),
    }
    total = dict.fromkeys(["mj_step", *calls], 0.0)
    steps = dict.fromkeys(calls, 0.0)
    for tree in trees:  # each tree's best of the rounds: a burst of load hits one round
        total["mj_step"] += min(time_steps(env, tree, pool) for _ in range(args.rounds))
        for label, run in calls.items():
            total[label] += min(time_call(run, tree) for _ in range(args.rounds))
            steps[label] += min(own_steps(run, tree) for _ in range(args.rounds))
    nodes = args.trees * args.budget
    print(
        f"\n{name}: {args.trees} trees of {args.budget} nodes, {len(sizes) / args.trees:.1f} "
        f"levels a tree, {np.mean(sizes):.1f} nodes a level; CPU us a node, each tree's best "
        f"of {args.rounds}; x mj_step: against MuJoCo's steps in a loop; x own steps: against "
        "the run's own steps, as it makes them"
    )
    print(
        f"  under the unvisited stop {early:.0%} of the trees stop early; x nodes' own: against "
        "the own steps of the node search under the same rules (the nodes it must compute)"
    )
    floor = total["mj_step"]
    print(
        f"  {'':20s} {'us a node':>10s} {'x mj_step':>10s} {'own steps':>10s} {'x own':>7s} "
        f"{'x nodes own':>12s}"
    )
    for label, seconds in total.items():
        own = steps.get(label, floor)
        reference = "unvisited: nodes" if label.startswith("unvisited") else "search nodes"
        against = (
            f"{seconds / steps[reference]:11.2f}x" if label.startswith(("search", "unv")) else ""
        )
        print(
            f"  {label:20s} {seconds / nodes * 1e6:10.2f} {seconds / floor:9.2f}x "
            f"{own / nodes * 1e6:10.2f} {seconds / own:6.2f}x {against}"
        )
    if args.threads:
        level_steps(env, trees, [int(t) for t in args.threads.split(",")], args.rounds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trees", type=int, default=100)
    parser.add_argument("--budget", type=int, default=40, help="nodes a tree (presets: 40)")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--states", type=int, default=3000, help="episode steps for the roots")
    parser.add_argument("--envs", default="umaze,pointpush")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--visit-every", type=int, default=1, help="phi counts every k-th driven state"
    )
    parser.add_argument(
        "--threads", default="", help="also time the level steps on these thread counts: 1,2"
    )
    args = parser.parse_args()
    for name in args.envs.split(","):
        bench(name, args)


if __name__ == "__main__":
    main()
