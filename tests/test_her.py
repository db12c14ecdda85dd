"""HER (future): which goals it picks, how often, and that returns follow the new goal.

Rewards for relabelled goals come from Wall-maze's real goal functions (+10 within 0.15 of
the goal, -1 otherwise). Episodes are ``make_episode`` trajectories: the achieved goal after
step t of an episode starting at obs_start is (obs_start + t + 1) in both coordinates, so a
goal names the step that reaches it, and episodes 100 apart never share one.
"""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from conftest import make_episode
from etgl_cli.errors import UserError
from etgl_cli.protocols import Sample
from etgl_cli.returns import GoalFunctions
from etgl_cli.seeding import component_rng
from etgl_cli.storage import EpisodeStorage
from etgl_plugins.envs.wallmaze.env import WallMaze
from etgl_plugins.relabellers.her import HERConfig, HERRelabeller
from etgl_plugins.relabellers.identity import NoRelabel, NoRelabelConfig
from etgl_plugins.returns.avg_n import AverageNStepConfig, AverageNStepReturns
from etgl_plugins.returns.longest import LongestConfig, LongestNStepReturns
from etgl_plugins.returns.n_step import NStepConfig, NStepReturns
from etgl_plugins.returns.one_step import OneStepConfig, OneStepReturns

G = 0.9
_ENV = WallMaze()
GOAL_FNS = GoalFunctions(_ENV.compute_reward, _ENV.compute_terminated)


@pytest.fixture
def goal_ctx(ctx):
    """The conftest ctx with Wall-maze's goal functions."""
    c = copy.copy(ctx)
    c.goal_fns = GOAL_FNS
    c.reward_bonus = None
    return c


def _estimators(ctx):
    return {
        "one-step": OneStepReturns(OneStepConfig(), ctx),
        "2-step": NStepReturns(NStepConfig(n=2), ctx),
        "longest": LongestNStepReturns(LongestConfig(), ctx),
        "avg-3": AverageNStepReturns(AverageNStepConfig(n=3), ctx),
    }


def _fill(episodes, page=4, capacity=200):
    """Storage with ``episodes = [(rewards, success), ...]``, episode i starting at obs 100 i."""
    storage = EpisodeStorage(capacity, 2, 2, 2, horizon=10, page=page)
    info = {}
    for i, (rewards, success) in enumerate(episodes):
        while not storage.fits(len(rewards)):
            old = int(storage.live_episodes()[0])
            storage.evict(old)
            del info[old]
        ep = storage.insert(make_episode(rewards, obs_start=100 * i, success=success))
        info[ep] = (list(rewards), success, 100 * i)
    return storage, info


def _sample(storage, slots, goals=None, relabelled=None):
    slots = np.asarray(slots, np.int64)
    goals = storage.desired[slots] if goals is None else np.asarray(goals, np.float32)
    if relabelled is None:
        relabelled = np.zeros(len(slots), bool)
    return Sample(storage, slots, goals, np.asarray(relabelled, bool))


def _episode_slots(storage, ep):
    return storage._slots(ep, np.arange(storage.episode_length[ep]))


# --------------------------------------------------------------------------- by hand

# A truncated 5-step episode far from its goal (9, 9): stored rewards all -1; the achieved
# goal after step t is (t + 1, t + 1). (case, estimator, t, goal, ret, discount, boot obs)
RELABEL_CASES = [
    # Goal reached after step 2: -1 - 0.9 + 0.81 * 10 = 6.2, and the window ends there.
    ("longest-reaches-at-2", "longest", 0, (3, 3), 6.2, 0.0, None),
    # The same goal from t = 2: the transition itself reaches it.
    ("longest-reaches-at-t", "longest", 2, (3, 3), 10.0, 0.0, None),
    # A 2-step window from 0 does not reach (3, 3): -1.9, bootstraps from obs 2 with 0.81.
    ("2-step-not-yet", "2-step", 0, (3, 3), -1.9, 0.81, 2),
    ("2-step-reaches", "2-step", 1, (3, 3), 8.0, 0.0, None),
    ("one-step-reaches", "one-step", 2, (3, 3), 10.0, 0.0, None),
    ("one-step-not", "one-step", 1, (3, 3), -1.0, 0.9, 2),
    # Reached at the last step of a truncated episode: -1 - .9 - .81 - .729 + .6561 * 10 = 3.122.
    ("longest-reaches-at-T", "longest", 0, (5, 5), 3.122, 0.0, None),
    # Within 0.15 counts as reached (Wall-maze's threshold): (2.1, 2) is reached after step 1.
    ("longest-threshold", "longest", 0, (2.1, 2.0), -1 + 9.0, 0.0, None),
]


