"""Replay buffers: retention, samplers and splits, against values worked out by hand.

Every expected number below is computed in the test (or written out), never by the code
under test. Chi-square critical values are for a 0.1% false-alarm rate, from the table.
"""

from __future__ import annotations

import copy
import importlib
import math
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import make_episode
from etgl_cli.errors import UserError
from etgl_cli.seeding import component_rng, component_seed
from etgl_cli.storage import EpisodeStorage

# The entry points the registry will list (name -> "module:Class").
ENTRY_POINTS = {
    "fifo": "etgl_plugins.buffers.fifo:FIFOBuffer",
    "reservoir": "etgl_plugins.buffers.reservoir:ReservoirBuffer",
    "gdrb": "etgl_plugins.buffers.gdrb:GDRBuffer",
    "rs-drb": "etgl_plugins.buffers.rs_drb:RSDRBuffer",
    "cer": "etgl_plugins.buffers.cer:CERBuffer",
    "per": "etgl_plugins.buffers.per:PERBuffer",
}

# Small capacities so that eviction (and the page limit) is exercised constantly.
SMALL = {
    "fifo": {"capacity": 40},
    "reservoir": {"capacity": 40},
    "gdrb": {"beta_capacity": 40, "e_capacity": 20},
    "gdrb-fifo": {"beta_capacity": 40, "e_capacity": 20, "beta_retention": "fifo"},
    "gdrb-random": {"beta_capacity": 40, "e_capacity": 20, "beta_retention": "random"},
    "rs-drb": {"capacity": 30},
    "cer": {"capacity": 40},
    "per": {"capacity": 40},
}

# chi-square critical values at p = 0.001 (standard table)
CHI2_999 = {6: 22.458, 7: 24.322}


def buffer_class(name: str):
    module, cls = ENTRY_POINTS[name.removesuffix("-fifo").removesuffix("-random")].split(":")
    return getattr(importlib.import_module(module), cls)


class FakeAlgorithm:
    """Stands in for DDPG: reports a chosen policy change and records what it was asked."""

    def __init__(self, change: float = 0.05) -> None:
        self.change = change
        self.calls: list[np.ndarray] = []

    def policy_change(self, inputs: np.ndarray) -> float:
        self.calls.append(inputs)
        return self.change


def make_ctx(seed: int = 0, horizon: int = 10, algorithm=None):
    return SimpleNamespace(
        obs_dim=2,
        goal_dim=2,
        act_dim=2,
        horizon=horizon,
        gamma=0.9,
        action_low=np.array([-1, -1], np.float32),
        action_high=np.array([1, 1], np.float32),
        rng=lambda name: component_rng(seed, name),
        seed_for=lambda name: component_seed(seed, name),
        goal_fns=None,
        reward_bonus=None,
        total_frames=1000,
        capabilities=frozenset(),
        algorithm=algorithm if algorithm is not None else FakeAlgorithm(),
    )


def build(name: str, seed: int = 0, options: dict | None = None, **kw):
    cls = buffer_class(name)
    opts = SMALL[name] if options is None else options
    return cls(cls.Config(**opts), make_ctx(seed, **kw))


def tagged_episode(tag: int, length: int, success=False, exploratory=None, obs_start=0.0):
    """Reward = the episode's tag on every step; obs[:, 0] = obs_start + step index."""
    ep = make_episode([float(tag)] * length, obs_start=obs_start, success=success)
    if exploratory is not None:
        ep.exploratory = np.asarray(exploratory, bool)
    return ep


def random_episodes(rng: np.random.Generator, count: int, start_tag: int = 0, horizon=10):
    out = []
    for i in range(count):
        length = int(rng.integers(1, horizon + 1))
        flags = rng.random(length) < 0.5
        out.append(tagged_episode(start_tag + i, length, bool(rng.random() < 0.4), flags))
    return out


def storages(buffer) -> list:
    return [v for v in vars(buffer).values() if isinstance(v, EpisodeStorage)]


