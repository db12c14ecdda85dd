"""Meta-World tasks (``--env metaworld:TASK``) and Fetch (``gym:FetchPush-v4``).

Both need MuJoCo 3.3.0 (metaworld pins it), so they run in ``.venv-metaworld``: ``make test``
runs this file there with ``ETGL_REQUIRE_METAWORLD=1``, under which a missing package fails
instead of skipping. In ``.venv`` (MuJoCo 4.1) the file skips.
"""

from __future__ import annotations

import csv
import importlib.util
import os
from collections import Counter

import gymnasium
import numpy as np
import pytest
from typer.testing import CliRunner

from etgl_cli.cli import app
from etgl_cli.errors import UserError
from etgl_cli.protocols import GoalEnv, ModelAccess, env_capabilities

if importlib.util.find_spec("metaworld") is None:
    if os.environ.get("ETGL_REQUIRE_METAWORLD") == "1":
        raise RuntimeError("ETGL_REQUIRE_METAWORLD=1 but metaworld is not installed here")
    pytest.skip("metaworld is not installed (make setup-metaworld)", allow_module_level=True)

import metaworld

from etgl_plugins.envs.metaworld_rules import SUCCESS_RULES, UNSUPPORTED
from etgl_plugins.envs.metaworld_tasks import MetaWorldTask

AUTHORS_TASKS = ("button-press-v3", "soccer-v3", "window-open-v3")
runner = CliRunner()


def make(task: str = "button-press-v3", **overrides) -> MetaWorldTask:
    return MetaWorldTask(env_id=task, **overrides)


def inner_task(task: str, seed: int = 0):
    return metaworld.ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{task}-goal-observable"](seed=seed)


# --------------------------------------------------------------------------- the catalogue


def test_every_v3_task_has_a_rule_or_a_stated_reason():
    tasks = {
        k.removesuffix("-goal-observable") for k in metaworld.ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE
    }
    assert len(tasks) == 50
    assert set(SUCCESS_RULES) | set(UNSUPPORTED) == tasks
    assert not set(SUCCESS_RULES) & set(UNSUPPORTED)
    assert set(AUTHORS_TASKS) <= set(SUCCESS_RULES)


@pytest.mark.filterwarnings("ignore:Constant.*may be too high")
@pytest.mark.parametrize("task", sorted(SUCCESS_RULES))
def test_each_rule_gives_the_task_s_own_success_flag_along_its_scripted_policy(task):
    """The rule on (achieved, target) of each step equals the ``success`` the task reports,
    along Meta-World's scripted policy for the task (which succeeds) with noise on its
    actions, and the episode ends at the first success."""
    from metaworld.policies import ENV_POLICY_MAP

    env = make(task)
    assert isinstance(env, ModelAccess), env.model_access_note  # simulate replays it exactly
    policy = ENV_POLICY_MAP[task]()
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=0)
    agree = steps = 0
    for _ in range(env.max_episode_steps):
        flat = np.concatenate([obs["observation"], obs["desired_goal"]])
        action = np.clip(policy.get_action(flat) + rng.normal(0.0, 0.1, 4), -1, 1)
        obs, _, terminated, truncated, info = env.step(action)
        rule = bool(env.compute_terminated(obs["achieved_goal"], obs["desired_goal"], None))
        agree += rule == bool(info["success"])
        steps += 1
        if terminated or truncated:
            break
    env.close()
    assert agree == steps, f"{task}: the rule agreed on {agree} of {steps} steps"
    assert terminated and info["is_success"], f"{task}: the scripted policy never succeeded"