@pytest.mark.parametrize(
    ("estimator", "t", "goal", "ret", "discount", "boot"),
    [c[1:] for c in RELABEL_CASES],
    ids=[c[0] for c in RELABEL_CASES],
)
def test_relabelled_rows_use_compute_reward_and_end_at_the_new_goal(
    goal_ctx, estimator, t, goal, ret, discount, boot
):
    storage, info = _fill([([-1] * 5, False)])
    (ep,) = info
    slot = _episode_slots(storage, ep)[t]
    # Row 0 relabelled, row 1 the same slot with its original goal.
    sample = _sample(storage, [slot, slot], goals=[goal, (9, 9)], relabelled=[True, False])
    targets = _estimators(goal_ctx)[estimator].targets(sample)
    np.testing.assert_allclose(targets.ret[0], ret, rtol=1e-6)
    np.testing.assert_allclose(targets.discount[0], discount, rtol=1e-6)
    if boot is not None:
        assert targets.bootstrap_input[0, 0] == boot
        np.testing.assert_allclose(targets.bootstrap_input[0, 2:], goal, rtol=1e-6)
    np.testing.assert_allclose(targets.inputs[0, 2:], goal, rtol=1e-6)
    # The unrelabelled row keeps the stored rewards: never reaches (9, 9), bootstraps.
    k = {"one-step": 1, "2-step": 2, "longest": 5 - t}[estimator]
    np.testing.assert_allclose(targets.ret[1], -sum(G**j for j in range(k)), rtol=1e-6)
    np.testing.assert_allclose(targets.discount[1], G**k, rtol=1e-6)


def test_relabelled_goal_overrides_the_stored_reward_and_terminal(goal_ctx):
    # A successful episode for goal (3, 3); relabelled to (1, 1), reached by step 0 itself.
    storage = EpisodeStorage(50, 2, 2, 2, horizon=10, page=4)
    ep = storage.insert(make_episode([-1, -1, 10], success=True, goal=(3, 3)))
    slots = _episode_slots(storage, ep)
    longest = LongestNStepReturns(LongestConfig(), goal_ctx)
    t = longest.targets(_sample(storage, slots[:2], goals=[(1, 1), (1, 1)], relabelled=[1, 1]))
    # t = 0: +10 at once (stored -1). t = 1 never reaches (1, 1): -1 + 0.9 * -1 (the stored
    # +10 at step 2 was for the old goal), and it bootstraps past the old terminal (obs 3).
    np.testing.assert_allclose(t.ret, [10.0, -1.9], rtol=1e-6)
    np.testing.assert_allclose(t.discount, [0.0, 0.81], rtol=1e-6)
    assert t.bootstrap_input[1, 0] == 3


def test_a_failure_termination_stays_terminal_under_relabelling(goal_ctx):
    # An episode that ended by failure (terminated without success, as a gym env's robot that
    # falls): a relabelled goal may end a window sooner, never let it bootstrap past the end.
    storage = EpisodeStorage(50, 2, 2, 2, horizon=10, page=4)
    episode = make_episode([-1, -1, -1], success=False, goal=(9, 9), truncated=False)
    episode.terminated[-1] = True
    ep = storage.insert(episode)
    slots = _episode_slots(storage, ep)
    longest = LongestNStepReturns(LongestConfig(), goal_ctx)
    one_step = OneStepReturns(OneStepConfig(), goal_ctx)
    never = [(50, 50)] * 3  # a goal no step reaches
    t = longest.targets(_sample(storage, slots, goals=never, relabelled=[1, 1, 1]))
    np.testing.assert_allclose(t.ret, [-2.71, -1.9, -1.0], rtol=1e-6)
    np.testing.assert_allclose(t.discount, [0.0, 0.0, 0.0])
    last = one_step.targets(_sample(storage, slots[2:], goals=never[:1], relabelled=[1]))
    np.testing.assert_allclose((last.ret[0], last.discount[0]), (-1.0, 0.0))
    # A goal reached on the way still ends the window there: (2, 2) after step 1.
    t = longest.targets(_sample(storage, slots[:1], goals=[(2, 2)], relabelled=[1]))
    np.testing.assert_allclose((t.ret[0], t.discount[0]), (-1 + 0.9 * 10, 0.0), rtol=1e-6)


# --------------------------------------------------------------------------- the relabeller


