"""U-maze and Point-push (the mujoco-maze point robot): dynamics, goals, model access.

Property tests drive the robot with random and adversarial action sequences (full speed into
walls, corners and blocks) and check after every step that it never enters a wall cell (not
even the 0.4 strip around one), never leaves the free region, never overlaps a solid block,
and that a block never enters a wall or the other block.
"""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

import etgl_plugins.envs  # noqa: F401  (registers the gymnasium ids)
from etgl_cli.protocols import CoverageSpec, env_capabilities
from etgl_plugins.envs.point_robot.layout import SCALE
from etgl_plugins.envs.point_robot.motion import REACH
from etgl_plugins.envs.pointpush import PointPush
from etgl_plugins.envs.umaze import UMaze

TOL = 1e-9
PROPERTY = settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

ENVS = {
    "umaze": lambda **kw: UMaze(**kw),
    "pointpush": lambda **kw: PointPush(**kw),
    "pointpush-original": lambda **kw: PointPush(blocks="original", **kw),
}


# --------------------------------------------------------------------------- helpers


def robot_xy(env) -> tuple[float, float]:
    state = env.get_state()  # [time, qpos..., qvel..., ...]
    return float(state[1]), float(state[2])


def placed(env, x: float, y: float, heading: float = 0.0, blocks=None) -> np.ndarray:
    """The current state with the robot (at rest) and optionally the blocks moved."""
    state = env.get_state()
    nq = env.model.nq
    state[1:4] = (x, y, heading)
    state[1 + nq : 1 + nq + env.model.nv] = 0.0
    if blocks is not None:
        for k, ((bx, by), (sx, sy)) in enumerate(zip(blocks, env.block_starts, strict=True)):
            state[4 + 2 * k] = bx - sx
            state[5 + 2 * k] = by - sy
    return state


def check_invariants(env) -> None:
    """The robot is clear of every wall cell by 0.4 and inside the free region; solid blocks
    are not overlapped by the robot and overlap no wall and no other block."""
    x, y = robot_xy(env)
    for wx, wy in env.layout.walls:
        assert not (abs(x - wx) < REACH - TOL and abs(y - wy) < REACH - TOL), (x, y, wx, wy)
    x_min, x_max, y_min, y_max = env.layout.free_bounds
    assert x_min + 0.4 - TOL <= x <= x_max - 0.4 + TOL
    assert y_min + 0.4 - TOL <= y <= y_max - 0.4 + TOL
    if isinstance(env, PointPush) and env.config.blocks == "solid":
        blocks = env.block_positions()
        for k, (bx, by) in enumerate(blocks):
            assert not (abs(x - bx) < REACH - TOL and abs(y - by) < REACH - TOL), (x, y, k)
            for wx, wy in env.layout.walls:
                assert not (abs(bx - wx) < SCALE - TOL and abs(by - wy) < SCALE - TOL), k
            for cx, cy in blocks[k + 1 :]:
                assert not (abs(bx - cx) < SCALE - TOL and abs(by - cy) < SCALE - TOL)


def reachable(env, x: float, y: float) -> bool:
    """Whether the robot may stand at (x, y): 0.4 (plus a margin) clear of walls and blocks."""
    near = REACH + 1e-9
    obstacles = list(env.layout.walls)
    if isinstance(env, PointPush) and env.config.blocks == "solid":
        obstacles += env.block_positions()
    return not any(abs(x - ox) < near and abs(y - oy) < near for ox, oy in obstacles)


def run_checked(env, actions) -> None:
    for a in actions:
        _, _, terminated, truncated, _ = env.step(np.asarray(a, dtype=np.float32))
        check_invariants(env)
        if terminated or truncated:
            env.reset()


def heading_to(x: float, y: float, heading: float, tx: float, ty: float) -> float:
    diff = math.atan2(ty - y, tx - x) - heading
    return (diff + math.pi) % (2 * math.pi) - math.pi