@pytest.mark.filterwarnings("ignore:Constant.*may be too high")
def test_episodes_can_run_past_success_as_the_authors_baselines_did():
    """end_at_success = false: Meta-World's own episode (never terminated, truncated at 500),
    10 for every step at success; the goal test of relabelled goals then never ends one
    either, and the evaluation still ends at the first success (their callback)."""
    from types import SimpleNamespace

    from metaworld.policies import ENV_POLICY_MAP

    from etgl_cli.evaluation import evaluate

    env = make("window-open-v3", end_at_success=False)
    policy = ENV_POLICY_MAP["window-open-v3"]()
    obs, _ = env.reset(seed=0)
    rewards, successes, first = [], [], None
    for step in range(1, env.max_episode_steps + 1):
        obs, reward, terminated, truncated, info = env.step(
            policy.get_action(np.concatenate([obs["observation"], obs["desired_goal"]]))
        )
        rewards.append(reward)
        successes.append(info["is_success"])
        if info["is_success"] and first is None:
            first = step
            assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], None) == 10.0
            assert not env.compute_terminated(obs["achieved_goal"], obs["desired_goal"], None)
        assert not terminated
        if truncated:
            break
    assert first is not None and first < 500, "the scripted policy never opened the window"
    assert step == 500 and truncated  # ran on past its first success to the time limit
    assert rewards == [10.0 if s else -0.001 for s in successes]
    assert sum(successes) > 1

    def scripted(o):
        return policy.get_action(np.concatenate([o["observation"], o["desired_goal"]]))

    comps = SimpleNamespace(eval_env=env, algo=SimpleNamespace(policy=lambda: scripted))
    success, _, steps = evaluate(comps, 2, seed=0)
    assert success == 1.0 and steps == 2 * first  # each evaluation ended at its first success
    with pytest.raises(UserError, match="end_at_success"):  # a tree stop that could not fire
        from etgl_cli import config as cfg
        from etgl_cli.build import build_components

        build_components(
            cfg.resolve(
                flag_data={
                    "preset": "etgl-model",
                    "env": {"name": "metaworld:window-open-v3", "end_at_success": False},
                }
            )
        )


@pytest.mark.parametrize("task", sorted(UNSUPPORTED)[:1])
def test_a_task_without_a_distance_rule_is_refused_with_its_reason(task):
    with pytest.raises(UserError, match=task) as info:
        make(task)
    assert UNSUPPORTED[task][:30] in str(info.value)


def test_unknown_tasks_get_a_near_match():
    with pytest.raises(UserError, match="Did you mean 'button-press-v3'"):
        make("button-pres-v3")
    with pytest.raises(UserError, match="metaworld:TASK"):
        make("")


# --------------------------------------------------------------------------- the goal env


def test_goal_dict_observations_and_the_authors_rewards():
    env = make(max_episode_steps=100)
    assert isinstance(env, GoalEnv) and isinstance(env, ModelAccess)
    assert env_capabilities(env) >= {"goals", "model"}
    obs, info = env.reset(seed=0)
    assert info == {"is_success": False}
    assert obs["observation"].shape == (36,) and obs["desired_goal"].shape == (3,)
    inner = env._env
    np.testing.assert_array_equal(obs["desired_goal"], inner._target_pos)
    np.testing.assert_array_equal(obs["achieved_goal"], inner._get_pos_objects()[:3])
    # reset: the previous frame is the current one
    np.testing.assert_array_equal(obs["observation"][:18], obs["observation"][18:36])
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(np.zeros(4))
        steps += 1
        assert reward == (10.0 if info["is_success"] else -0.001)
        if terminated or truncated:
            break
    assert truncated and steps == 100  # standing still never presses the button
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(4))  # after the end (Meta-World's own step would move the arm first)
    with pytest.raises(gymnasium.error.ResetNeeded):
        make().step(np.zeros(4))  # before any reset
    assert (
        env.get_state().shape
        == env.simulate(env.get_state()[None], np.zeros((1, 4)), None)[0][0].shape
    )


def test_compute_reward_broadcasts_the_button_press_rule_by_hand():
    """button-press-v3: success when |button y - target y| <= 0.02 (x and z do not count)."""
    env = make()
    rule = env.rule
    assert (rule.point, rule.axes, rule.threshold) == ("object", (1,), 0.02)
    target = np.array([0.0, 0.78, 0.115])
    achieved = np.array(
        [
            [[0.0, 0.78, 0.115], [0.3, 0.799, -0.2]],  # at the target; 0.019 off in y
            [[0.0, 0.801, 0.115], [0.0, 0.70, 0.115]],  # 0.021 off; 0.08 off
        ]
    )
    np.testing.assert_array_equal(
        env.compute_terminated(achieved, target, None), [[True, True], [False, False]]
    )
    np.testing.assert_allclose(
        env.compute_reward(achieved, target, None), [[10.0, 10.0], [-0.001, -0.001]]
    )
    assert env.compute_reward(achieved, target, None).shape == (2, 2)


