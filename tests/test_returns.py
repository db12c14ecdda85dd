"""n-step, longest and avg-n targets against hand-computed values and a naive backward loop.

Episodes are tiny integer trajectories (``make_episode``: obs = step index + obs_start,
next obs = obs + 1), so a bootstrap input names the step it comes from. gamma = 0.9 unless
said otherwise.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from conftest import make_episode
from etgl_cli.protocols import Sample
from etgl_cli.storage import EpisodeStorage
from etgl_plugins.returns.avg_n import AverageNStepConfig, AverageNStepReturns
from etgl_plugins.returns.longest import LongestConfig, LongestNStepReturns
from etgl_plugins.returns.n_step import NStepConfig, NStepReturns
from etgl_plugins.returns.one_step import OneStepConfig, OneStepReturns

# --------------------------------------------------------------------------- helpers


def _storage(*episodes, page=4, capacity=200, horizon=10):
    storage = EpisodeStorage(capacity, 2, 2, 2, horizon=horizon, page=page)
    eps = [storage.insert(e) for e in episodes]
    return storage, eps


def _episode_slots(storage, ep):
    """The slots of episode slot ``ep`` in step order."""
    return storage._slots(ep, np.arange(storage.episode_length[ep]))


def _sample(storage, slots):
    slots = np.asarray(slots, np.int64)
    return Sample(storage, slots, storage.desired[slots], np.zeros(len(slots), bool))


def _estimator(kind, n, ctx):
    if kind == "one-step":
        return OneStepReturns(OneStepConfig(), ctx)
    if kind == "n-step":
        return NStepReturns(NStepConfig(n=n), ctx)
    if kind == "longest":
        return LongestNStepReturns(LongestConfig(), ctx)
    return AverageNStepReturns(AverageNStepConfig(n=n), ctx)


def naive_window(rewards, done, t, k, gamma):
    """Plain loop: (R, discount, last step) of a k-step window from t, cut at the episode's
    end and at the first done step; R by backward recursion G = r + gamma * G."""
    end = min(t + k, len(rewards))
    for j in range(t, end):
        if done[j]:
            end = j + 1
            break
    g = 0.0
    for j in reversed(range(t, end)):
        g = float(rewards[j]) + gamma * g
    last = end - 1
    discount = 0.0 if done[last] else gamma ** (end - t)
    return g, discount, last


def naive_lengths(kind, n, t, length):
    """Requested window lengths per estimator, written out independently of the code."""
    if kind == "one-step":
        return [1]
    if kind == "n-step":
        return [n]
    if kind == "longest":
        return [length - t]
    return list(range(1, n + 1))


def check_against_naive(kind, n, storage, targets, slots, info, gamma):
    """Compare every row of ``targets`` with the naive loop.

    ``info[ep] = (rewards, success, obs_start)`` of every live episode slot.
    """
    ret = np.asarray(targets.ret, np.float64).reshape(len(slots), -1)
    disc = np.asarray(targets.discount, np.float64).reshape(len(slots), -1)
    boot = np.asarray(targets.bootstrap_input).reshape(len(slots), ret.shape[1], -1)
    want_ret, want_disc = np.zeros(ret.shape), np.zeros(ret.shape)
    want_boot = boot[..., 0].copy()  # compared only where the bootstrap is used
    for row, slot in enumerate(slots):
        ep = int(storage.slot_episode[slot])
        t = int(storage.slot_step[slot])
        rewards, success, start = info[ep]
        length = len(rewards)
        done = [False] * length
        done[-1] = success
        assert targets.inputs[row, 0] == start + t
        windows = naive_lengths(kind, n, t, length)
        assert ret.shape[1] == len(windows)
        for i, k in enumerate(windows):
            want_ret[row, i], want_disc[row, i], last = naive_window(rewards, done, t, k, gamma)
            if want_disc[row, i] > 0:
                want_boot[row, i] = start + last + 1
    np.testing.assert_allclose(ret, want_ret, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(disc, want_disc, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(boot[..., 0], want_boot)


# --------------------------------------------------------------------------- by hand

G = 0.9
SUCCESS = ([-1, -1, 10], True, 0)  # rewards, success, obs_start
TRUNC = ([-1, -1, -1], False, 20)

# (case, estimator, n, episode, ret per t, discount per t, bootstrap obs per t (None: unused))
HAND_CASES = [
    # Longest, success: R_0 = -1 - 0.9 + 0.81 * 10 = 6.2, R_1 = -1 + 9 = 8, R_2 = 10; no bootstrap.
    ("longest-success", "longest", None, SUCCESS, [6.2, 8.0, 10.0], [0, 0, 0], [None] * 3),
    # Longest, truncated: -2.71, -1.9, -1 with gamma^3, gamma^2, gamma^1; all from s_{T+1} = 23.
    ("longest-trunc", "longest", None, TRUNC, [-2.71, -1.9, -1.0], [0.729, 0.81, 0.9], [23] * 3),
    # n = 2, success: t=0 bootstraps from next_obs at 1 (= 2); t=1 reaches the goal at t=2.
    ("2-step-success", "n-step", 2, SUCCESS, [-1.9, 8.0, 10.0], [0.81, 0, 0], [2, None, None]),
    # n = 2, truncated: the last window is cut to 1 step and bootstraps with gamma^1.
    ("2-step-trunc", "n-step", 2, TRUNC, [-1.9, -1.9, -1.0], [0.81, 0.81, 0.9], [22, 23, 23]),
    # n = 5 > T: equals longest.
    ("5-step-success", "n-step", 5, SUCCESS, [6.2, 8.0, 10.0], [0, 0, 0], [None] * 3),
    ("5-step-trunc", "n-step", 5, TRUNC, [-2.71, -1.9, -1.0], [0.729, 0.81, 0.9], [23] * 3),
    ("1-step-success", "n-step", 1, SUCCESS, [-1, -1, 10], [0.9, 0.9, 0], [1, 2, None]),
]


@pytest.mark.parametrize(
    ("kind", "n", "episode", "ret", "discount", "boot"),
    [c[1:] for c in HAND_CASES],
    ids=[c[0] for c in HAND_CASES],
)
def test_targets_by_hand(ctx, kind, n, episode, ret, discount, boot):
    rewards, success, start = episode
    storage, (ep,) = _storage(make_episode(rewards, obs_start=start, success=success))
    slots = _episode_slots(storage, ep)
    t = _estimator(kind, n, ctx).targets(_sample(storage, slots))
    np.testing.assert_allclose(t.ret, ret, rtol=1e-6)
    np.testing.assert_allclose(t.discount, discount, rtol=1e-6)
    for row, b in enumerate(boot):
        if b is not None:
            assert t.bootstrap_input[row, 0] == b
    np.testing.assert_allclose(t.bootstrap_input[:, 2:], 9.0)  # the goal rides along
    np.testing.assert_allclose(t.inputs[:, 0], np.arange(3) + start)


# avg-n with n = 2: per t, windows of 1 and 2 steps (ret, discount, bootstrap obs).
AVG_CASES = [
    (
        "success",
        SUCCESS,
        # t=0: (-1, .9, 1), (-1.9, .81, 2); t=1: (-1, .9, 2), (8, 0, -); t=2: (10, 0, -) twice.
        [[-1.0, -1.9], [-1.0, 8.0], [10.0, 10.0]],
        [[0.9, 0.81], [0.9, 0.0], [0.0, 0.0]],
        [[1, 2], [2, None], [None, None]],
    ),
    (
        "truncated",
        TRUNC,
        # t=2: the 2-step window is cut to 1 step at the episode's end (gamma^1, from 23).
        [[-1.0, -1.9], [-1.0, -1.9], [-1.0, -1.0]],
        [[0.9, 0.81], [0.9, 0.81], [0.9, 0.9]],
        [[21, 22], [22, 23], [23, 23]],
    ),
]


@pytest.mark.parametrize(
    ("episode", "ret", "discount", "boot"),
    [c[1:] for c in AVG_CASES],
    ids=[c[0] for c in AVG_CASES],
)
def test_avg_n_windows_by_hand(ctx, episode, ret, discount, boot):
    rewards, success, start = episode
    storage, (ep,) = _storage(make_episode(rewards, obs_start=start, success=success))
    t = _estimator("avg-n", 2, ctx).targets(_sample(storage, _episode_slots(storage, ep)))
    assert t.ret.shape == (3, 2) and t.discount.shape == (3, 2)
    assert t.bootstrap_input.shape == (3, 2, 4) and t.inputs.shape == (3, 4)
    np.testing.assert_allclose(t.ret, ret, rtol=1e-6)
    np.testing.assert_allclose(t.discount, discount, rtol=1e-6)
    for row in range(3):
        for i in range(2):
            if boot[row][i] is not None:
                assert t.bootstrap_input[row, i, 0] == boot[row][i]
    np.testing.assert_allclose(t.bootstrap_input[..., 2:], 9.0)


def test_reward_bonus_is_added_inside_the_window_only(ctx):
    bonus = lambda next_achieved: np.full(next_achieved.shape[:-1], 0.5)  # noqa: E731
    ctx = SimpleNamespace(**{**vars(ctx), "reward_bonus": bonus})
    storage, (ep,) = _storage(make_episode([-1, -1, 10], success=True))
    t = _estimator("n-step", 2, ctx).targets(_sample(storage, _episode_slots(storage, ep)))
    # -0.5 + 0.9 * -0.5 = -0.95; -0.5 + 0.9 * 10.5 = 8.95; 10.5 (the window ends at the goal).
    np.testing.assert_allclose(t.ret, [-0.95, 8.95, 10.5], rtol=1e-6)


# --------------------------------------------------------------------------- identities


def _mixed_storage():
    """Three episodes of different lengths and outcomes, over several pages."""
    storage, eps = _storage(
        make_episode([-1, -1, -1, -1, 10], obs_start=0, success=True),
        make_episode([-1, 2, -3, 1, 0, -1, -2], obs_start=100, success=False),
        make_episode([10], obs_start=200, success=True),
        page=2,
    )
    slots = np.concatenate([_episode_slots(storage, ep) for ep in eps])
    return storage, _sample(storage, slots)


def _same_targets(a, b):
    for field in ("inputs", "actions", "ret", "discount", "bootstrap_input"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


def test_one_step_window_is_one_step(ctx):
    _, sample = _mixed_storage()
    one = _estimator("one-step", None, ctx).targets(sample)
    _same_targets(_estimator("n-step", 1, ctx).targets(sample), one)
    avg = _estimator("avg-n", 1, ctx).targets(sample)
    np.testing.assert_array_equal(avg.ret[:, 0], one.ret)
    np.testing.assert_array_equal(avg.discount[:, 0], one.discount)
    np.testing.assert_array_equal(avg.bootstrap_input[:, 0], one.bootstrap_input)


@pytest.mark.parametrize("n", [7, 10, 50])
def test_n_at_least_the_episode_is_longest(ctx, n):
    _, sample = _mixed_storage()  # longest episode: 7 steps
    _same_targets(
        _estimator("n-step", n, ctx).targets(sample),
        _estimator("longest", None, ctx).targets(sample),
    )


def test_longest_is_the_monte_carlo_return_on_success(ctx):
    rewards = [-1, -1, -1, -1, 10]
    storage, (ep,) = _storage(make_episode(rewards, success=True))
    t = _estimator("longest", None, ctx).targets(_sample(storage, _episode_slots(storage, ep)))
    mc = [sum(G**j * r for j, r in enumerate(rewards[s:])) for s in range(len(rewards))]
    np.testing.assert_allclose(t.ret, mc, rtol=1e-6)
    assert (t.discount == 0).all()


@pytest.mark.parametrize("n", [2, 3, 8])
def test_avg_n_column_i_is_the_i_step_target(ctx, n):
    _, sample = _mixed_storage()
    avg = _estimator("avg-n", n, ctx).targets(sample)
    for i in range(1, n + 1):
        step = _estimator("n-step", i, ctx).targets(sample)
        np.testing.assert_array_equal(avg.ret[:, i - 1], step.ret)
        np.testing.assert_array_equal(avg.discount[:, i - 1], step.discount)
        np.testing.assert_array_equal(avg.bootstrap_input[:, i - 1], step.bootstrap_input)


# --------------------------------------------------------------------------- boundaries


@pytest.mark.parametrize(("kind", "n"), [("n-step", 8), ("longest", None), ("avg-n", 8)])
def test_no_window_crosses_into_the_adjacent_episode(ctx, kind, n):
    # page = 4 and episodes of 4 steps: episode B's first slot directly follows A's last.
    storage, (a, b) = _storage(
        make_episode([1, 1, 1, 1], obs_start=0, success=False),
        make_episode([100, 100, 100, 100], obs_start=50, success=True),
    )
    slots_a, slots_b = _episode_slots(storage, a), _episode_slots(storage, b)
    assert slots_b[0] == slots_a[-1] + 1  # adjacent in memory
    t = _estimator(kind, n, ctx).targets(_sample(storage, slots_a))
    ret = t.ret.reshape(4, -1)
    # Longest 4-step sum of ones is 1 + .9 + .81 + .729 = 3.439: B's 100s never enter.
    assert ret.max() <= 3.4391
    boot = t.bootstrap_input.reshape(4, ret.shape[1], 4)[..., 0]
    assert boot.max() == 4 and boot.min() >= 1  # A's next observations 1..4 only
    info = {a: ([1, 1, 1, 1], False, 0), b: ([100] * 4, True, 50)}
    check_against_naive(kind, n, storage, t, slots_a, info, G)


@pytest.mark.parametrize(
    ("kind", "n"), [("one-step", None), ("n-step", 3), ("longest", None), ("avg-n", 4)]
)
def test_windows_follow_episodes_over_interleaved_pages(ctx, kind, n):
    # FIFO eviction with page = 2 leaves free pages out of order, so later episodes
    # occupy non-adjacent, non-increasing pages.
    storage = EpisodeStorage(16, 2, 2, 2, horizon=10, page=2)
    info = {}
    lengths = [3, 5, 2, 6, 4, 5, 3, 7, 1, 4]
    for i, length in enumerate(lengths):
        while not storage.fits(length):
            old = int(storage.live_episodes()[0])
            storage.evict(old)
            del info[old]
        rewards = [(i * 7 + j * 3) % 5 - 2 for j in range(length)]
        success = i % 2 == 0
        ep = storage.insert(make_episode(rewards, obs_start=100 * i, success=success))
        info[ep] = (rewards, success, 100 * i)
    scattered = [
        ep
        for ep in info
        if np.any(np.diff(storage.episode_pages[ep, : -(-len(info[ep][0]) // 2)]) != 1)
    ]
    assert scattered, "the test should exercise episodes over non-adjacent pages"
    slots = storage.live[: storage.size].copy()
    t = _estimator(kind, n, ctx).targets(_sample(storage, slots))
    check_against_naive(kind, n, storage, t, slots, info, G)


# --------------------------------------------------------------------------- naive loop


ESTIMATORS = st.one_of(
    st.just(("one-step", None)),
    st.just(("longest", None)),
    st.tuples(st.just("n-step"), st.integers(1, 12)),
    st.tuples(st.just("avg-n"), st.integers(1, 10)),
)
EPISODES = st.lists(
    st.tuples(st.lists(st.integers(-3, 10), min_size=1, max_size=10), st.booleans()),
    min_size=1,
    max_size=6,
)


@settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    episodes=EPISODES,
    estimator=ESTIMATORS,
    gamma=st.sampled_from([0.5, 0.9, 1.0]),
    page=st.sampled_from([1, 2, 4, 32]),
    capacity=st.integers(10, 30),
)
def test_estimators_match_a_naive_loop(ctx, episodes, estimator, gamma, page, capacity):
    ctx = SimpleNamespace(**{**vars(ctx), "gamma": gamma})
    kind, n = estimator
    storage = EpisodeStorage(capacity, 2, 2, 2, horizon=10, page=page)
    info = {}
    for i, (rewards, success) in enumerate(episodes):
        while not storage.fits(len(rewards)):
            old = int(storage.live_episodes()[0])
            storage.evict(old)
            del info[old]
        ep = storage.insert(make_episode(rewards, obs_start=100 * i, success=success))
        info[ep] = (rewards, success, 100 * i)
    slots = storage.live[: storage.size].copy()
    t = _estimator(kind, n, ctx).targets(_sample(storage, slots))
    check_against_naive(kind, n, storage, t, slots, info, gamma)


# --------------------------------------------------------------------------- configs


@pytest.mark.parametrize(
    ("config", "bad"),
    [
        (NStepConfig, {"n": 0}),
        (AverageNStepConfig, {"n": 0}),
        (NStepConfig, {"m": 3}),
        (LongestConfig, {"n": 3}),
    ],
)
def test_configs_reject_bad_options(config, bad):
    with pytest.raises(ValidationError):
        config(**bad)


@pytest.mark.parametrize(
    ("cls", "default"), [(NStepReturns, 5), (AverageNStepReturns, 8), (LongestNStepReturns, None)]
)
def test_configs_are_described_and_defaults_match_the_spec(cls, default):
    assert cls.__doc__.strip().splitlines()[0]
    fields = cls.Config.model_fields
    assert all(f.description for f in fields.values())
    if default is not None:
        assert cls.Config().n == default