def drive(env, waypoints, speed: float = 1.0, max_steps: int = 400, tol: float = 0.5):
    """A steering controller through waypoints; checks the invariants after every step."""
    steps = 0
    for tx, ty in waypoints:
        while steps < max_steps:
            x, y, heading = env.get_state()[1:4].tolist()
            if math.hypot(tx - x, ty - y) < tol:
                break
            diff = heading_to(x, y, heading, tx, ty)
            turn = max(-0.25, min(0.25, diff))
            move = speed if abs(diff - turn) < 0.2 else 0.0
            env.step(np.array([move, turn], dtype=np.float32))
            check_invariants(env)
            steps += 1
    return steps


def full_speed_actions():
    """Action sequences that mostly drive at full speed, with extreme and random turns."""
    move = st.one_of(st.just(1.0), st.just(-1.0), st.floats(-1.5, 1.5))
    turn = st.one_of(st.just(0.0), st.just(0.25), st.just(-0.25), st.floats(-0.4, 0.4))
    return st.lists(st.tuples(move, turn), min_size=50, max_size=250)


# --------------------------------------------------------------------------- layout, spaces


def test_observation_layout_and_sizes():
    for env, obs_size in ((UMaze(), 6), (PointPush(), 12), (PointPush(blocks="original"), 12)):
        obs, info = env.reset(seed=3)
        assert info == {"is_success": False}
        assert obs["observation"].shape == (obs_size,)
        assert obs["observation"].dtype == np.float32
        assert obs["observation"].size + obs["desired_goal"].size == obs_size + 2  # 8 / 14
        assert obs["achieved_goal"].dtype == obs["desired_goal"].dtype == np.float32
        np.testing.assert_array_equal(obs["achieved_goal"], obs["observation"][:2])
        np.testing.assert_array_equal(obs["desired_goal"], np.float32(env.GOAL))
        assert env.observation_space.contains(obs)
        assert env.action_space.low.tolist() == [-1.0, -0.25]
        assert env.action_space.high.tolist() == [1.0, 0.25]
        state = env.get_state()
        assert state.dtype == np.float64 and state.shape == (env.state_size,)
        qpos = state[1 : 1 + env.model.nq]
        np.testing.assert_allclose(obs["observation"][:3], qpos[:3].astype(np.float32))
    push = PointPush()
    obs, _ = push.reset(seed=0)
    np.testing.assert_array_equal(obs["observation"][3:9], [-8, 8, 1, 4, 20, 1])
    np.testing.assert_allclose(
        obs["observation"][9:], push.get_state()[1 + 7 : 1 + 7 + 3].astype(np.float32)
    )


def test_layouts_and_coverage_spec():
    umaze, push = UMaze(), PointPush()
    spec = umaze.coverage_spec()
    assert isinstance(spec, CoverageSpec)
    assert spec.bounds == (-2.0, 18.0, -2.0, 18.0) and spec.cell == 0.5
    assert spec.free.shape == (40, 40) and spec.free.sum() == 17 * 64
    assert spec.free[0, 0] and not spec.free[8, 8]  # (-2, -2) start cell; (2, 2) is wall (4, 4)
    spec = push.coverage_spec()
    assert spec.bounds == (-14.0, 14.0, -2.0, 26.0)
    assert spec.free.shape == (56, 56) and spec.free.sum() == 35 * 64
    i, j = int((-8 + 14) / 0.5), int((8 + 2) / 0.5)
    assert spec.free[i, j]  # block 1's starting cell counts as free
    assert len(umaze.layout.free) == 17 and len(push.layout.free) == 35
    # a segment on every wall face next to a free cell, block starting cells included
    faces = {(x, y) for x, y, *_ in push.walls.segments.tolist()}
    assert (-10.0 + 0.4, 8.0 - REACH) in faces  # wall (-12, 8), face towards block 1
    assert all(np.isclose(np.hypot(s[2] - s[0], s[3] - s[1]), 4.8) for s in push.walls.segments)