def test_fixed_placements_are_shared_by_training_and_evaluation_envs():
    a, b = make(), make()
    goals_a = [a.reset(seed=s)[0]["desired_goal"] for s in (0, 1, 2)]
    goals_b = [b.reset(seed=7)[0]["desired_goal"]]
    for goal in goals_a[1:] + goals_b:
        np.testing.assert_array_equal(goal, goals_a[0])
    other = make(task_seed=5).reset(seed=0)[0]["desired_goal"]
    assert not np.array_equal(other, goals_a[0])


def test_per_episode_placements_follow_the_reset_seed():
    a, b = make(goals="per-episode"), make(goals="per-episode")
    first_a = [a.reset(seed=3)[0]["desired_goal"]] + [a.reset()[0]["desired_goal"] for _ in "ab"]
    first_b = [b.reset(seed=3)[0]["desired_goal"]] + [b.reset()[0]["desired_goal"] for _ in "ab"]
    np.testing.assert_array_equal(np.array(first_a), np.array(first_b))
    assert len({tuple(g) for g in first_a}) == 3


# --------------------------------------------------------------------------- the model


@pytest.mark.parametrize("task", AUTHORS_TASKS)
def test_simulate_replays_the_task_s_own_steps_exactly(task):
    env = make(task)
    env.reset(seed=2)
    rng = np.random.default_rng(4)
    state = env.get_state()
    for _ in range(40):
        action = rng.uniform(-1, 1, 4)
        nxt, goal = env.simulate(state[None], action[None], rng)
        obs, *_ = env.step(action)
        state = env.get_state()
        np.testing.assert_array_equal(nxt[0], state)
        np.testing.assert_array_equal(goal[0], obs["achieved_goal"])
    # a batch of rows is the rows one by one, and the running episode is untouched
    states = np.stack([state, state])
    actions = rng.uniform(-1, 1, (2, 4))
    batch, _ = env.simulate(states, actions, rng)
    for i in range(2):
        np.testing.assert_array_equal(
            batch[i], env.simulate(state[None], actions[i : i + 1], rng)[0][0]
        )
    np.testing.assert_array_equal(env.get_state(), state)


@pytest.mark.parametrize("task", ["button-press-v3", "push-v3"])
def test_a_checkpointed_state_resumes_a_running_episode_exactly_in_a_fresh_env(task):
    """push-v3's reset reads the object's height into the target: rebuilding another
    placement takes Meta-World's whole reset, not reset_model alone."""
    env = make(task, goals="per-episode")
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(15):
        env.step(rng.uniform(-1, 1, 4))
    saved = env.get_state()
    actions = rng.uniform(-1, 1, (30, 4))
    expected = [env.step(a) for a in actions]
    fresh = make(task, goals="per-episode")
    fresh.reset(seed=9)  # another placement: set_state must rebuild the saved one
    fresh.set_state(saved)
    for a, (obs, reward, terminated, truncated, _) in zip(actions, expected, strict=True):
        got = fresh.step(a)
        for key in obs:
            np.testing.assert_array_equal(got[0][key], obs[key])
        assert got[1:4] == (reward, terminated, truncated)


def test_the_density_point_is_the_hand_as_the_authors_code_counts_it():
    """The ETGL presets count the hand for phi (explorer.density_on = model): the object an
    achieved goal follows stays put until touched, so its counts would see no novelty."""
    from etgl_cli import config as cfg

    config = cfg.resolve(
        flag_data={"preset": "etgl-model", "env": {"name": "metaworld:button-press-v3"}}
    )
    assert config.explorer["density_on"] == "model"
    env = make()
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(env.density_points(env.get_state())[0], obs["observation"][:3])
    rng = np.random.default_rng(0)
    for _ in range(5):
        action = rng.uniform(-1, 1, 4)
        nxt, _ = env.simulate(env.get_state()[None], action[None], rng)
        obs, *_ = env.step(action)
        np.testing.assert_array_equal(env.density_points(nxt)[0], obs["observation"][:3])


