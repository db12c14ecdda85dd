"""Episode storage: paged layout, windows inside episodes, whole-episode eviction."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import make_episode
from etgl_cli.storage import EpisodeBuilder, EpisodeStorage


def test_insert_and_windows_follow_the_episode_across_pages():
    storage = EpisodeStorage(capacity=100, obs_dim=2, goal_dim=2, act_dim=2, horizon=10, page=4)
    storage.insert(make_episode([1, 2, 3], obs_start=100))
    ep = storage.insert(make_episode([-1] * 10, obs_start=0))  # spans 3 pages of 4
    assert len(storage) == 13 and storage.num_episodes == 2
    first = storage._slots(ep, np.array([0]))
    window, valid = storage.window(first, np.array([10]))
    # Reading along the window gives the episode's observations in order: 0..9.
    assert storage.obs[window[0], 0].tolist() == list(range(10))
    assert valid.all()
    # A shorter window pads with its last slot and marks the rest invalid.
    window, valid = storage.window(first, np.array([3]))
    assert window.shape == (1, 3) and valid.all()
    assert storage.remaining(first).tolist() == [10]


def test_fifo_style_eviction_frees_pages_and_keeps_others_intact():
    storage = EpisodeStorage(capacity=12, obs_dim=2, goal_dim=2, act_dim=2, horizon=10, page=4)
    a = storage.insert(make_episode([1] * 5, obs_start=0))
    storage.insert(make_episode([2] * 5, obs_start=50))
    assert not storage.fits(5)
    storage.evict(a)
    assert storage.fits(5) and len(storage) == 5
    storage.insert(make_episode([3] * 5, obs_start=80))
    # Every live slot belongs to a live episode and no slot of the evicted one is sampled.
    slots = storage.sample_uniform(np.random.default_rng(0), 2000)
    assert set(np.unique(storage.reward[slots]).tolist()) == {2.0, 3.0}
    assert (storage.slot_episode[slots] >= 0).all()
    order = storage.live_episodes()
    assert storage.reward[storage._slots(order[0], np.array([0]))][0] == 2.0


def test_sampling_is_uniform_over_transitions_not_episodes():
    storage = EpisodeStorage(capacity=100, obs_dim=2, goal_dim=2, act_dim=2, horizon=10, page=4)
    storage.insert(make_episode([1] * 9))
    storage.insert(make_episode([0] * 1))
    slots = storage.sample_uniform(np.random.default_rng(1), 20000)
    share_long = storage.reward[slots].mean()
    assert abs(share_long - 0.9) < 0.01


def test_sampling_does_not_change_the_storage():
    storage = EpisodeStorage(capacity=50, obs_dim=2, goal_dim=2, act_dim=2, horizon=10)
    storage.insert(make_episode([1, 2, 3]))
    before = storage.state_dict()
    storage.sample_uniform(np.random.default_rng(0), 64)
    after = storage.state_dict()
    for key, value in before.items():
        assert np.array_equal(np.asarray(value), np.asarray(after[key])), key


def test_state_dict_round_trip():
    storage = EpisodeStorage(capacity=30, obs_dim=2, goal_dim=2, act_dim=2, horizon=10, page=4)
    for i in range(6):
        while not storage.fits(7):
            storage.evict(int(storage.live_episodes()[0]))
        storage.insert(make_episode([i] * 7, obs_start=10 * i))
    copy = EpisodeStorage(capacity=30, obs_dim=2, goal_dim=2, act_dim=2, horizon=10, page=4)
    copy.load_state_dict(storage.state_dict())
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    a, b = storage.sample_uniform(rng_a, 100), copy.sample_uniform(rng_b, 100)
    assert np.array_equal(a, b)
    assert np.array_equal(storage.obs[a], copy.obs[b])


def test_builder_refuses_an_episode_past_the_horizon():
    builder = EpisodeBuilder(2, 2, 2, horizon=2)
    obs = {"observation": np.zeros(2), "achieved_goal": np.zeros(2), "desired_goal": np.ones(2)}
    builder.append(obs, np.zeros(2), -1.0, obs, False)
    builder.append(obs, np.zeros(2), -1.0, obs, False)
    with pytest.raises(RuntimeError, match="horizon"):
        builder.append(obs, np.zeros(2), -1.0, obs, False)
    episode = builder.finish(truncated=True, success=False)
    assert len(episode) == 2 and episode.truncated


@pytest.mark.parametrize("page", [1, 2, 16])
def test_window_slots_are_the_page_table_rows_of_each_step(page):
    """Windows (by shift and mask) against the layout's definition: step s of an episode is
    row s % page of its page s // page, over episodes interleaved by evictions."""
    rng = np.random.default_rng(page)
    storage = EpisodeStorage(400, 2, 2, 2, horizon=60, page=page)
    live = []
    for _ in range(30):
        length = int(rng.integers(1, 61))
        while live and (rng.random() < 0.3 or not storage.fits(length)):
            storage.evict(live.pop(int(rng.integers(len(live)))))
        live.append(storage.insert(make_episode([-1] * length)))
    slots = storage.sample_uniform(rng, 64)
    lengths = np.maximum(1, (rng.random(64) * (storage.remaining(slots) + 1)).astype(np.int64))
    lengths = np.minimum(lengths, storage.remaining(slots))
    window, valid = storage.window(slots, lengths)
    for row, slot in enumerate(slots.tolist()):
        ep, t, k = storage.slot_episode[slot], storage.slot_step[slot], lengths[row]
        steps = np.minimum(np.arange(window.shape[1]), k - 1) + t
        expected = storage.episode_pages[ep, steps // page] * page + steps % page
        assert window[row].tolist() == expected.tolist()
        assert valid[row].tolist() == (np.arange(window.shape[1]) < k).tolist()


def test_a_page_size_that_is_no_power_of_two_is_refused():
    with pytest.raises(ValueError, match="power of two"):
        EpisodeStorage(100, 2, 2, 2, horizon=10, page=3)
