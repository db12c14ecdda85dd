"""epsilon_t-greedy's behaviour pinned, model source by model source (issue 35).

Each case runs the explorer through the trial loop's calls on the integer grid world for a
few hundred steps, from a fixed seed, and compares what it did (the cell after every step,
whether the step was stored and exploratory, how its searches ended) with the record made
before the explorer was split into one object per model source. Everything recorded is an
integer or a flag: grid moves follow the sign of an action's larger component, phi counts
visits per cell, so the record depends on the explorer's draws from its stream and its
rules, not on a CPU's floating-point kernels. The perfect model is also checked against
Algorithm 2 written plainly here, replaying the explorer's stream draw for draw.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import pytest
from test_explorers import GridWorld, grid_density, loop, make_ctx
from test_fidelity_options import GoalGrid, goal_ctx

from etgl_cli.seeding import component_rng
from etgl_plugins.explorers.et_greedy import EpsilonTGreedy, ETGreedyConfig

WALLS = [((1, 1), (1, 2)), ((2, 2), (3, 2)), ((0, 3), (1, 3)), ((3, 0), (3, 1))]


class PointedGrid(GoalGrid):
    """GoalGrid whose model declares a point per state, (x + 10, y + 10), in a box that keeps
    x <= 3, and the same point in each observation (observation_points)."""

    density_point_dim = 2
    density_point_box = ((10.0, 10.0), (13.0, 14.0))

    def density_points(self, states: Any) -> np.ndarray:
        return np.asarray(states, np.float64).reshape(-1, 2) + 10.0

    def observation_points(self, observations: Any) -> np.ndarray:
        return np.asarray(observations, np.float64).reshape(-1, 2) + 10.0


def right_policy(obs: Any) -> np.ndarray:
    return np.array([0.6, 0.3], np.float32)


def record(explorer: EpsilonTGreedy, env: Any, steps: int) -> dict[str, Any]:
    """What the explorer did over ``steps`` loop steps: a digest of the per-step record
    (cell after the step, stored or traversal, exploratory or greedy), its first 15 steps
    spelled out, and the explorer's counts at the end."""
    rows = []
    for _, choice, nxt in loop(explorer, env, steps, right_policy):
        x, y = (int(v) for v in nxt["achieved_goal"])
        rows.append(f"{x}{y}{'s' if choice.stored else 't'}{'x' if choice.exploratory else 'g'}")
    text = " ".join(rows)
    stats = explorer.stats()
    return {
        "first": " ".join(rows[:15]),
        "digest": hashlib.sha256(text.encode()).hexdigest()[:16],
        "ends": {k[7:]: int(v) for k, v in stats.items() if k.startswith("search_") and v},
        "options": int(stats["options"]),
    }


def _case(env: Any, ctx: Any, **options: Any) -> tuple[EpsilonTGreedy, Any]:
    config = ETGreedyConfig(decay=0.99, floor=0.05, density=grid_density(), **options)
    return EpsilonTGreedy(config, ctx), env


def _cases() -> dict[str, Any]:
    def grid(**options: Any):
        world = GridWorld(start=(0, 0), walls=WALLS, max_steps=60)
        return _case(world, make_ctx(world, seed=3), **options)

    def goal(cls: type = GoalGrid, **options: Any):
        world = cls(start=(0, 0), walls=WALLS, max_steps=60)
        return _case(world, goal_ctx(world, seed=5), **options)

    return {
        "env-nodes": lambda: grid(budget=12),
        "env-levels": lambda: grid(budget=12, batch="levels"),
        "env-goal-last": lambda: goal(budget=12, stop="goal", least="last"),
        "env-point-box-both": lambda: goal(PointedGrid, budget=12, stop="both", density_on="model"),
        "env-point-nobox": lambda: goal(
            PointedGrid, budget=12, density_on="model", node_box="none", batch="levels"
        ),
        "buffer": lambda: grid(model="buffer", budget=12, delta=0.5),
        "buffer-both-last": lambda: goal(
            model="buffer", budget=12, delta=0.5, stop="both", least="last"
        ),
        "buffer-point": lambda: goal(
            PointedGrid, model="buffer", budget=12, delta=0.5, group_on="point", max_group_size=3
        ),
        "realtime": lambda: grid(model="realtime", budget=6),
        "realtime-goal-last": lambda: goal(model="realtime", budget=6, stop="goal", least="last"),
    }