def test_the_etgl_tree_keeps_the_hand_in_the_authors_box_on_their_three_tasks():
    """agent.py's obs_clipping: a node whose hand leaves obs_range is not added."""
    from etgl_cli import config as cfg
    from etgl_cli.build import build_components
    from etgl_plugins.envs.metaworld_tasks import HAND_BOXES

    flags = {"preset": "etgl-model", "env": {"name": "metaworld:window-open-v3"}}
    parts = build_components(cfg.resolve(flag_data=flags))
    explorer, env = parts.explorer, parts.env
    assert explorer.trees.admit is not None
    low, high = (np.asarray(b) for b in HAND_BOXES["window-open-v3"])
    obs, _ = env.reset(seed=0)
    explorer.begin_episode(obs)
    kept = dropped = 0
    while obs["observation"][0] > low[0]:  # the hand to the box's x = -0.1 side, and trees
        explorer.start_option(obs)  # from each state on the way
        hands = explorer.last_search.goals[1:, 3:]
        assert ((hands >= low) & (hands <= high)).all()
        kept += hands.shape[0]
        dropped += explorer.trees.setup.budget - hands.shape[0]  # (it stops at the goal only)
        obs, *_ = env.step(np.array([-1.0, 0.0, 0.0, 0.0]))
    assert kept and dropped
    plain = cfg.resolve(flag_data={**flags, "env": {"name": "metaworld:button-press-v3"}})
    assert build_components(plain).explorer.trees.admit is None  # no box for other tasks


def test_the_buffer_model_can_group_on_and_count_the_hand():
    """explorer.group_on=point: B_M's groups are hands (observation[:3]) and phi counts the
    hand, where grouping on the button (the achieved goal) puts every transition in one group."""
    from etgl_cli import config as cfg
    from etgl_cli.build import build_components
    from etgl_cli.protocols import Transition

    def run(group_on: str, steps: int = 150):
        flags = {
            "preset": "etgl-buffer",
            "env": {"name": "metaworld:button-press-topdown-v3"},
            "explorer": {"group_on": group_on},
        }
        parts = build_components(cfg.resolve(flag_data=flags))
        explorer, env = parts.explorer, parts.env
        obs, _ = env.reset(seed=0)
        explorer.begin_episode(obs)
        rng = np.random.default_rng(0)
        hands = []
        for _ in range(steps):
            nxt, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 4))
            explorer.observe(Transition(obs, np.zeros(4), reward, nxt, terminated, truncated), True)
            hands.append(nxt["observation"][:3])
            obs = nxt
        return explorer, obs, np.array(hands)

    by_goal, _, _ = run("achieved_goal")
    assert by_goal.trees.bm.groups == 1  # the button stays put
    explorer, obs, hands = run("point")
    bm = explorer.trees.bm
    assert bm.key_dim == 3 and bm.groups > 1
    first = bm.first[: bm.groups]  # every group's first hand is >= delta (0.02) from the others
    gaps = np.linalg.norm(first[:, None] - first[None], axis=-1) + 9 * np.eye(len(first))
    assert gaps.min() >= 0.02
    # phi counts the hands: each one observed adds a visit in its 0.02 m cube
    cubes = Counter(tuple(np.floor((h - (-0.5, 0.0, -0.5)) / 0.02).astype(int)) for h in hands)
    for hand in hands[::25]:
        cube = tuple(np.floor((hand - (-0.5, 0.0, -0.5)) / 0.02).astype(int))
        assert explorer.density.value(hand[None])[0] == pytest.approx(cubes[cube])
    explorer.start_option(obs)  # a search from the hand: its nodes' phi is the hand's count
    result = explorer.last_search
    cube = tuple(np.floor((obs["observation"][:3] - (-0.5, 0.0, -0.5)) / 0.02).astype(int))
    assert result.phi[0] == pytest.approx(cubes[cube])


def test_coverage_counts_the_hand_on_the_authors_3d_grid():
    """MetaGraph.Model((-0.5, 0.5), (0, 1), (-0.5, 0.5), 0.02); free are the cubes meeting the
    hand's box, x [-0.5, 0.5], y [0.4, 1], z [0.05, 0.5]: 50 x 30 x 23 of them (z from the
    cube [0.04, 0.06))."""
    from etgl_cli.coverage import VisitGrid

    env = make("window-open-v3")
    spec = env.coverage_spec()
    assert spec.bounds == (-0.5, 0.5, 0.0, 1.0, -0.5, 0.5) and spec.cell == 0.02
    assert spec.point == "observation" and spec.free.shape == (50, 50, 50)
    assert int(spec.free.sum()) == 50 * 30 * 23
    assert spec.free[:, 20:, 27:].all() and not spec.free[:, :20].any()
    assert not spec.free[:, :, :27].any()
    grid = VisitGrid(spec)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    hands = []
    for _ in range(20):
        obs, *_ = env.step(rng.uniform(-1, 1, 4))
        grid.add(obs["observation"])
        hands.append(obs["observation"][:3])
    expected = np.zeros((50, 50, 50))
    for hand in hands:  # by hand: floor((p - low) / 0.02) on each axis
        i, j, k = (int((v - low) / 0.02) for v, low in zip(hand, (-0.5, 0.0, -0.5), strict=True))
        expected[i, j, k] += 1
    np.testing.assert_array_equal(grid.counts, expected)


