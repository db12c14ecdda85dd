"""The Gymnasium adapter (``--env gym:ID``) on Gymnasium-Robotics' PointMaze_UMaze-v3."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import tomllib
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from typer.testing import CliRunner

from etgl_cli.build import env_horizon
from etgl_cli.cli import app
from etgl_cli.errors import UserError
from etgl_cli.protocols import GoalEnv, ModelAccess, env_capabilities

pytest.importorskip("gymnasium_robotics")

from etgl_plugins.envs.gym_adapter.env import GymGoalEnv
from etgl_plugins.envs.gym_adapter.goals import Vectorised, how_called

ENV_ID = "PointMaze_UMaze-v3"
runner = CliRunner()


def make(**overrides):
    return GymGoalEnv(env_id=ENV_ID, **overrides)


def invoke(*args: str):
    return runner.invoke(app, list(args))


# --------------------------------------------------------------------------- gymnasium API


@pytest.mark.filterwarnings("ignore:.*(infinity|not having a spec)")
def test_passes_the_gymnasium_env_checker_and_is_not_a_wrapper():
    env = make()
    check_env(env)
    assert not isinstance(env, gymnasium.Wrapper) and env.unwrapped is env
    assert isinstance(env, GoalEnv) and isinstance(env, ModelAccess)
    assert env_capabilities(env) == frozenset({"goals", "model"})
    assert env.reversible is False
    assert env_horizon(env) == env.max_episode_steps == 300
    space = env.observation_space
    assert isinstance(space, spaces.Dict)
    assert space["observation"].shape == (4,) and space["desired_goal"].shape == (2,)
    env.close()


def test_seeded_resets_repeat_and_success_is_reported():
    a, b = make(), make()
    obs_a, info_a = a.reset(seed=3)
    obs_b, _ = b.reset(seed=3)
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
    assert info_a["is_success"] is False
    # The env's generator is the inner env's: restoring it repeats the next reset (checkpoints).
    assert a.np_random is a._env.unwrapped.np_random
    saved = a.np_random.bit_generator.state
    first, _ = a.reset()
    a.np_random.bit_generator.state = saved
    again, _ = a.reset()
    np.testing.assert_array_equal(first["desired_goal"], again["desired_goal"])
    # Put the ball on the goal: the maze's info["success"] becomes is_success.
    a.reset(seed=0)
    state = a.get_state()
    qpos = slice(1, 3)  # mjSTATE_INTEGRATION starts with time, then qpos
    state[qpos] = a._env.unwrapped.goal
    state[3:5] = 0.0  # at rest
    a.set_state(state)
    _, reward, terminated, truncated, info = a.step(np.zeros(2, np.float32))
    assert info["is_success"] is True and info["success"] is True and reward == 1.0
    assert terminated is False and truncated is False  # continuing task by default


def test_step_before_reset_is_refused():
    env = make()
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.get_state()


def test_settings_reach_gymnasium_make():
    env = make(kwargs={"continuing_task": False}, max_episode_steps=40)
    assert env.max_episode_steps == 40 == env_horizon(env)
    assert env._env.unwrapped.continuing_task is False
    env.reset(seed=0)
    steps = 0
    truncated = terminated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        steps += 1
    assert truncated and steps == 40


# --------------------------------------------------------------------------- goal functions


def _row_loop(fn, achieved, desired):
    flat_a = achieved.reshape(-1, achieved.shape[-1])
    flat_d = desired.reshape(-1, desired.shape[-1])
    return np.array([fn(x, y, None) for x, y in zip(flat_a, flat_d, strict=True)]).reshape(
        achieved.shape[:-1]
    )


@pytest.mark.parametrize("path", ["as probed", "row loop"])
@pytest.mark.parametrize("continuing", [True, False])
@pytest.mark.parametrize("shape", [(64, 2), (16, 7, 2)])
def test_goal_functions_broadcast_like_a_row_loop(path, continuing, shape):
    env = make(kwargs={"continuing_task": continuing})
    inner = env._env.unwrapped
    # The maze's compute_terminated is row-only; the probe picked the checked rewrite.
    assert env.vectorised == {"compute_reward": "direct", "compute_terminated": "rewrite"}
    if path == "row loop":
        env._reward_fn.direct = env._terminated_fn.direct = False
    rng = np.random.default_rng(1)
    desired = rng.uniform(-1.5, 1.5, size=shape)
    achieved = desired + rng.normal(0.0, 0.4, size=shape)  # about half within 0.45
    reward = env.compute_reward(achieved, desired, None)
    terminated = env.compute_terminated(achieved, desired, None)
    assert reward.shape == terminated.shape == shape[:-1] and terminated.dtype == bool
    np.testing.assert_allclose(reward, _row_loop(inner.compute_reward, achieved, desired))
    expected = _row_loop(inner.compute_terminated, achieved, desired).astype(bool)
    np.testing.assert_array_equal(terminated, expected)
    if not continuing:
        assert 0 < terminated.sum() < terminated.size
        # The inner function is not vectorised: on a batch it gives one (wrong) bool.
        assert np.ndim(inner.compute_terminated(achieved, desired, None)) == 0


def test_vectorisation_is_detected_once_by_a_probe():
    goal = np.array([0.5, -0.5])

    def vectorised(a, d, info):
        return np.linalg.norm(a - d, axis=-1) <= 0.45

    def scalar_only(a, d, info):
        return bool(np.linalg.norm(a - d) <= 0.45)

    def fails_on_batches(a, d, info):
        if np.ndim(a) > 1:
            raise ValueError("one goal at a time")
        return float(np.linalg.norm(a - d) <= 0.45)

    def wrong_rewrite(a, d, info):
        return np.linalg.norm(a - d, axis=-1) <= 0.5

    cases = [
        (vectorised, None, np.bool_, "direct"),
        (scalar_only, None, np.bool_, "row loop"),
        (fails_on_batches, None, np.float64, "row loop"),
        (scalar_only, vectorised, np.bool_, "rewrite"),
        (scalar_only, wrong_rewrite, np.bool_, "row loop"),  # the probe catches it
    ]
    for fn, rewrite, dtype, how in cases:
        wrapped = Vectorised(fn, dtype, rewrite)
        wrapped.probe(goal, "gym:test", fn.__name__)
        assert how_called(wrapped) == how, (fn.__name__, how)
        a = goal + np.random.default_rng(0).normal(0, 0.4, size=(5, 3, 2))
        d = np.broadcast_to(goal, a.shape)
        out = wrapped(a, d, None)
        assert out.shape == (5, 3) and out.dtype == dtype
        np.testing.assert_array_equal(out, vectorised(a, d, None).astype(dtype))


# --------------------------------------------------------------------------- model access


def test_simulate_from_saved_states_reproduces_real_steps_exactly():
    env = make()
    env.reset(seed=7)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1.0, 1.0, size=(60, 2)).astype(np.float32)
    actions[::7] *= 3.0  # out of the box: clipped alike
    states, goals = [env.get_state()], []
    for action in actions:
        obs, *_ = env.step(action)
        states.append(env.get_state())
        goals.append(obs["achieved_goal"])
    states, goals = np.array(states), np.array(goals)
    # Replayed one step at a time from the first state (the tree search's chains) ...
    state = states[:1]
    for t, action in enumerate(actions):
        state, goal = env.simulate(state, action[None], np.random.default_rng())
        np.testing.assert_array_equal(state[0], states[t + 1])
        np.testing.assert_array_equal(goal[0], goals[t])
    # ... and as one batch of rows from different times.
    nxt, batch_goals = env.simulate(states[:-1], actions, np.random.default_rng())
    np.testing.assert_array_equal(nxt, states[1:])
    np.testing.assert_array_equal(batch_goals, goals)


def test_simulate_mirrors_the_point_velocity_clip():
    env = make()
    env.reset(seed=1)
    state = env.get_state()
    state[3:5] = [8.0, -7.0]  # qvel beyond PointEnv's +-5 clip
    env.set_state(state)
    action = np.array([0.5, 0.5], np.float32)
    nxt, _ = env.simulate(state[None], action[None], np.random.default_rng())
    env.step(action)
    np.testing.assert_array_equal(nxt[0], env.get_state())


def test_simulate_does_not_disturb_the_running_episode():
    env, twin = make(), make()
    env.reset(seed=11)
    twin.reset(seed=11)
    rng = np.random.default_rng(5)
    for step in range(30):
        before = env.get_state()
        others = np.tile(before, (16, 1))
        others[:, 1:5] += rng.normal(0, 0.3, size=(16, 4))  # qpos, qvel elsewhere
        env.simulate(others, rng.uniform(-1, 1, size=(16, 2)), rng)
        np.testing.assert_array_equal(env.get_state(), before)
        action = rng.uniform(-1, 1, size=2).astype(np.float32)
        obs, reward, *_ = env.step(action)
        twin_obs, twin_reward, *_ = twin.step(action)
        np.testing.assert_array_equal(obs["observation"], twin_obs["observation"], str(step))
        assert reward == twin_reward


def test_goal_indices_can_be_given_and_are_checked():
    env = make(goal_from_qpos=[0, 1])
    assert isinstance(env, ModelAccess)
    with pytest.raises(UserError, match="goal_from_qpos"):
        make(goal_from_qpos=[1, 0])
    with pytest.raises(UserError, match="must hold 2 indices"):
        make(goal_from_qpos=[0])


def test_an_env_without_mujoco_data_has_no_model_access():
    env = GymGoalEnv(env_id="etgl/WallMaze-v0")  # etgl's own, through gymnasium.make
    assert env_capabilities(env) == frozenset({"goals"})
    assert not isinstance(env, ModelAccess)
    assert not any(hasattr(env, name) for name in ("get_state", "set_state", "simulate"))
    assert "no MuJoCo" in env.model_access_note
    assert env.max_episode_steps == 100  # the env's own max_steps: no TimeLimit needed


# --------------------------------------------------------------------------- errors


class _DiscreteGoalEnv(gymnasium.Env):
    def __init__(self):
        box = spaces.Box(-1.0, 1.0, shape=(2,))
        self.observation_space = spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = spaces.Discrete(4)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        zero = np.zeros(2, np.float32)
        return {"observation": zero, "achieved_goal": zero, "desired_goal": zero}, {}

    def compute_reward(self, achieved, desired, info):
        return -np.linalg.norm(np.asarray(achieved) - desired, axis=-1)


class _BoxGoalEnv(_DiscreteGoalEnv):
    def __init__(self):
        super().__init__()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,))


def test_unfit_envs_are_user_errors_naming_what_works():
    gymnasium.register("etgl-test/Discrete-v0", entry_point=_DiscreteGoalEnv, max_episode_steps=5)
    gymnasium.register("etgl-test/NoLimit-v0", entry_point=_BoxGoalEnv)
    with pytest.raises(UserError, match="Discrete action space; DDPG needs a continuous Box"):
        GymGoalEnv(env_id="etgl-test/Discrete-v0")
    with pytest.raises(UserError, match=r"no time limit.*max_episode_steps"):
        GymGoalEnv(env_id="etgl-test/NoLimit-v0")
    fine = GymGoalEnv(env_id="etgl-test/NoLimit-v0", max_episode_steps=9)
    assert fine.max_episode_steps == 9 and "model" not in env_capabilities(fine)
    with pytest.raises(UserError, match="Did you mean 'PointMaze_UMaze-v3'"):
        GymGoalEnv(env_id="PointMaze_UMaz-v3")
    with pytest.raises(UserError, match="Did you mean 'PointMaze_UMaze-v3'"):
        GymGoalEnv(env_id="pointmaze_umaze-v3")  # another case: named as registered
    with pytest.raises(UserError, match="no environment 'NoSuchEnv-v0'") as far:
        GymGoalEnv(env_id="NoSuchEnv-v0")
    assert "Did you mean" not in str(far.value)  # nothing close: no far-fetched guess
    with pytest.raises(UserError, match="needs an id"):
        GymGoalEnv()
    with pytest.raises(UserError, match="rejected its arguments"):
        make(kwargs={"no_such_argument": 1})


def test_a_missing_gymnasium_robotics_is_named(monkeypatch):
    monkeypatch.setitem(sys.modules, "gymnasium_robotics", None)  # import fails
    with pytest.raises(UserError, match=r"pip install -e '\.\[robotics\]'"):
        GymGoalEnv(env_id="PointMaze_NoSuchMaze-v3")


# --------------------------------------------------------------------------- the CLI


def test_train_on_a_gymnasium_env_writes_metrics(tmp_path):
    out = tmp_path / "run"
    result = invoke(
        "train",
        "--env",
        f"gym:{ENV_ID}",
        "--frames",
        "700",
        "--set",
        "schedule.warmup=300",
        "--eval-every",
        "700",
        "--set",
        "schedule.eval_episodes=1",
        "--set",
        "schedule.updates_per_episode=2",
        "--set",
        "buffer.beta_capacity=5000",
        "--quiet",
        "--out",
        str(out),
    )
    assert result.exit_code == 0, result.output
    with (out / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows and int(rows[-1]["frames"]) >= 700 and int(rows[-1]["updates"]) > 0
    config = tomllib.loads((out / "config.toml").read_text())
    assert config["env"]["name"] == f"gym:{ENV_ID}"


@pytest.mark.parametrize(
    ("env", "needles"),
    [
        ("gym:NoSuchEnv-v0", ["Gymnasium has no environment 'NoSuchEnv-v0'"]),
        ("gym:CartPole-v1", ["Box observation space", "achieved_goal, desired_goal"]),
    ],
)
def test_unfit_gym_ids_exit_2_without_a_traceback(env, needles):
    result = invoke("train", "--env", env, "--frames", "10", "--quiet")
    assert result.exit_code == 2, result.output
    for needle in needles:
        assert needle in result.output
    assert "Traceback" not in result.output


def _mujoco_major() -> int:
    from importlib import metadata

    return int(metadata.version("mujoco").split(".")[0])


@pytest.mark.skipif(_mujoco_major() < 4, reason="Fetch runs under MuJoCo 3 (.venv-metaworld)")
def test_fetch_under_mujoco_4_points_to_the_metaworld_venv():
    """Gymnasium-Robotics' Fetch fails inside its own code under MuJoCo 4 (an AssertionError in
    set_joint_qpos): the paragraph says where it runs, as the Meta-World one does."""
    result = invoke("train", "--env", "gym:FetchPush-v4", "--frames", "10", "--quiet")
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert "AssertionError" in text and "Traceback" not in text
    for needle in (".venv-metaworld", "make setup-metaworld", "MuJoCo 3.3.0", "gym:FetchPush-v4"):
        assert needle in text, needle
    # Any other env that fails keeps the general advice.
    from etgl_plugins.envs.gym_adapter.making import _robot_env_advice

    assert _robot_env_advice(ENV_ID) == ""


def test_print_config_with_her_on_a_gymnasium_env():
    result = invoke(
        "train",
        "--env",
        f"gym:{ENV_ID}",
        "--set",
        "relabel.name=her",
        "--set",
        "env.kwargs.continuing_task=false",
        "--print-config",
    )
    assert result.exit_code == 0, result.output
    data = tomllib.loads(result.stdout)
    assert data["relabel"]["name"] == "her"
    assert data["env"] == {
        "name": f"gym:{ENV_ID}",
        "kwargs": {"continuing_task": False},
        "success_key": "is_success",
        "end_at_success": False,  # the env's own episodes (only the Fetch presets set it)
    }


def test_making_the_env_leaves_nothing_in_the_temp_folder():
    # Gymnasium-Robotics writes each maze's model XML beside a TemporaryDirectory and never
    # deletes it; the adapter builds inside a folder of its own, removed once the model loads.
    import tempfile
    from pathlib import Path

    system, setting = Path(tempfile.gettempdir()), tempfile.tempdir
    before = set(system.glob("*maze*.xml"))
    env = make()
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    assert set(system.glob("*maze*.xml")) == before
    assert tempfile.tempdir == setting  # the module's setting is back as it was


def test_a_gym_env_is_recorded_through_its_own_rgb_array_render(tmp_path: Path) -> None:
    import imageio.v2 as imageio

    import etgl_cli as etgl
    from conftest import offscreen_gl_missing
    from etgl_cli.cli import app

    if why := offscreen_gl_missing():
        pytest.skip(f"Gymnasium-Robotics' MuJoCo renderer cannot render offscreen here: {why}")
    sets = ["env.kwargs.max_episode_steps=20", "schedule.warmup=40", "schedule.eval_every=60"]
    sets += ["schedule.eval_episodes=1", "schedule.updates_per_episode=1"]
    config = etgl.make_config(env=f"gym:{ENV_ID}", preset="ddpg", frames=60, sets=sets)
    etgl.train(config, tmp_path / "run")
    path = tmp_path / "agent.mp4"
    args = ["evaluate", str(tmp_path / "run"), "--episodes", "1", "--video", str(path)]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "ev")])
    assert result.exit_code == 0, result.output
    frames = [frame for frame in imageio.get_reader(path)]  # not list(): its len() is inf
    assert len(frames) == 21 and frames[0].shape == (480, 480, 3)  # the reset and 20 steps