RECORDED: dict[str, dict[str, Any]] = {
    "env-nodes": {
        "first": "00sx 10sx 00sx 01sx 02sx 03sx 04sx 04sx 03sx 02sx 03sx 03sg 04sx 14sx 04sx",
        "digest": "096cd66514c723a4",
        "ends": {"unvisited": 24, "least_phi": 62, "random": 16},
        "options": 102,
    },
    "env-levels": {
        "first": "00sx 10sx 00sx 01sx 02sx 03sx 04sx 04sx 03sx 02sx 03sx 03sg 04sx 14sx 04sx",
        "digest": "096cd66514c723a4",
        "ends": {"unvisited": 24, "least_phi": 62, "random": 16},
        "options": 102,
    },
    "env-goal-last": {
        "first": "10sx 11sx 01sx 00sx 00sx 00sx 00sx 00sx 10sx 10sx 11sx 21sx 31sg 21sx 31sx",
        "digest": "8acc71d9b07f7fd9",
        "ends": {"goal": 13, "least_phi": 74},
        "options": 87,
    },
    "env-point-box-both": {
        "first": "01sx 01sx 00sx 00sx 10sx 11sx 21sg 20sx 30sx 30sx 30sx 20sx 20sx 10sx 20sx",
        "digest": "110d4b1bd80ec0fe",
        "ends": {"unvisited": 19, "least_phi": 51, "random": 28},
        "options": 98,
    },
    "env-point-nobox": {
        "first": "01sx 01sx 00sx 00sx 10sx 11sx 21sg 20sx 30sx 40sx 41sx 31sx 32sx 33sx 43sx",
        "digest": "18c4c0b452d0cd95",
        "ends": {"unvisited": 23, "least_phi": 61, "random": 8},
        "options": 92,
    },
    "buffer": {
        "first": "00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx",
        "digest": "ead607c2756e5e3b",
        "ends": {"least_phi": 17, "random": 76, "frontier": 11},
        "options": 104,
    },
    "buffer-both-last": {
        "first": "00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx",
        "digest": "3c8a5174686c58a8",
        "ends": {"least_phi": 80, "random": 5, "frontier": 4},
        "options": 89,
    },
    "buffer-point": {
        "first": "00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx 00sx",
        "digest": "5a53859fba71281e",
        "ends": {"random": 96, "frontier": 7},
        "options": 103,
    },
    "realtime": {
        "first": "01sx 01sx 01sx 11sx 21sx 20sx 21sx 20sx 21tx 22sx 12sx 02sx 02sx 01sx 02tx",
        "digest": "3cd1f992bcfd0a54",
        "ends": {"unvisited": 24, "least_phi": 15, "random": 9},
        "options": 52,
    },
    "realtime-goal-last": {
        "first": "10sx 00tx 00sx 00sx 10sx 00sx 10tx 00tx 01sx 11sx 11sx 01sx 11tx 01sx 11tx",
        "digest": "bf626a0a5529e037",
        "ends": {"goal": 1, "least_phi": 30, "random": 1},
        "options": 38,
    },
}
"""Made on the code before the split (issue 35), with ``record(explorer, env, 400)``."""


@pytest.mark.parametrize("name", list(_cases()))
def test_each_model_source_does_what_it_did_before_the_split(name):
    explorer, env = _cases()[name]()
    assert record(explorer, env, 400) == RECORDED[name]