# --------------------------------------------------------------------------- the CLI
# --------------------------------------------------------------------------- the CLI


def train_briefly(out, env: str, preset: str, frames: int, warmup: int, *extra: str) -> list:
    """``etgl train`` for a few hundred frames; the rows of its metrics.csv."""
    result = runner.invoke(
        app,
        [
            "train",
            *("--env", env, "--preset", preset, "--frames", str(frames)),
            *("--set", f"schedule.warmup={warmup}", "--eval-every", str(frames)),
            *("--set", "schedule.eval_episodes=1", "--set", "schedule.updates_per_episode=2"),
            *extra,
            *("--quiet", "--out", str(out)),
        ],
    )
    assert result.exit_code == 0, result.output
    with (out / "metrics.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_train_etgl_on_a_meta_world_task_writes_metrics(tmp_path):
    rows = train_briefly(
        tmp_path / "run", "metaworld:button-press-v3", "etgl-model", 600, 200,
        "--set", "env.max_episode_steps=100",
    )  # fmt: skip
    assert rows and int(rows[-1]["frames"]) >= 600 and int(rows[-1]["updates"]) > 0
    # coverage of the hand: every stored frame is a visit inside the authors' grid
    visits = np.load(tmp_path / "run" / "visits.npy")
    assert visits.shape == (50, 50, 50) and visits.sum() == int(rows[-1]["frames"])
    free = make().coverage_spec().free
    assert float(rows[-1]["coverage"]) == int(((visits >= 1) & free).sum()) / int(free.sum())


# --------------------------------------------------------------------------- Fetch


FETCH = ("FetchPush-v4", "FetchPickAndPlace-v4", "FetchSlide-v4")


def make_fetch(env_id: str = "FetchPush-v4"):
    from etgl_plugins.envs.gym_adapter.env import GymGoalEnv

    return GymGoalEnv(env_id=env_id)


@pytest.mark.parametrize("env_id", FETCH)
def test_fetch_gets_an_exact_model_from_its_own_step_code(env_id):
    env = make_fetch(env_id)
    assert isinstance(env, ModelAccess), env.model_access_note
    assert env.vectorised == {"compute_reward": "direct", "compute_terminated": "rewrite"}
    env.reset(seed=3)
    rng = np.random.default_rng(5)
    state = env.get_state()
    for _ in range(30):
        action = rng.uniform(-1, 1, 4).astype(np.float32)
        nxt, goal = env.simulate(state[None], action[None], rng)
        obs, *_ = env.step(action)
        state = env.get_state()
        np.testing.assert_array_equal(nxt[0], state)
        np.testing.assert_array_equal(goal[0], obs["achieved_goal"])


def test_fetch_steps_and_simulate_take_float64_actions_alike():
    """A robot env's step keeps the action's dtype; the adapter hands it the box's float32,
    as simulate does, so a float64 action gives the same next state on both paths."""
    env = make_fetch()
    env.reset(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(10):
        action = rng.uniform(-1, 1, 4)  # float64
        nxt, _ = env.simulate(env.get_state()[None], action[None], rng)
        env.step(action)
        np.testing.assert_array_equal(nxt[0], env.get_state())


def test_fetch_rows_need_the_state_before_the_last_substep():
    """Rebuilding a stepped row from its final state alone (as after a reset) gives another
    next step: the step reads positions from before its last substep."""
    env = make_fetch("FetchPickAndPlace-v4")
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, 4).astype(np.float32))
    row = env.get_state()
    assert row[0] == 1.0
    action = rng.uniform(-1, 1, (1, 4))
    exact, _ = env.simulate(row[None], action, rng)
    as_reset = row.copy()
    as_reset[0] = 0.0
    other, _ = env.simulate(as_reset[None], action, rng)
    assert not np.array_equal(exact, other)