def test_config_and_construction():
    env = UMaze(max_steps=7)
    assert env.config.max_steps == 7 and env.max_steps == 7
    assert PointPush({"blocks": "original"}).config.blocks == "original"
    assert PointPush(PointPush.Config(max_steps=9), blocks="original").config.max_steps == 9
    with pytest.raises(ValidationError):
        UMaze(no_such_setting=1)
    with pytest.raises(ValidationError):
        PointPush(blocks="glass")
    for cls in (UMaze, PointPush):
        assert cls.__doc__.strip().splitlines()[0]
        assert cls.source
        for name, field in cls.Config.model_fields.items():
            assert field.description, name
    assert UMaze.reversible is True and PointPush.reversible is False
    assert env_capabilities(UMaze()) == {"goals", "model", "reversible", "coverage"}
    assert env_capabilities(PointPush()) == {"goals", "model", "coverage"}
    with pytest.raises(gymnasium.error.ResetNeeded):
        UMaze().step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError):
        UMaze(render_mode="human")


def test_reset_noise_within_bounds():
    for env in (UMaze(), PointPush()):
        nq, nv = env.model.nq, env.model.nv
        velocities = []
        for seed in range(200):
            env.reset(seed=seed)
            state = env.get_state()
            qpos, qvel = state[1 : 1 + nq], state[1 + nq : 1 + nq + nv]
            assert np.all(np.abs(qpos[:3]) <= 0.1)
            np.testing.assert_array_equal(qpos[3:], 0.0)  # blocks at their start
            np.testing.assert_array_equal(qvel[3:], 0.0)  # ... at rest
            velocities.append(qvel[:3])
        v = np.array(velocities)
        assert 0.07 < v.std() < 0.13 and abs(v.mean()) < 0.03
        first, _ = env.reset(seed=5)
        again, _ = env.reset(seed=5)
        np.testing.assert_array_equal(first["observation"], again["observation"])


# --------------------------------------------------------------------------- walls & blocks


@pytest.mark.parametrize("name", sorted(ENVS))
@PROPERTY
@given(actions=full_speed_actions(), seed=st.integers(0, 2**16))
def test_walls_never_entered(name, actions, seed):
    env = ENVS[name]()
    env.reset(seed=seed)
    run_checked(env, actions)


@pytest.mark.parametrize("name", sorted(ENVS))
@PROPERTY
@given(
    data=st.data(),
    heading=st.floats(-math.pi, math.pi),
    actions=full_speed_actions(),
)
def test_full_speed_from_anywhere(name, data, heading, actions):
    """Start at any free position, e.g. right at a wall face or corner, and drive into it."""
    env = ENVS[name]()
    env.reset(seed=0)
    cx, cy = data.draw(st.sampled_from(env.layout.free))
    # corners and faces of the cell are favoured: offsets near +-1.6
    edge = 1.6 - 2e-9
    offset = st.one_of(st.sampled_from([-edge, edge]), st.floats(-edge, edge))
    x, y = cx + data.draw(offset), cy + data.draw(offset)
    if not reachable(env, x, y):
        return
    env.set_state(placed(env, x, y, heading))
    check_invariants(env)
    run_checked(env, actions)


def test_long_random_rollouts():
    """Uniform random actions (a tenth of them out of range) for many steps in each env."""
    rng = np.random.default_rng(7)
    for name in sorted(ENVS):
        env = ENVS[name]()
        env.reset(seed=1)
        low, high = env.action_space.low * 1.1, env.action_space.high * 1.1
        for a in rng.uniform(low, high, size=(4000, 2)):
            _, _, terminated, truncated, _ = env.step(a.astype(np.float32))
            check_invariants(env)
            if terminated or truncated:
                env.reset()


@PROPERTY
@given(
    start=st.sampled_from([(-8.0, 3.0), (-8.0, 13.0), (4.0, 15.0), (1.0, 20.0), (7.0, 20.0)]),
    jitter=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.0, 1.0)),
    actions=full_speed_actions(),
    blocks=st.sampled_from(
        [
            None,
            [(-8.0, 12.5), (4.0, 20.0)],
            [(-6.0, 13.0), (-1.5, 13.3)],
            [(-5.0, 18.0), (4.0, 20.0)],
        ]
    ),
)
def test_solid_blocks_pushed_around(start, jitter, actions, blocks):
    """Full-speed moves next to the blocks (also with blocks moved next to each other)."""
    env = PointPush()
    env.reset(seed=0)
    x, y = start[0] + jitter[0], start[1] + jitter[1]
    centres = blocks or env.block_positions()
    env.set_state(placed(env, -2.0, 2.0, 0.0, blocks=blocks))
    if not reachable(env, x, y):
        return
    env.set_state(placed(env, x, y, heading_to(x, y, 0.0, *centres[0]), blocks=blocks))
    check_invariants(env)
    run_checked(env, actions)


