"""The walk-back of real-time trees: ``action_towards`` steers an env back to a saved state."""

from __future__ import annotations

import numpy as np
import pytest

from etgl_cli.protocols import env_capabilities
from etgl_plugins.envs.pointpush import PointPush
from etgl_plugins.envs.umaze import UMaze
from etgl_plugins.envs.wallmaze.env import WallMaze


def _walk_back(env, target, steps):
    for _ in range(steps):
        env.step(env.action_towards(env.get_state(), target))
    return env.get_state()


def test_wallmaze_walks_back_to_where_it_was():
    env = WallMaze()
    env.reset(seed=0)
    start = env.get_state()
    for action in ([0.5, 0.0], [0.0, 0.3], [-0.2, 0.1]):  # open moves in the start cell row
        env.step(np.array(action, np.float32))
    assert not np.allclose(env.get_state(), start)
    back = _walk_back(env, start, 3)
    np.testing.assert_allclose(back, start, atol=1e-5)
    # By hand: from (0.1470, 0.4662) to (1.0, 0.4662) the action is the displacement...
    np.testing.assert_allclose(
        env.action_towards(np.array([0.147, 0.4662]), np.array([1.0, 0.4662])),
        [0.853, 0.0],
        rtol=1e-6,
    )
    # ... clipped to the action box.
    np.testing.assert_allclose(
        env.action_towards(np.array([0.0, 0.0]), np.array([3.0, -2.0])), [0.95, -0.95]
    )


def test_umaze_turns_and_drives_back_within_reach():
    env = UMaze()
    env.reset(seed=1)
    start = env.get_state()
    rng = np.random.default_rng(0)
    for _ in range(6):
        env.step(rng.uniform([-1, -0.25], [1, 0.25]).astype(np.float32))
    away = np.hypot(*(env.get_state()[1:3] - start[1:3]))
    assert away > 0.5
    back = _walk_back(env, start, 40)
    assert np.hypot(*(back[1:3] - start[1:3])) < 0.1


@pytest.mark.parametrize(
    ("env", "reversible"), [(WallMaze(), True), (UMaze(), True), (PointPush(), False)]
)
def test_reversible_capability_needs_the_walk_back(env, reversible):
    assert ("reversible" in env_capabilities(env)) is reversible