def naive_epsilon_t_greedy(seed: int, world: GridWorld, steps: int, budget: int) -> list[Any]:
    """Algorithm 2 with Algorithm 1 on the perfect model, written plainly, drawing from the
    explorer's stream in the explorer's order: one uniform per decision; per search N
    parent uniforms then N actions; a uniform non-root node where the root is least."""
    rng = component_rng(seed, "explorer")
    low, span = np.full(2, -1.0, np.float32), np.full(2, 2.0)
    counts: dict[tuple[int, int], int] = {}
    epsilon, queue, out = 1.0, [], []
    obs, _ = world.reset()
    for _ in range(steps):
        if queue:
            action = queue.pop(0)
        else:
            explore = rng.random() < epsilon
            epsilon = max(epsilon * 0.99, 0.05)
            if explore:
                queue = _naive_search(world, obs, counts, rng, budget, low, span)
                action = queue.pop(0)
            else:
                action = right_policy(obs)
        obs, _, _, truncated, _ = world.step(action)
        cell = tuple(int(v) for v in obs["achieved_goal"])
        counts[cell] = counts.get(cell, 0) + 1
        out.append(cell)
        if truncated:
            obs, _ = world.reset()
            queue = []
    return out


def _naive_search(world, obs, counts, rng, budget, low, span) -> list[np.ndarray]:
    draws = rng.random(budget * 3)
    parents = (draws[:budget] * np.arange(1, budget + 1)).astype(np.int64)
    actions = (low + span * draws[budget:].reshape(budget, 2)).astype(np.float32)
    root = np.asarray(obs["achieved_goal"], np.float64)
    nodes, parent_of = [root], [-1]
    phi = [counts.get(tuple(int(v) for v in root), 0)]
    best, target = 0, 0
    for n in range(budget):
        child = world.simulate(nodes[parents[n]][None], actions[n][None].astype(np.float64), None)
        nodes.append(child[0][0])
        parent_of.append(int(parents[n]))
        phi.append(counts.get(tuple(int(v) for v in child[0][0]), 0))
        if phi[-1] == 0:
            target = n + 1
            break
        if phi[-1] < phi[best]:
            best = n + 1
    if not target:
        target = best if best else int(rng.integers(1, budget + 1))
    path = []
    while target > 0:
        path.append(actions[target - 1])
        target = parent_of[target]
    return path[::-1]


def test_the_perfect_model_source_replays_algorithm_2_written_plainly():
    world = GridWorld(start=(0, 0), walls=WALLS, max_steps=60)
    explorer, _ = _case(world, make_ctx(world, seed=3), budget=12)
    steps = list(loop(explorer, world, 400, right_policy))
    seen = [tuple(int(v) for v in nxt["achieved_goal"]) for _, _, nxt in steps]
    fresh = GridWorld(start=(0, 0), walls=WALLS, max_steps=60)
    assert seen == naive_epsilon_t_greedy(3, fresh, 400, 12)
    explored = sum(choice.exploratory for _, choice, _ in steps)
    assert explored > 100 and 400 - explored > 50  # both kinds of step, many times


LAYOUT = {"rng", "epsilon", "options", "decisions", "queue", "density", "tree", "tree_desired"}
"""The explorer's checkpoint entries on every model before the split (B_M adds ``bm``)."""


@pytest.mark.parametrize("name", ["env-nodes", "buffer", "realtime"])
def test_each_model_source_keeps_the_checkpoint_layout_of_before_the_split(name):
    explorer, env = _cases()[name]()
    for _ in loop(explorer, env, 50, right_policy):
        pass
    state = explorer.state_dict()
    assert set(state) == LAYOUT | {"searches"} | ({"bm"} if name == "buffer" else set())
    assert state["queue"].dtype == np.float32 and state["queue"].shape[1:] == (2,)
    if name != "realtime":
        assert state["tree"] is None and state["tree_desired"] is None
    else:
        assert not state["queue"].shape[0]  # a real-time tree runs no open-loop option