def test_block_one_pushed_up_through_its_gap_at_full_speed():
    env = PointPush()
    env.reset(seed=0)
    drive(env, [(-8.0, 2.0)], tol=0.4)
    x, _ = robot_xy(env)
    assert abs(x + 8.0) < 0.5
    steps = drive(env, [(-8.0, 13.5)], speed=1.0, max_steps=60, tol=0.6)
    (b1x, b1y), (b2x, b2y) = env.block_positions()
    assert b1x == -8.0 and b1y >= 12.0, (b1x, b1y)  # block 1's bottom is above the gap (y = 10)
    assert (b2x, b2y) == (4.0, 20.0)
    assert robot_xy(env)[1] > 10.4 and steps < 60  # and the robot came through after it
    # block 1 is stuck against the wall row at y = 24 now: pushing on does not move it into it
    drive(env, [(-8.0, 25.0)], speed=1.0, max_steps=30)
    assert env.block_positions()[0][1] <= 20.0


def test_block_refuses_to_enter_wall_or_other_block():
    env = PointPush()
    env.reset(seed=0)
    # block 1 in the open row y = 12, 1 unit left of block 2 (moved there); push 1 towards 2
    env.set_state(placed(env, -12.0, 12.0, 0.0, blocks=[(-8.0, 12.0), (-3.0, 12.0)]))
    for _ in range(30):
        env.step(np.array([1.0, 0.0], dtype=np.float32))
        check_invariants(env)
    (b1x, b1y), (b2x, b2y) = env.block_positions()
    assert (b2x, b2y) == (-3.0, 12.0) and -8.0 < b1x <= -7.0 and b1y == 12.0
    # block 1 pushed left along y = 12 into the wall column at x = -16: stops short of it
    env.set_state(placed(env, -3.0, 12.0, math.pi, blocks=[(-9.0, 12.0), (4.0, 20.0)]))
    for _ in range(30):
        env.step(np.array([1.0, 0.0], dtype=np.float32))
        check_invariants(env)
    b1x, b1y = env.block_positions()[0]
    assert -12.0 <= b1x < -10.0 and b1y == 12.0


def test_original_blocks_are_passable():
    """mujoco-maze's blocks: a full-speed robot drives through block 1 and leaves it behind."""
    env = PointPush(blocks="original")
    env.reset(seed=0)
    drive(env, [(-8.0, 2.0)], tol=0.4)
    drive(env, [(-8.0, 20.0)], speed=1.0, max_steps=80, tol=0.6)
    assert robot_xy(env)[1] > 14.0
    assert env.block_positions()[0][1] < 12.0  # the block did not come along


# --------------------------------------------------------------------------- goal & reward


def test_reaching_the_goal_rewards_and_terminates():
    for env in (UMaze(max_steps=3), PointPush(max_steps=3)):
        env.reset(seed=0)
        gx, gy = env.GOAL
        env.set_state(placed(env, gx + 0.3, gy - 0.2, 0.0))
        obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        assert reward == 1.0 and terminated and not truncated and info["is_success"]
        assert env.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info)
        env.reset(seed=0)
        results = [env.step(np.zeros(2, dtype=np.float32)) for _ in range(3)]
        assert [r[1] for r in results] == [-0.001] * 3
        assert [r[2] for r in results] == [False] * 3
        assert [r[3] for r in results] == [False, False, True]  # truncated at max_steps
        assert not results[-1][4]["is_success"]


