"""Data-integrity defects found by hand checks, each pinned by a test.

- Real-time trees leave unstored traversal steps inside an episode: no window may run across
  them (``EpisodeBuilder.cut``, segments in ``storage.py``).
- Count bonus "no cap" must survive the saved config.toml (``cap = "none"``).
- Under Gaussian noise, RS-DRB must see noisy actions as exploratory.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomllib
import torch
from typer.testing import CliRunner

from etgl_cli.build import build_components
from etgl_cli.cli import app
from etgl_cli.config import load_config_file, resolve
from etgl_cli.protocols import Sample
from etgl_cli.returns import window_returns
from etgl_cli.seeding import component_rng
from etgl_cli.storage import EpisodeBuilder, EpisodeStorage, segment_ends
from etgl_plugins.buffers.gdrb import GDRBConfig, GDRBuffer
from etgl_plugins.buffers.reservoir import ReservoirBuffer, ReservoirConfig
from etgl_plugins.buffers.rs_drb import split_runs
from etgl_plugins.explorers.gaussian import GaussianConfig, GaussianNoise
from etgl_plugins.relabellers.her import HERConfig, HERRelabeller

runner = CliRunner()
SHORT = [
    "--frames",
    "600",
    "--set",
    "schedule.warmup=200",
    "--eval-every",
    "600",
    "--set",
    "schedule.eval_episodes=1",
    "--set",
    "schedule.updates_per_episode=2",
    "--quiet",
]


def obs(x: float) -> dict[str, np.ndarray]:
    """A 2-D observation whose achieved goal is (x, x)."""
    point = np.array([x, x], np.float32)
    return {"observation": point, "achieved_goal": point, "desired_goal": np.full(2, 9, "f")}


def build_episode(steps: list[tuple[float, float, bool]], horizon: int = 10) -> EpisodeBuilder:
    """``steps``: (obs x, next obs x, stored) per env step; cut() at each unstored one, as
    the loop does. Rewards are the step's index + 1 in the env."""
    builder = EpisodeBuilder(2, 2, 2, horizon)
    for t, (x, nx, stored) in enumerate(steps):
        if stored:
            builder.append(obs(x), np.zeros(2, "f"), float(t + 1), obs(nx), False)
        else:
            builder.cut()
    return builder


# A walk 0 -> 1 -> 2, then two traversal steps (2 -> 5 -> 3, unstored), then 3 -> 4 -> 5 -> 6.
WALK = [
    (0, 1, True),
    (1, 2, True),
    (2, 5, False),
    (5, 3, False),
    (3, 4, True),
    (4, 5, True),
    (5, 6, True),
]


def stored_walk() -> tuple[EpisodeStorage, np.ndarray]:
    episode = build_episode(WALK).finish(truncated=True, success=False)
    storage = EpisodeStorage(100, 2, 2, 2, 10)
    ep = storage.insert(episode)
    return storage, storage.episode_slots(ep)


def test_builder_cut_marks_the_last_stored_step_before_a_gap():
    episode = build_episode(WALK).finish(truncated=True, success=False)
    assert len(episode) == 5
    assert episode.cut.tolist() == [False, True, False, False, False]
    assert episode.obs[:, 0].tolist() == [0, 1, 3, 4, 5]
    assert episode.next_obs[:, 0].tolist() == [1, 2, 4, 5, 6]
    # A cut before anything is stored, and a second cut in a row, change nothing.
    builder = build_episode([(0, 1, False), (1, 2, True), (2, 3, False), (3, 4, False)])
    assert builder.finish(True, False).cut.tolist() == [True]
    # reset() starts the next episode without old cuts.
    builder.reset()
    builder.append(obs(0), np.zeros(2, "f"), 0.0, obs(1), False)
    assert builder.finish(True, False).cut.tolist() == [False]


def test_segment_ends_by_hand():
    assert segment_ends(5, np.array([0, 1, 0, 0, 0], bool)).tolist() == [2, 2, 5, 5, 5]
    assert segment_ends(4, np.array([1, 0, 1, 1], bool)).tolist() == [1, 3, 3, 4]
    assert segment_ends(3, None).tolist() == [3, 3, 3]