def _big_sample(storage, rng, size):
    slots = storage.sample_uniform(rng, size)
    return _sample(storage, slots)


def _check_goals_from_the_future(storage, info, sample, out):
    for row in np.flatnonzero(out.relabelled):
        slot = sample.slots[row]
        ep = int(storage.slot_episode[slot])
        t = int(storage.slot_step[slot])
        rewards, _, start = info[ep]
        goal = out.goals[row]
        future = goal[0] - start - 1  # the step after which this goal is achieved
        assert goal[0] == goal[1] and future == int(future)
        assert t <= future <= len(rewards) - 1, (t, future, len(rewards))


def test_relabelled_goals_are_future_achieved_goals_of_the_same_episode(goal_ctx):
    storage, info = _fill([([-1] * n, n % 2 == 0) for n in (3, 7, 1, 10, 5)], page=2)
    her = HERRelabeller(HERConfig(k=4), goal_ctx)
    sample = _big_sample(storage, np.random.default_rng(0), 4000)
    out = her.relabel(sample)
    assert out.relabelled.any()
    _check_goals_from_the_future(storage, info, sample, out)
    # Rows left alone keep their goals; every future step t..T turns up (t = 0, 10 steps).
    keep = ~out.relabelled
    np.testing.assert_array_equal(out.goals[keep], sample.goals[keep])
    first = storage.slot_step[sample.slots] == 0
    long_ep = next(ep for ep, v in info.items() if len(v[0]) == 10)
    rows = out.relabelled & first & (storage.slot_episode[sample.slots] == long_ep)
    steps = set((out.goals[rows, 0] - info[long_ep][2] - 1).astype(int).tolist())
    assert steps == set(range(10))


@pytest.mark.parametrize("k", [1, 4, 5])
def test_about_k_in_k_plus_one_rows_are_relabelled(goal_ctx, k):
    storage, _ = _fill([([-1] * 6, False), ([-1] * 4, True)])
    her = HERRelabeller(HERConfig(k=k), goal_ctx)
    n = 20_000
    share = her.relabel(_big_sample(storage, np.random.default_rng(1), n)).relabelled.mean()
    p = 1 - 1 / (1 + k)
    assert abs(share - p) < 5 * math.sqrt(p * (1 - p) / n)  # 5 standard deviations


def test_k_zero_is_no_her_exactly(goal_ctx):
    storage, _ = _fill([([-1] * 6, False), ([-1, -1, 10], True), ([2, -1, 0, 3], False)], page=2)
    sample = _big_sample(storage, np.random.default_rng(2), 256)
    her = HERRelabeller(HERConfig(k=0), goal_ctx).relabel(sample)
    none = NoRelabel(NoRelabelConfig(), goal_ctx).relabel(sample)
    assert not her.relabelled.any()
    np.testing.assert_array_equal(her.goals, none.goals)
    for name, estimator in _estimators(goal_ctx).items():
        a, b = estimator.targets(her), estimator.targets(none)
        for field in ("inputs", "actions", "ret", "discount", "bootstrap_input"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=name)


def test_the_input_sample_and_the_storage_are_unchanged(goal_ctx):
    storage, _ = _fill([([-1] * 6, False), ([-1, -1, 10], True)])
    sample = _big_sample(storage, np.random.default_rng(3), 512)
    sample.relabelled[:3] = True  # an earlier relabelling stays marked
    before_storage = storage.state_dict()
    goals, relabelled, slots = sample.goals.copy(), sample.relabelled.copy(), sample.slots.copy()
    out = HERRelabeller(HERConfig(k=4), goal_ctx).relabel(sample)
    for estimator in _estimators(goal_ctx).values():
        estimator.targets(out)
    assert out is not sample and out.goals is not sample.goals
    assert out.relabelled[:3].all()
    np.testing.assert_array_equal(sample.goals, goals)
    np.testing.assert_array_equal(sample.relabelled, relabelled)
    np.testing.assert_array_equal(sample.slots, slots)
    np.testing.assert_array_equal(out.slots, slots)
    after = storage.state_dict()
    for key, value in before_storage.items():
        assert np.array_equal(np.asarray(value), np.asarray(after[key])), key


