"""Tests of the example environment: copy them for your own.

They need the package installed next to etgl (``pip install -e examples/custom-env
--no-deps``) so that its entry point is registered; then ``pytest examples/custom-env``.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from etgl_two_rooms import TwoRooms
from gymnasium.utils.env_checker import check_env
from typer.testing import CliRunner

from etgl_cli import registry
from etgl_cli.cli import app
from etgl_cli.protocols import HasCoverage, ModelAccess, env_capabilities

TINY = [
    "--frames",
    "300",
    "--set",
    "schedule.warmup=100",
    "--eval-every",
    "300",
    "--set",
    "schedule.eval_episodes=1",
    "--set",
    "schedule.updates_per_episode=2",
    "--set",
    "schedule.batch_size=16",
    "--set",
    "env.max_steps=50",
]


def test_registered_and_a_valid_gymnasium_env():
    assert registry.get("envs", "two-rooms").obj is TwoRooms
    env = TwoRooms()
    check_env(env, skip_render_check=True)
    assert env_capabilities(env) == {"goals", "model", "reversible", "coverage"}
    assert isinstance(env, ModelAccess) and isinstance(env, HasCoverage)


@pytest.mark.parametrize(
    ("start", "action", "expected"),
    [
        ((4.8, 5.0), (0.4, 0.0), (5.2, 5.0)),  # through the door
        ((4.8, 2.0), (0.4, 0.2), (5.0 - 1e-3, 2.2)),  # wall: stops short, keeps y
        ((5.2, 8.0), (-0.4, 0.0), (5.0, 8.0)),  # wall from the right room
        ((4.6, 3.8), (0.5, 0.5), (5.1, 4.3)),  # crosses x = 5 at y = 4.2, inside the door
        ((9.8, 9.9), (0.5, 0.5), (10.0, 10.0)),  # the border
        ((1.0, 1.0), (3.0, -3.0), (1.5, 0.5)),  # the action is clipped to 0.5
    ],
)
def test_moves_by_hand(start, action, expected):
    env = TwoRooms()
    got = env.move(np.array([start]), np.array([action]))[0]
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_simulate_never_touches_the_episode_and_matches_step():
    env = TwoRooms()
    env.reset(seed=0)
    env.step(np.array([0.5, 0.5], np.float32))
    state = env.get_state()
    actions = np.array([[0.3, -0.2], [0.5, 0.5]])
    nxt, goals = env.simulate(np.stack([state, state]), actions, np.random.default_rng(0))
    np.testing.assert_array_equal(env.get_state(), state)  # the episode is where it was
    env.step(actions[1].astype(np.float32))
    np.testing.assert_allclose(env.get_state(), nxt[1], atol=1e-7)
    np.testing.assert_array_equal(goals, nxt)
    env.set_state(state)
    np.testing.assert_array_equal(env.get_state(), state)


def test_goal_functions_broadcast():
    env = TwoRooms()
    achieved = np.array([[[9.0, 9.2], [1.0, 1.0]]])  # [batch 1, window 2, goal 2]
    desired = np.array([[[9.0, 9.0], [9.0, 9.0]]])
    np.testing.assert_array_equal(env.compute_terminated(achieved, desired, None), [[True, False]])
    np.testing.assert_array_equal(env.compute_reward(achieved, desired, None), [[0.0, -1.0]])


def test_et_greedy_with_the_perfect_model_trains_from_the_cli(tmp_path):
    result = CliRunner().invoke(
        app,
        [
            *("train", "--env", "two-rooms", "--explore", "et-greedy", *TINY, "--quiet"),
            *("--set", "explorer.model=env", "--out", str(tmp_path / "r")),
        ],
    )
    assert result.exit_code == 0, result.output
    with (tmp_path / "r" / "episodes.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert int(float(rows[-1]["options"])) > 0  # the tree search ran on this env's model


def test_coverage_runs_on_the_env(tmp_path):
    out = tmp_path / "cov"
    result = CliRunner().invoke(
        app,
        [
            *("coverage", "--env", "two-rooms", "--budget", "5", "--explorers", "et-greedy:env"),
            *("--pure", "--frames", "1000", "--n-seeds", "1", "--workers", "1", "--out", str(out)),
        ],
    )
    assert result.exit_code == 0, result.output
    with (out / "coverage.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 1
    assert 0.0 <= float(rows[0]["coverage"]) <= 1.0