def test_goal_functions_are_vectorised_and_match_step():
    env = UMaze()
    rng = np.random.default_rng(0)
    achieved = rng.uniform(-1.0, 1.0, size=(4, 5, 2)).astype(np.float32) + np.float32([0, 16])
    desired = np.broadcast_to(np.float32([0, 16]), achieved.shape)
    rewards = env.compute_reward(achieved, desired, None)
    done = env.compute_terminated(achieved, desired, None)
    assert rewards.shape == done.shape == (4, 5)
    dist = np.linalg.norm(achieved.astype(np.float64) - desired, axis=-1)
    np.testing.assert_array_equal(done, dist <= 0.6)
    np.testing.assert_array_equal(rewards, np.where(dist <= 0.6, 1.0, -0.001).astype(np.float32))
    assert env.compute_truncated(achieved, desired, None).shape == (4, 5)
    # the step's reward is compute_reward on the observation it returns
    env.reset(seed=0)
    for _ in range(3):
        for radius in (0.59, 0.6, 0.61):
            env.set_state(placed(env, radius, 16.0 + 1e-7, 0.0))
            obs, reward, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
            assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
            assert terminated == env.compute_terminated(
                obs["achieved_goal"], obs["desired_goal"], info
            )


# --------------------------------------------------------------------------- model access


def random_options(env, rng, count: int, length: int):
    """Saved states from a running episode and the options (action sequences) taken there."""
    cases = []
    env.reset(seed=int(rng.integers(1 << 16)))
    for _ in range(count):
        for a in rng.uniform(-1.2, 1.2, size=(int(rng.integers(0, 40)), 2)):
            env.step(a.astype(np.float32))
        start = env.get_state()
        actions = rng.uniform(-1.1, 1.1, size=(length, 2)) * [1.0, 0.3]
        actions[rng.random(length) < 0.5, 0] = 1.0  # full speed: plenty of wall contacts
        actions = actions.astype(np.float32)
        states, goals = [], []
        for a in actions:
            obs, *_ = env.step(a)
            states.append(env.get_state())
            goals.append(obs["achieved_goal"])
        cases.append((start, actions, np.array(states), np.array(goals)))
    return cases


@pytest.mark.parametrize("name", sorted(ENVS))
def test_replayed_option_reproduces_the_trajectory_exactly(name):
    env = ENVS[name](max_steps=10**6)  # one long episode
    rng = np.random.default_rng(11)
    cases = random_options(env, rng, count=40, length=25)
    sim_rng = np.random.default_rng(0)
    for start, actions, states, goals in cases:
        state = start[None]
        replayed, replayed_goals = [], []
        for a in actions:
            state, goal = env.simulate(state, a[None], sim_rng)
            replayed.append(state[0])
            replayed_goals.append(goal[0])
        assert np.array_equal(np.array(replayed), states)
        assert np.array_equal(np.array(replayed_goals).astype(np.float32), goals)
    # the batch form: every option's first step at once
    starts = np.array([c[0] for c in cases])
    firsts = np.array([c[1][0] for c in cases])
    batch, batch_goals = env.simulate(starts, firsts, sim_rng)
    assert batch.shape == starts.shape and batch_goals.shape == (len(cases), 2)
    assert np.array_equal(batch, np.array([c[2][0] for c in cases]))
    # and set_state + step replays it as well
    start, actions, states, _ = cases[-1]
    env.set_state(start)
    for a, expected in zip(actions, states, strict=True):
        env.step(a)
        assert np.array_equal(env.get_state(), expected)


@pytest.mark.parametrize("name", sorted(ENVS))
def test_one_state_simulates_as_in_a_batch_out_of_box_actions_clipped(name):
    """The tree search simulates one node at a time (its own fast path): the same numbers as
    the batch form, actions outside the box clipped alike, NaN refused."""
    env = ENVS[name]()
    env.reset(seed=3)
    rng = np.random.default_rng(8)
    state = env.get_state()[None]
    for _ in range(200):
        action = rng.uniform(-2.0, 2.0, size=(1, 2)).astype(np.float32)
        one, one_goal = env.simulate(state, action, rng)
        two, two_goals = env.simulate(np.repeat(state, 2, 0), np.repeat(action, 2, 0), rng)
        assert one.shape == state.shape and one_goal.shape == (1, 2)
        assert np.array_equal(one[0], two[1]) and np.array_equal(one_goal[0], two_goals[1])
        state = one
    with pytest.raises(ValueError, match="NaN"):
        env.simulate(state, np.array([[np.nan, 0.0]]), rng)