def test_windows_stop_at_a_cut_and_bootstrap_from_its_next_state():
    storage, slots = stored_walk()
    assert storage.remaining(slots).tolist() == [2, 1, 3, 2, 1]
    # n = 3 from step 0: only steps 0 and 1 (rewards 1, 2), bootstrap from next_obs of step 1
    # (x = 2, the true next state) with gamma^2, as at a truncation.
    gamma = 0.5
    sample = Sample(storage, slots, storage.desired[slots], np.zeros(len(slots), bool))
    parts = window_returns(sample, np.full(len(slots), 3), gamma, None)
    # Rewards as stored: 1, 2 | 5, 6, 7 (env steps 3 and 4 were the traversal).
    expected = [1 + 0.5 * 2, 2, 5 + 0.5 * 6 + 0.25 * 7, 6 + 0.5 * 7, 7]
    assert parts.ret.tolist() == pytest.approx(expected)
    assert parts.discount.tolist() == pytest.approx([0.25, 0.5, 0.125, 0.25, 0.5])
    assert storage.next_obs[parts.bootstrap_slots, 0].tolist() == [2, 2, 6, 6, 6]
    # Every window reads consecutive transitions only.
    window, valid = storage.window(slots, storage.remaining(slots))
    for row, ok in zip(window, valid, strict=True):
        row = row[ok]
        assert (storage.next_obs[row[:-1]] == storage.obs[row[1:]]).all()


def test_a_cut_episode_stays_one_episode_for_buffers_her_and_checkpoints(ctx):
    episode = build_episode(WALK).finish(truncated=False, success=True)
    # GDRB: a successful episode enters D_e once, cuts kept.
    gdrb = GDRBuffer(GDRBConfig(beta_capacity=100, e_capacity=50), ctx)
    gdrb.add_episode(episode)
    for storage in (gdrb.beta, gdrb.e):
        assert storage.num_episodes == 1 and len(storage) == 5
        assert storage.remaining(storage.episode_slots(storage.live_episodes()[0])).tolist() == [
            2,
            1,
            3,
            2,
            1,
        ]
    # Reservoir retention counts one episode.
    reservoir = ReservoirBuffer(ReservoirConfig(capacity=100), ctx)
    reservoir.add_episode(episode)
    assert reservoir.storage.num_episodes == 1
    # HER future goals come from the whole episode, across the cut: the agent did reach them.
    storage = gdrb.beta
    slots = storage.episode_slots(storage.live_episodes()[0])
    rng = np.random.default_rng(0)
    futures = {int(storage.slot_step[storage.future_slots(slots[:1], rng)][0]) for _ in range(200)}
    assert futures == {0, 1, 2, 3, 4}
    her = HERRelabeller(HERConfig(k=4), _with_goal_fns(ctx))
    sample = her.relabel(Sample(storage, slots, storage.desired[slots], np.zeros(5, bool)))
    assert len(sample.slots) == 5
    # RS-DRB's runs keep the cut that falls inside them.
    episode.exploratory = np.array([False, False, False, True, True])
    runs = split_runs(episode)
    assert [r.cut.tolist() for _, r in runs] == [[False, True, False], [False, False]]
    # A checkpoint keeps the segments.
    state = gdrb.beta.state_dict()
    fresh = EpisodeStorage(100, 2, 2, 2, 10)
    fresh.load_state_dict(state)
    assert fresh.remaining(slots).tolist() == [2, 1, 3, 2, 1]


def _with_goal_fns(ctx):
    from etgl_cli.returns import GoalFunctions

    def reward(achieved, goal, info):
        return -(np.linalg.norm(achieved - goal, axis=-1) > 0.5).astype(np.float32)

    def terminated(achieved, goal, info):
        return np.linalg.norm(achieved - goal, axis=-1) <= 0.5

    ctx.goal_fns = GoalFunctions(reward, terminated)
    return ctx


def _trained(tmp_path: Path, name: str, *args: str) -> Any:
    """Train, then rebuild the run's components from its config.toml and load the buffer."""
    out = tmp_path / name
    result = runner.invoke(app, ["train", *args, *SHORT, "--out", str(out)])
    assert result.exit_code == 0, result.output
    config = resolve(file_data=load_config_file(out / "config.toml"))
    comps = build_components(config)
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    comps.buffer.load_state_dict(state["buffer"])
    return comps