def test_draws_from_its_own_stream_and_resumes_from_its_state(goal_ctx):
    asked = []
    ctx = copy.copy(goal_ctx)
    ctx.rng = lambda name: asked.append(name) or component_rng(0, name)
    storage, _ = _fill([([-1] * 8, False), ([-1] * 5, True)])
    sample = _big_sample(storage, np.random.default_rng(4), 64)
    a = HERRelabeller(HERConfig(k=4), ctx)
    assert asked == ["relabel"]
    a.relabel(sample)
    state = copy.deepcopy(a.state_dict())
    b = HERRelabeller(HERConfig(k=4), ctx)
    b.load_state_dict(state)
    x, y = a.relabel(sample), b.relabel(sample)
    np.testing.assert_array_equal(x.goals, y.goals)
    np.testing.assert_array_equal(x.relabelled, y.relabelled)


def test_needs_goal_functions(ctx):
    assert HERRelabeller.requires == ("goals",)
    assert ctx.goal_fns is None
    with pytest.raises(UserError, match=re.escape("relabel.name=none")):
        HERRelabeller(HERConfig(), ctx)


@pytest.mark.parametrize("bad", [{"strategy": "final"}, {"k": -1}, {"ratio": 0.8}])
def test_config_rejects_bad_options(bad):
    with pytest.raises(ValidationError):
        HERConfig(**bad)


def test_config_defaults_and_descriptions():
    config = HERConfig()
    assert config.strategy == "future" and config.k == 4
    assert all(f.description for f in HERConfig.model_fields.values())
    assert HERRelabeller.__doc__.strip().splitlines()[0]


# --------------------------------------------------------------------------- naive loop


def naive_window(rewards, done, t, k, gamma):
    """(R, discount, last step) by a plain backward loop, cut at the first done step."""
    end = min(t + k, len(rewards))
    for j in range(t, end):
        if done[j]:
            end = j + 1
            break
    g = 0.0
    for j in reversed(range(t, end)):
        g = float(rewards[j]) + gamma * g
    return g, (0.0 if done[end - 1] else gamma ** (end - t)), end - 1


WINDOWS = {
    "one-step": lambda t, length: [1],
    "2-step": lambda t, length: [2],
    "longest": lambda t, length: [length - t],
    "avg-3": lambda t, length: [1, 2, 3],
}


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    episodes=st.lists(
        st.tuples(st.lists(st.integers(-3, 10), min_size=1, max_size=10), st.booleans()),
        min_size=1,
        max_size=5,
    ),
    k=st.integers(0, 6),
    seed=st.integers(0, 2**16),
)
def test_her_targets_match_a_naive_loop(goal_ctx, episodes, k, seed):
    storage, info = _fill(episodes, page=2, capacity=25)
    sample = _big_sample(storage, np.random.default_rng(seed), 64)
    her = HERRelabeller(HERConfig(k=k), goal_ctx)
    her.rng = np.random.default_rng(seed + 1)
    out = her.relabel(sample)
    _check_goals_from_the_future(storage, info, sample, out)
    for name, estimator in _estimators(goal_ctx).items():
        targets = estimator.targets(out)
        ret = targets.ret.reshape(len(out.slots), -1)
        disc = targets.discount.reshape(len(out.slots), -1)
        boot = targets.bootstrap_input.reshape(len(out.slots), ret.shape[1], -1)
        want_ret, want_disc = np.zeros(ret.shape), np.zeros(ret.shape)
        want_boot = boot[..., 0].copy()  # compared only where the bootstrap is used
        for row, slot in enumerate(out.slots):
            ep, t = int(storage.slot_episode[slot]), int(storage.slot_step[slot])
            rewards, success, start = info[ep]
            length = len(rewards)
            if out.relabelled[row]:
                gx, gy = (float(v) for v in out.goals[row])
                # The achieved goal after step j is (start + j + 1) in both coordinates.
                done = [
                    math.hypot(start + j + 1 - gx, start + j + 1 - gy) <= 0.15
                    for j in range(length)
                ]
                rewards = [10.0 if d else -1.0 for d in done]
            else:
                done = [False] * (length - 1) + [success]
            for i, w in enumerate(WINDOWS[name](t, length)):
                want_ret[row, i], want_disc[row, i], last = naive_window(rewards, done, t, w, G)
                if want_disc[row, i] > 0:
                    want_boot[row, i] = start + last + 1
        np.testing.assert_allclose(ret, want_ret, rtol=1e-5, atol=1e-4, err_msg=name)
        np.testing.assert_allclose(disc, want_disc, rtol=1e-5, atol=1e-7, err_msg=name)
        np.testing.assert_array_equal(boot[..., 0], want_boot, err_msg=name)
        np.testing.assert_array_equal(
            boot[..., 2:], np.broadcast_to(out.goals[:, None], boot[..., 2:].shape)
        )