@pytest.mark.parametrize(("blocks", "speed"), [("solid", 1.0), ("original", 0.1)])
def test_replayed_pushes_are_exact(blocks, speed):
    """Options that push block 1 (kinematically, or through MuJoCo contacts) replay exactly."""
    env = PointPush(blocks=blocks)
    env.reset(seed=0)
    rng = np.random.default_rng(5)
    env.set_state(placed(env, -8.0, 4.6, math.pi / 2))
    for _ in range(3):
        start = env.get_state()
        actions = np.stack([np.full(25, speed), rng.uniform(-0.03, 0.03, 25)], axis=1)
        actions = actions.astype(np.float32)
        states = []
        for a in actions:
            env.step(a)
            states.append(env.get_state())
        state = start[None]
        for a, expected in zip(actions, states, strict=True):
            state, _ = env.simulate(state, a[None], rng)
            assert np.array_equal(state[0], expected)
    assert env.block_positions()[0][1] > 8.5  # block 1 was pushed


@pytest.mark.parametrize("name", sorted(ENVS))
def test_simulate_does_not_disturb_the_episode(name):
    env, twin = ENVS[name](), ENVS[name]()
    env.reset(seed=4)
    twin.reset(seed=4)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, size=(60, 2)).astype(np.float32)
    others = rng.uniform(-1, 1, size=(8, 2))
    for k, a in enumerate(actions):
        if k % 10 == 0:
            before = env.get_state()
            states = np.repeat(before[None], 8, axis=0)
            states[:, 1] += rng.uniform(-0.5, 0.5, size=8)
            env.simulate(states, others, rng)
            assert np.array_equal(env.get_state(), before)
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = twin.step(a)
        assert np.array_equal(env.get_state(), twin.get_state())
        assert np.array_equal(o1["observation"], o2["observation"]) and r1 == r2


def test_state_covers_pushed_blocks():
    env = PointPush()
    env.reset(seed=0)
    drive(env, [(-8.0, 2.0), (-8.0, 12.0)], speed=1.0, max_steps=120)
    moved = env.get_state()
    blocks = env.block_positions()
    assert blocks[0][1] > 8.0
    env.reset(seed=0)
    assert env.block_positions()[0] == (-8.0, 8.0)
    env.set_state(moved)
    assert env.block_positions() == blocks
    obs = env.observe()["observation"]
    np.testing.assert_array_equal(obs[3:5], np.float32(blocks[0]))
    np.testing.assert_array_equal(obs[6:8], np.float32(blocks[1]))
    with pytest.raises(ValueError):
        env.set_state(moved[:-1])


# --------------------------------------------------------------------------- gymnasium


INFINITE_BOUNDS = "ignore:.*(infinity|different from the unwrapped|alternative render)"
"""check_env's warnings about the unbounded observation boxes (velocities and the heading have
no hard bound) and about checking a wrapped env; they are not failures."""


@pytest.mark.filterwarnings(INFINITE_BOUNDS)
@pytest.mark.parametrize(
    "make",
    [
        UMaze,
        PointPush,
        lambda: PointPush(blocks="original"),
        lambda: UMaze(render_mode="rgb_array"),
    ],
)
def test_check_env_direct(make):
    check_env(make())


@pytest.mark.filterwarnings(INFINITE_BOUNDS)
@pytest.mark.parametrize("env_id", ["etgl/UMaze-v0", "etgl/PointPush-v0"])
def test_check_env_via_gymnasium_make(env_id):
    env = gymnasium.make(f"etgl_plugins.envs:{env_id}")
    check_env(env)
    check_env(env.unwrapped)
    check_env(gymnasium.make(f"etgl_plugins.envs:{env_id}", render_mode="rgb_array").unwrapped)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    env.close()


def test_gymnasium_make_passes_overrides_and_renders():
    env = gymnasium.make("etgl_plugins.envs:etgl/PointPush-v0", blocks="original", max_steps=5)
    assert env.unwrapped.config.blocks == "original" and env.unwrapped.max_steps == 5
    env = UMaze(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert UMaze().render() is None


def test_plot_layout_draws():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for env in (UMaze(), PointPush()):
        env.reset(seed=0)
        fig, ax = plt.subplots()
        env.plot_layout(ax)
        assert len(ax.patches) + len(ax.collections) >= 2
        plt.close(fig)