def test_realtime_trees_never_put_a_window_across_a_traversal(tmp_path):
    comps = _trained(
        tmp_path, "rt", "--preset", "etgl-realtime", "--buffer", "fifo", "--returns", "longest"
    )
    storage = comps.buffer.storage
    gaps = pairs = 0
    for ep in storage.live_episodes():
        slots = storage.episode_slots(ep)
        ends = storage.slot_end[slots]
        for t in range(len(slots) - 1):
            a, b = slots[t], slots[t + 1]
            same_segment = ends[t] > t + 1
            continuous = np.array_equal(storage.next_obs[a], storage.obs[b])
            if same_segment:
                pairs += 1
                assert continuous, f"episode slot {ep}, step {t}: a gap inside a segment"
            elif not continuous:
                gaps += 1
    assert pairs > 100 and gaps > 10, (pairs, gaps)  # the run did traverse trees
    # Windows as sampled for an update never cross a cut.
    for sample in comps.buffer.sample_batches(4, 256, 0.5):
        slots = sample.slots
        window, valid = storage.window(slots, storage.remaining(slots))
        for j in range(window.shape[1] - 1):
            both = valid[:, j] & valid[:, j + 1]
            a, b = window[both, j], window[both, j + 1]
            assert (storage.next_obs[a] == storage.obs[b]).all()


def test_count_bonus_no_cap_survives_the_saved_config(tmp_path):
    comps = _trained(tmp_path, "nocap", "--preset", "ddpg-count", "--set", "explorer.cap=none")
    saved = tomllib.loads((tmp_path / "nocap" / "config.toml").read_text())
    assert saved["explorer"]["cap"] == "none"
    # The rebuilt explorer has no cap: an unseen cell gets beta / sqrt(initial_count).
    explorer = comps.explorer
    assert explorer.cap is None
    far = np.full((1, 1, 2), 1e6, np.float32)
    beta, initial = saved["explorer"]["beta"], saved["explorer"]["initial_count"]
    assert explorer.reward_bonus(far)[0, 0] == pytest.approx(beta / np.sqrt(initial))
    assert explorer.reward_bonus(far)[0, 0] > 0.1  # the default cap would have held it here
    # Feeding config.toml back reproduces the same config.
    again = runner.invoke(
        app, ["train", "--config", str(tmp_path / "nocap" / "config.toml"), "--print-config"]
    )
    assert again.exit_code == 0 and tomllib.loads(again.stdout)["explorer"]["cap"] == "none"


# --------------------------------------------------------------------------- Gaussian / RS-DRB


def test_gaussian_noise_is_exploratory_and_greedy_steps_are_not(ctx):
    def policy(o):
        return np.array([0.1, -0.2], np.float32)

    # p = 1 (DDPG): every action is the noisy one, drawn exactly as before (no coin).
    noise = GaussianNoise(GaussianConfig(sigma=0.3), ctx)
    rng = component_rng(0, "explorer")
    for _ in range(5):
        choice = noise.act(obs(0), policy)
        expected = np.clip(policy(None) + rng.standard_normal(2).astype("f") * 0.3, -1, 1)
        assert np.array_equal(choice.action, expected) and choice.exploratory
    # sigma = 0 adds nothing: the greedy action, not exploratory.
    choice = GaussianNoise(GaussianConfig(sigma=0.0), ctx).act(obs(0), policy)
    assert np.array_equal(choice.action, policy(None)) and not choice.exploratory
    # p = 0.25: a coin per step; greedy steps are exactly mu(s, g).
    mixed = GaussianNoise(GaussianConfig(sigma=0.3, noise_probability=0.25), ctx)
    choices = [mixed.act(obs(0), policy) for _ in range(2000)]
    noisy = np.array([c.exploratory for c in choices])
    assert 0.22 < noisy.mean() < 0.28
    for c in choices:
        assert c.exploratory != np.array_equal(c.action, policy(None))


@pytest.mark.parametrize(("probability", "exploit_empty"), [(1.0, True), (0.5, False)])
def test_rs_drb_under_gaussian_noise_fills_its_exploration_buffer(
    tmp_path, probability, exploit_empty
):
    comps = _trained(
        tmp_path,
        f"rs{probability}",
        "--preset",
        "ddpg",
        "--buffer",
        "rs-drb",
        "--set",
        "buffer.capacity=5000",
        "--set",
        f"explorer.noise_probability={probability}",
    )
    buffer = comps.buffer
    assert len(buffer) == 600
    assert (
        len(buffer.explore) > 0
        and buffer.explore.exploratory[buffer.explore.live[: len(buffer.explore)]].all()
    )
    assert (len(buffer.exploit) == 0) == exploit_empty
    if not exploit_empty:
        assert 200 < len(buffer.exploit) < 400  # about half the steps were greedy
        assert not buffer.exploit.exploratory[buffer.exploit.live[: len(buffer.exploit)]].any()