def test_a_fetch_episode_resumes_exactly_in_a_fresh_env():
    env = make_fetch()
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(7):
        env.step(rng.uniform(-1, 1, 4).astype(np.float32))
    saved = env.get_state()
    actions = rng.uniform(-1, 1, (10, 4)).astype(np.float32)
    expected = [env.step(a)[0]["achieved_goal"] for a in actions]
    fresh = make_fetch()
    fresh.reset(seed=2)  # the same goal (set_state restores the physics only)
    fresh.set_state(saved)
    for a, goal in zip(actions, expected, strict=True):
        np.testing.assert_array_equal(fresh.step(a)[0]["achieved_goal"], goal)


@pytest.mark.parametrize("env_id", ["FetchPush-v4", "FetchReach-v4", "FetchSlide-v4"])
def test_fetch_declares_its_gripper_as_the_density_point(env_id):
    """epsilon_t-greedy counts Fetch's gripper (its observation's grip_pos) on a 0.02 m grid:
    a tree moves the gripper while the object a Push's achieved goal follows stays put, and
    the point robot's 0.5 cell would hold the whole workspace."""
    from etgl_cli import config as cfg

    config = cfg.resolve(flag_data={"preset": "etgl-model-her", "env": {"name": f"gym:{env_id}"}})
    assert config.explorer["density_on"] == "model"
    assert config.explorer["density"]["cell"] == 0.02
    env = make_fetch(env_id)
    assert env.density_point_dim == 3
    obs, _ = env.reset(seed=4)
    point = env.density_points(env.get_state()[None])[0]
    np.testing.assert_array_equal(point, obs["observation"][:3])
    rng = np.random.default_rng(3)
    for _ in range(20):
        action = rng.uniform(-1, 1, 4).astype(np.float32)
        nxt, _ = env.simulate(env.get_state()[None], action[None], rng)
        obs, *_ = env.step(action)
        np.testing.assert_array_equal(env.density_points(nxt)[0], obs["observation"][:3])


def test_pick_and_place_counts_the_gripper_where_it_is_after_the_step():
    """PickAndPlace's observation reads the gripper from before the step's last substep; the
    density point is where it is after the step, about a millimetre on."""
    env = make_fetch("FetchPickAndPlace-v4")
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(10):
        obs, *_ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        point = env.density_points(env.get_state()[None])[0]
        assert 0 < np.abs(point - obs["observation"][:3]).max() < 5e-3


def test_a_fetch_episode_ends_at_success_where_the_presets_ask_it():
    """Fetch never terminates; the thesis's loop ends an episode at success, and the longest
    n-step returns stop there. The Fetch presets set env.end_at_success; compute_terminated is
    then Fetch's own success test, broadcast over rows."""
    from etgl_cli import config as cfg
    from etgl_plugins.envs.gym_adapter.env import GymGoalEnv

    for preset in ("etgl-model-her", "ddpg-her"):
        config = cfg.resolve(flag_data={"preset": preset, "env": {"name": "gym:FetchReach-v4"}})
        assert config.env["end_at_success"] is True
    env = GymGoalEnv({"end_at_success": True}, env_id="FetchReach-v4")
    obs, _ = env.reset(seed=0)
    desired = obs["desired_goal"]
    rows = np.stack([obs["achieved_goal"], desired, desired + 0.2])
    np.testing.assert_array_equal(env.compute_terminated(rows, desired, {}), [False, True, False])
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):  # drive the gripper to the goal
        move = np.clip(10 * (obs["desired_goal"] - obs["achieved_goal"]), -1, 1)
        obs, reward, terminated, truncated, info = env.step(np.append(move, 0.0))
        steps += 1
    assert terminated and info["is_success"] and reward == 0.0 and steps < 10
    assert env.compute_terminated(obs["achieved_goal"], obs["desired_goal"], {})
    plain = make_fetch("FetchReach-v4")  # the Gymnasium env as it is: never terminates
    assert not plain.compute_terminated(desired, desired, {})


@pytest.mark.parametrize("preset", ["etgl-model-her", "ddpg-her"])
def test_train_with_her_on_fetch_push_writes_metrics(tmp_path, preset):
    """Both HER presets train out of the box on Fetch's 4-D actions (ddpg-her's noise is
    one sigma for every dimension there, not the point robot's pair)."""
    rows = train_briefly(tmp_path / "fetch", "gym:FetchPush-v4", preset, 300, 100)
    assert rows and int(rows[-1]["frames"]) >= 300 and int(rows[-1]["updates"]) > 0