def assert_same_state(a, b, path="state"):
    """Nested plain-data equality (arrays, lists, numbers, dicts)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for key in a:
            assert_same_state(a[key], b[key], f"{path}.{key}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert np.array_equal(np.asarray(a), np.asarray(b)), path
    else:
        assert a == b, path


def without_rng(state):
    if isinstance(state, dict):
        return {k: without_rng(v) for k, v in state.items() if k != "rng"}
    return state


def assert_same_samples(xs, ys):
    assert len(xs) == len(ys)
    for x, y in zip(xs, ys, strict=True):
        assert x.source == y.source
        assert np.array_equal(x.slots, y.slots)
        assert np.array_equal(x.goals, y.goals)
        assert np.array_equal(x.relabelled, y.relabelled)
        assert (x.weights is None) == (y.weights is None)
        if x.weights is not None:
            assert np.array_equal(x.weights, y.weights)


# --------------------------------------------------------------------------- every buffer


@pytest.mark.parametrize("name", list(ENTRY_POINTS))
def test_default_config_validates_and_is_described(name):
    cls = buffer_class(name)
    config = cls.Config.model_validate({})
    assert config == cls.Config()
    for field_name, info in cls.Config.model_fields.items():
        assert info.description, f"{name}.{field_name} has no description"
    with pytest.raises(ValueError):
        cls.Config.model_validate({"no_such_option": 1})
    assert cls.__doc__.strip().splitlines()[0]
    assert importlib.import_module(cls.__module__).__doc__


@pytest.mark.parametrize("name", list(SMALL))
def test_no_sampled_window_reads_an_evicted_transition(name):
    buffer = build(name)
    data_rng = np.random.default_rng(11)
    for episode in random_episodes(data_rng, 150):
        buffer.add_episode(episode)
        samples = buffer.sample_batches(3, 16, float(data_rng.random()))
        assert len(samples) == 3
        for sample in samples:
            s = sample.storage
            ep, step = s.slot_episode[sample.slots], s.slot_step[sample.slots]
            assert (ep >= 0).all() and (s.order[ep] >= 0).all()
            rem = s.remaining(sample.slots)
            assert (rem >= 1).all() and (step + rem == s.episode_length[ep]).all()
            window, valid = s.window(sample.slots, rem)
            offsets = np.arange(window.shape[1])[None, :]
            # bookkeeping: every slot of the window belongs to the sampled episode, in order
            assert (s.slot_episode[window] == ep[:, None]).all()
            assert (s.slot_step[window][valid] == (step[:, None] + offsets)[valid]).all()
            # content: the tag and the step index written at insertion are still there
            assert (s.reward[window] == s.reward[sample.slots][:, None]).all()
            obs0 = s.obs[sample.slots, 0][:, None]
            assert (s.obs[window, 0][valid] == (obs0 + offsets)[valid]).all()
        for s in storages(buffer):
            assert len(s) <= s.capacity
            live = np.zeros(len(s.reward), bool)
            live[s.live[: s.size]] = True
            assert (live == (s.slot_episode >= 0)).all()
        if name == "per":  # freed slots have priority 0, stored ones a positive one
            prio = buffer.tree.values()
            assert (prio[~live] == 0).all() and (prio[live] > 0).all()


@pytest.mark.parametrize("name", list(SMALL))
def test_sampling_never_changes_what_is_stored(name):
    buffer = build(name)
    for episode in random_episodes(np.random.default_rng(2), 30):
        buffer.add_episode(episode)
    before = copy.deepcopy(buffer.state_dict())
    buffer.sample_batches(5, 32, 0.5)
    assert_same_state(without_rng(before), without_rng(buffer.state_dict()))


@pytest.mark.parametrize("name", list(SMALL))
def test_state_dict_round_trip_gives_identical_samples(name):
    first, second = (
        random_episodes(np.random.default_rng(3), 40, 0),
        random_episodes(np.random.default_rng(4), 20, 100),
    )
    saved, reference = build(name, seed=5), build(name, seed=5)
    for buffer in (saved, reference):
        for episode in first:
            buffer.add_episode(episode)
        samples = buffer.sample_batches(2, 8, 0.3)
        buffer.feedback(samples[0], np.linspace(-2, 2, 8))
    state = saved.state_dict()
    snapshot = copy.deepcopy(state)
    for episode in second:  # the saved state must not follow the live buffer
        saved.add_episode(episode)
    saved.sample_batches(2, 8, 0.9)
    assert_same_state(snapshot, state)

    restored = build(name, seed=99)
    restored.load_state_dict(state)
    assert_same_state(reference.state_dict(), restored.state_dict())
    assert_same_samples(reference.sample_batches(3, 16, 0.4), restored.sample_batches(3, 16, 0.4))
    for buffer in (reference, restored):
        for episode in second:
            buffer.add_episode(episode)
    a, b = reference.sample_batches(3, 16, 0.7), restored.sample_batches(3, 16, 0.7)
    assert_same_samples(a, b)
    td = np.arange(16) - 8.0
    reference.feedback(a[0], td)
    restored.feedback(b[0], td)
    assert_same_samples(reference.sample_batches(2, 16, 1.0), restored.sample_batches(2, 16, 1.0))
    assert_same_state(reference.state_dict(), restored.state_dict())


# --------------------------------------------------------------------------- GDRB


@pytest.mark.parametrize(
    ("count", "progress", "n_beta"),
    [
        (10, 0.0, 10),  # tau_beta = 1
        (10, 0.35, 6),  # floor(6.5)
        (10, 0.3, 7),  # floor(7)
        (10, 0.8, 2),  # floor(2), though (1 - 0.8) * 10 = 1.999... in floating point
        (20, 0.9, 2),  # floor(2), though (1 - 0.9) * 20 = 1.999...
        (10, 0.95, 1),  # max(floor(0.5), 1)
        (10, 1.0, 1),  # max(floor(0), 1)
        (20, 0.5, 10),
        (20, 0.33, 13),  # floor(13.4)
        (1, 0.0, 1),
        (1, 0.7, 1),
        (3, 0.5, 1),  # floor(1.5)
    ],
)
def test_gdrb_split_follows_eq_4_2(count, progress, n_beta):
    buffer = build("gdrb", options={})
    buffer.add_episode(tagged_episode(1, 5, success=False))
    buffer.add_episode(tagged_episode(2, 4, success=True))
    samples = buffer.sample_batches(count, 8, progress)
    sources = [s.source for s in samples]
    assert sources == ["D_beta"] * n_beta + ["D_e"] * (count - n_beta)
    for s in samples:
        assert s.storage is (buffer.beta if s.source == "D_beta" else buffer.e)


@pytest.mark.parametrize("progress", [0.0, 0.5, 0.9, 1.0])
def test_gdrb_draws_everything_from_d_beta_while_d_e_is_empty(progress):
    buffer = build("gdrb", options={})
    for tag in range(5):
        buffer.add_episode(tagged_episode(tag, 6, success=False))
    assert len(buffer.e) == 0
    samples = buffer.sample_batches(10, 8, progress)
    assert [s.source for s in samples] == ["D_beta"] * 10


def test_gdrb_d_e_holds_successful_episodes_only():
    buffer = build("gdrb", options={"e_capacity": 1000, "beta_capacity": 1000})
    rng = np.random.default_rng(0)
    successes, total = [], 0
    for tag in range(60):
        length, success = int(rng.integers(1, 11)), bool(rng.random() < 0.3)
        buffer.add_episode(tagged_episode(tag, length, success=success))
        total += length
        if success:
            successes.append((tag, length))
    e = buffer.e
    stored = e.reward[e.live[: e.size]]
    assert sorted(set(stored.tolist())) == [float(t) for t, _ in successes]
    assert len(e) == sum(length for _, length in successes)
    assert e.episode_success[e.live_episodes()].all()
    assert len(buffer.beta) == total  # below capacity, D_beta keeps every episode


def test_gdrb_d_e_takes_the_envs_success_not_the_way_the_episode_ended():
    # success is info["is_success"] at the last step (gdrb.py): a continuing task's episode
    # whose time ran out at the goal enters D_e; a failure termination never does.
    buffer = build("gdrb", options={"e_capacity": 1000, "beta_capacity": 1000})
    at_goal_when_time_ran_out = make_episode([1.0] * 4, success=True, truncated=True)
    at_goal_when_time_ran_out.terminated[:] = False
    fell = make_episode([2.0] * 3, success=False, truncated=False)
    fell.terminated[-1] = True
    buffer.add_episode(at_goal_when_time_ran_out)
    buffer.add_episode(fell)
    e = buffer.e
    assert e.reward[e.live[: e.size]].tolist() == [1.0] * 4
    assert len(buffer.beta) == 7


def test_gdrb_d_e_is_fifo_and_d_beta_may_be_fifo():
    # 20-step episodes fill whole 32-row pages' worth of transitions, so capacity binds
    options = {"beta_capacity": 160, "e_capacity": 80, "beta_retention": "fifo"}
    buffer = build("gdrb", options=options, horizon=20)
    for tag in range(20):
        buffer.add_episode(tagged_episode(tag, 20, success=tag % 2 == 0))
    beta_tags = sorted(set(buffer.beta.reward[buffer.beta.live[: buffer.beta.size]].tolist()))
    e_tags = sorted(set(buffer.e.reward[buffer.e.live[: buffer.e.size]].tolist()))
    assert beta_tags == [float(t) for t in range(12, 20)]  # the newest 8 x 20 = 160
    assert e_tags == [12.0, 14.0, 16.0, 18.0]  # the newest 4 successful ones


# --------------------------------------------------------------------------- reservoir


def reservoir_trials(buffer_name, reps=100, episodes=250, capacity=2000, horizon=64):
    """Per episode over all repetitions: insertion index, length, whether it was kept.

    Lengths are uniform on 1..64 (mean 32.5, so transitions, not the storage's 32-row pages,
    are what fills it): 250 episodes are about 8125 transitions for 2000 places.
    """
    index, lengths, kept = [], [], []
    for rep in range(reps):
        buffer = build(buffer_name, seed=rep, options={"capacity": capacity}, horizon=horizon)
        lens = np.random.default_rng(10_000 + rep).integers(1, horizon + 1, episodes)
        for tag, length in enumerate(lens):
            buffer.add_episode(tagged_episode(tag, int(length)))
        s = buffer.storage
        assert capacity - horizon < len(s) <= capacity  # full, to within one episode
        alive = np.zeros(episodes, bool)
        alive[np.unique(s.reward[s.live[: s.size]]).astype(int)] = True
        index.append(np.arange(episodes))
        lengths.append(lens)
        kept.append(alive)
    return np.concatenate(index), np.concatenate(lengths), np.concatenate(kept)


def chi_square_by_group(group: np.ndarray, kept: np.ndarray) -> tuple[float, int]:
    """Chi-square of kept counts per group against a common keep rate; (statistic, df)."""
    values = np.unique(group)
    n = np.array([(group == v).sum() for v in values], float)
    observed = np.array([kept[group == v].sum() for v in values], float)
    expected = n * kept.mean()
    return float(((observed - expected) ** 2 / expected).sum()), len(values) - 1


def test_reservoir_keeps_every_transition_about_equally_likely():
    # A transition is kept iff its episode is, so equal per-transition retention means equal
    # per-episode retention whatever the episode's insertion time and length. Counting
    # episodes (not transitions) keeps the counts free of within-episode clustering.
    index, lengths, kept = reservoir_trials("reservoir")
    stat, df = chi_square_by_group(index * 8 // 250, kept)  # 8 bins of insertion time
    assert df == 7 and stat < CHI2_999[7], stat
    stat, df = chi_square_by_group((lengths - 1) // 8, kept)  # lengths 1-8, ..., 57-64
    assert df == 7 and stat < CHI2_999[7], stat
    # short episodes are not favoured: retention of 1-16 vs 49-64 step episodes
    short, long = kept[lengths <= 16].mean(), kept[lengths >= 49].mean()
    assert abs(short / long - 1) < 0.08, (short, long)
    # and about capacity / transitions seen are kept: 2000 / (250 * 32.5)
    assert abs(kept.mean() - 2000 / 8125) < 0.01


def test_the_uniformity_check_detects_a_recency_bias():
    index, _, kept = reservoir_trials("fifo", reps=5)
    stat, df = chi_square_by_group(index * 8 // 250, kept)
    assert stat > 10 * CHI2_999[df]


def test_the_uniformity_check_detects_a_length_bias(monkeypatch):
    # The tempting adaptation: accept with probability capacity / seen and evict episodes
    # drawn in proportion to their length. Each transition is then evicted with probability
    # proportional to its episode's length, so short episodes survive longer.
    from etgl_plugins.buffers import retention

    class LengthProportional(retention.ReservoirRetention):
        seen = 0

        def add(self, episode):
            self.seen += len(episode)
            s = self.storage
            if not s.fits(len(episode)):
                if self.rng.random() >= s.capacity / self.seen:
                    return None
                while not s.fits(len(episode)):
                    eps = s.live_episodes()
                    weight = s.episode_length[eps] / s.episode_length[eps].sum()
                    s.evict(int(self.rng.choice(eps, p=weight)))
            return s.insert(episode)

    monkeypatch.setitem(retention.RETENTIONS, "reservoir", LengthProportional)
    _, lengths, kept = reservoir_trials("reservoir", reps=10)
    stat, df = chi_square_by_group((lengths - 1) // 8, kept)
    assert stat > 10 * CHI2_999[df]
    assert kept[lengths <= 16].mean() > 2 * kept[lengths >= 49].mean()


def test_reservoir_keeps_everything_until_full():
    buffer = build("reservoir", options={"capacity": 200}, horizon=20)
    for tag in range(10):
        buffer.add_episode(tagged_episode(tag, 20))
    assert len(buffer) == 200 and buffer.storage.num_episodes == 10
    buffer.add_episode(tagged_episode(10, 20))  # one of the 11 goes
    assert len(buffer) == 200 and buffer.storage.num_episodes == 10


# Tags of the batches each buffer drew, recorded before FIFO, reservoir and CER became one
# class over ``make_retention``: the same seed must give the same samples after it.
PINNED_DRAWS = {
    "cer": [
        [7, 7, 7, 8, 8, 9],
        [9, 8, 6, 6, 4, 9],
        [18, 17, 14, 13, 16, 19],
        [14, 18, 13, 17, 16, 19],
        [22, 24, 25, 23, 29, 29],
        [29, 23, 24, 25, 25, 29],
    ],
    "fifo": [
        [7, 7, 7, 8, 8, 6],
        [9, 8, 6, 6, 4, 6],
        [18, 17, 14, 13, 16, 16],
        [14, 18, 13, 17, 16, 14],
        [22, 24, 25, 23, 29, 23],
        [29, 23, 24, 25, 25, 25],
    ],
    "reservoir": [
        [0, 0, 4, 7, 4, 0],
        [7, 7, 8, 0, 8, 7],
        [11, 11, 7, 7, 15, 7],
        [7, 4, 8, 4, 11, 8],
        [20, 7, 20, 20, 8, 4],
        [8, 4, 7, 17, 8, 27],
    ],
}


@pytest.mark.parametrize("name", sorted(PINNED_DRAWS))
def test_fifo_reservoir_and_cer_draw_the_pinned_samples_for_a_seed(name):
    buffer = build(name, seed=3)
    drawn = []
    for i, episode in enumerate(random_episodes(np.random.default_rng(7), 30)):
        buffer.add_episode(episode)
        if i % 10 == 9:
            for sample in buffer.sample_batches(2, 6, 0.5):
                drawn.append([int(t) for t in sample.storage.reward[sample.slots]])
    assert drawn == PINNED_DRAWS[name]


@pytest.mark.parametrize("name", ["fifo", "cer"])
def test_a_checkpoint_from_before_its_retention_was_saved_still_loads(name):
    # FIFO and CER checkpoints written before they shared a class hold no "retention"
    source = build(name, seed=1)
    for episode in random_episodes(np.random.default_rng(2), 12):
        source.add_episode(episode)
    state = copy.deepcopy(source.state_dict())
    del state["retention"]
    loaded = build(name, seed=5)
    loaded.load_state_dict(state)
    assert_same_samples(source.sample_batches(3, 6, 0.5), loaded.sample_batches(3, 6, 0.5))


# --------------------------------------------------------------------------- CER


def test_cer_every_batch_holds_the_newest_transition():
    buffer = build("cer")
    rng = np.random.default_rng(4)
    for tag in range(60):
        length = int(rng.integers(1, 11))
        buffer.add_episode(tagged_episode(tag, length))
        for sample in buffer.sample_batches(4, 8, 0.5):
            s, last = sample.storage, sample.slots[-1]
            assert s.reward[last] == tag and s.slot_step[last] == length - 1
            assert s.obs[last, 0] == length - 1  # the episode's last step
            assert np.array_equal(sample.goals[-1], s.desired[last])
            assert len(sample.slots) == 8


# --------------------------------------------------------------------------- PER


def test_sum_tree_matches_brute_force():
    from etgl_plugins.buffers.sum_tree import SumTree

    rng = np.random.default_rng(0)
    size = 37  # not a power of two
    prio = rng.integers(0, 6, size).astype(float)  # integers: sums are exact
    prio[[0, 5, 36]] = 0.0  # zero leaves, including the first and the last
    tree = SumTree(size)
    tree.update(np.arange(size), prio)
    assert tree.total == prio.sum()
    # every internal node is the sum of the leaves below it
    for node in range(1, tree.leaves):
        lo, hi = node, node + 1
        while lo < tree.leaves:
            lo, hi = 2 * lo, 2 * hi
        assert tree.tree[node] == prio[lo - tree.leaves : hi - tree.leaves].sum()
    # prefix-sum search at every integer and half-integer point of [0, total)
    values = np.arange(0, prio.sum(), 0.5)
    brute = np.searchsorted(np.cumsum(prio), values, side="right")
    assert np.array_equal(tree.find(values), brute)
    assert (prio[tree.find(values)] > 0).all()
    # past the end (rounding) still lands on the last positive leaf, never on a zero one
    assert tree.find(np.array([prio.sum(), prio.sum() + 1.0])).tolist() == [35, 35]
    # update some leaves (one repeated: the last value wins) and search again
    tree.update(np.array([3, 5, 5, 20]), np.array([7.0, 1.0, 2.0, 0.0]))
    prio[[3, 5, 20]] = [7.0, 2.0, 0.0]
    assert tree.total == prio.sum()
    values = np.arange(0, prio.sum(), 0.5)
    assert np.array_equal(tree.find(values), np.searchsorted(np.cumsum(prio), values, side="right"))
    # rebuilding from the leaves gives the same tree
    copy_tree = SumTree(size)
    copy_tree.values()[:] = prio
    copy_tree.rebuild()
    assert np.array_equal(copy_tree.tree, tree.tree)


def test_sum_tree_sampling_frequencies_follow_priorities():
    from etgl_plugins.buffers.sum_tree import SumTree

    prio = np.array([0, 1, 2, 3, 0, 4, 5, 0, 6, 9], float)  # total 30
    tree = SumTree(len(prio))
    tree.update(np.arange(len(prio)), prio)
    rng = np.random.default_rng(1)
    draws = np.concatenate([tree.sample(rng, 64) for _ in range(500)])
    counts = np.bincount(draws, minlength=len(prio))
    assert (counts[prio == 0] == 0).all()
    positive = prio > 0
    expected = len(draws) * prio[positive] / 30.0
    stat = ((counts[positive] - expected) ** 2 / expected).sum()
    assert stat < CHI2_999[6], stat  # 7 positive leaves: 6 degrees of freedom


def test_per_priorities_and_importance_weights():
    import torch

    buffer = build("per", options={"capacity": 100, "alpha": 0.5, "beta0": 0.4})
    buffer.add_episode(tagged_episode(0, 4))
    s = buffer.storage
    slots = np.sort(s.live[:4])
    assert np.allclose(buffer.tree.get(slots), 1.0)  # max priority 1 at the start
    # feedback: priorities |td| + eps, stored to the power alpha
    sample = buffer.sample_batches(1, 4, 0.0)[0]
    td = torch.tensor([3.0, -1.0, 0.0, 8.0])
    buffer.feedback(sample, td)
    expected = {
        int(k): (abs(v) + 1e-6) ** 0.5 for k, v in zip(sample.slots, td.tolist(), strict=True)
    }
    for slot, value in expected.items():  # a repeated slot keeps its last value
        assert buffer.tree.get(np.array([slot]))[0] == pytest.approx(value)
    # a new episode gets the largest priority seen so far: |8| + eps
    buffer.add_episode(tagged_episode(1, 2))
    new = s.live[4:6]
    assert np.allclose(buffer.tree.get(new), (8.0 + 1e-6) ** 0.5)
    # weights (N P(i))^-beta / max over the batch, beta = 0.4 + 0.6 * 0.5 = 0.7
    assert buffer.beta(0.0) == pytest.approx(0.4) and buffer.beta(1.0) == 1.0
    sample = buffer.sample_batches(1, 64, 0.5)[0]
    leaf = buffer.tree.get(sample.slots)
    w = (6 * leaf / buffer.tree.values().sum()) ** -0.7
    assert sample.weights.dtype == np.float32
    assert np.allclose(sample.weights, w / w.max(), rtol=1e-6)


def test_per_zeroes_evicted_slots_and_never_samples_them():
    buffer = build("per", options={"capacity": 10})
    buffer.add_episode(tagged_episode(0, 8))
    old = buffer.storage.live[:8].copy()
    buffer.add_episode(tagged_episode(1, 5))  # evicts episode 0
    s = buffer.storage
    freed = old[s.slot_episode[old] < 0]
    assert len(freed) >= 3 and (buffer.tree.get(freed) == 0).all()
    assert buffer.tree.total == pytest.approx(5.0)  # five new slots at max priority 1
    draws = np.concatenate([x.slots for x in buffer.sample_batches(20, 32, 0.0)])
    assert (s.reward[draws] == 1.0).all()


# --------------------------------------------------------------------------- RS-DRB


def test_rs_drb_splits_an_episode_into_runs_of_one_kind():
    from etgl_plugins.buffers.rs_drb import split_runs

    flags = [False, False, True, True, True, False, False, False]
    episode = tagged_episode(3, 8, success=True, exploratory=flags)
    runs = split_runs(episode)
    assert [(kind, len(run)) for kind, run in runs] == [(False, 2), (True, 3), (False, 3)]
    assert [run.obs[:, 0].tolist() for _, run in runs] == [[0, 1], [2, 3, 4], [5, 6, 7]]
    # runs cut by a switch bootstrap at their end; the last keeps the episode's ending
    assert [(run.truncated, run.success) for _, run in runs] == [
        (True, False),
        (True, False),
        (False, True),
    ]
    assert [run.terminated.tolist() for _, run in runs][-1] == [False, False, True]
    assert not any(run.terminated.any() for _, run in runs[:-1])


def test_rs_drb_routes_policy_and_exploratory_steps():
    buffer = build("rs-drb", options={"capacity": 1000})
    rng = np.random.default_rng(5)
    n_policy = n_explore = 0
    for episode in random_episodes(rng, 30):
        buffer.add_episode(episode)
        n_explore += int(episode.exploratory.sum())
        n_policy += len(episode) - int(episode.exploratory.sum())
    exploit, explore = buffer.exploit, buffer.explore
    assert len(exploit) == n_policy and len(explore) == n_explore
    assert not exploit.exploratory[exploit.live[: exploit.size]].any()
    assert explore.exploratory[explore.live[: explore.size]].all()


@pytest.mark.parametrize(
    ("change", "n_explore"),
    [
        (0.0, 1),  # share 0, raised to min_explore_share 0.1: floor(1 + 1/2)
        (0.05, 5),  # change = change_scale: share 1/2
        (0.15, 8),  # 0.15 / 0.2 = 0.75: floor(7.5 + 1/2) (7.4999... in floating point)
        (1.0, 9),  # 1 / 1.05 = 0.952, capped at 0.9
    ],
)
def test_rs_drb_share_follows_the_policy_change(change, n_explore):
    algorithm = FakeAlgorithm(change)
    buffer = build("rs-drb", options={}, algorithm=algorithm)
    buffer.add_episode(tagged_episode(0, 6, exploratory=[False] * 6))
    buffer.add_episode(tagged_episode(1, 6, exploratory=[True] * 6, obs_start=100))
    samples = buffer.sample_batches(10, 8, 0.5)
    assert [s.source for s in samples] == ["explore"] * n_explore + ["exploit"] * (10 - n_explore)
    (inputs,) = algorithm.calls  # one probe per update phase, on exploitation states
    assert inputs.shape == (256, 4) and inputs.dtype == np.float32
    assert set(inputs[:, 0].tolist()) <= set(range(6))  # not the exploratory obs 100..105


def test_rs_drb_falls_back_to_the_side_that_has_data():
    algorithm = FakeAlgorithm(0.05)
    only_policy = build("rs-drb", options={}, algorithm=algorithm)
    only_policy.add_episode(tagged_episode(0, 5, exploratory=[False] * 5))
    assert {s.source for s in only_policy.sample_batches(6, 4, 0.0)} == {"exploit"}
    only_explore = build("rs-drb", options={}, algorithm=algorithm)
    only_explore.add_episode(tagged_episode(0, 5, exploratory=[True] * 5))
    assert {s.source for s in only_explore.sample_batches(6, 4, 0.0)} == {"explore"}
    assert algorithm.calls == []  # nothing to balance, no probe


def test_rs_drb_needs_an_algorithm_that_reports_policy_change():
    cls = buffer_class("rs-drb")
    ctx = make_ctx()
    ctx.algorithm = object()
    with pytest.raises(UserError, match="policy_change"):
        cls(cls.Config(), ctx)
    with pytest.raises(ValueError):
        cls.Config(min_explore_share=0.8, max_explore_share=0.2)


def test_chi_square_table_values_are_the_ones_used():
    # sanity of the hand-written table: Wilson-Hilferty approximation of the 0.999 quantile
    for df, value in CHI2_999.items():
        z = 3.090232  # standard normal 0.999 quantile
        approx = df * (1 - 2 / (9 * df) + z * math.sqrt(2 / (9 * df))) ** 3
        assert abs(approx - value) / value < 0.02


def test_evicting_from_an_empty_storage_that_cannot_fit_says_so():
    from etgl_plugins.buffers.episodes import evict_oldest_until_fits

    storage = EpisodeStorage(4, 2, 2, 2, horizon=10, page=4)
    storage.insert(make_episode([0.0, 0.0, 0.0]))
    evict_oldest_until_fits(storage, 4)  # the 3-step episode goes, 4 steps fit
    assert storage.num_episodes == 0 and storage.fits(4)
    with pytest.raises(ValueError, match="does not fit in an empty storage of 4"):
        evict_oldest_until_fits(storage, 5)


@pytest.mark.parametrize(
    ("progress", "from_e"),
    [(0.0, 0), (0.05, 0), (0.1, 1), (0.19, 1), (0.5, 5), (0.95, 9), (1.0, 10)],
)
def test_gdrb_authors_share_is_floor_of_progress_times_c(progress, from_e):
    # The authors' code: the first floor(10 x progress) of the 10 updates read D_e, so none
    # before a tenth of the run; the thesis's Eq. 4.2 gives one from the first success.
    buffer = build("gdrb", options={"e_share": "authors"})
    buffer.add_episode(tagged_episode(1, 5, success=False))
    buffer.add_episode(tagged_episode(2, 4, success=True))
    sources = [s.source for s in buffer.sample_batches(10, 8, progress)]
    assert sources == ["D_beta"] * (10 - from_e) + ["D_e"] * from_e
    thesis = build("gdrb", options={})
    thesis.add_episode(tagged_episode(1, 5, success=False))
    thesis.add_episode(tagged_episode(2, 4, success=True))
    if 0 < progress < 0.1:
        assert [s.source for s in thesis.sample_batches(10, 8, progress)].count("D_e") == 1
