"""Rules of the trial's loop that a buffer or an env relies on: when an update phase draws its
mini-batches (PER's priorities), and how an episode is judged a success."""

from __future__ import annotations

import csv
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from etgl_cli.config import parse_set, resolve
from etgl_cli.population import Population
from etgl_cli.trial import Trial
from etgl_plugins.buffers.per import PERBuffer
from etgl_plugins.buffers.sum_tree import SumTree

SHORT = [
    "schedule.frames=600",
    "schedule.warmup=200",
    "schedule.eval_every=600",
    "schedule.eval_episodes=1",
    "schedule.updates_per_episode=4",
    "schedule.batch_size=16",
    "algo.hidden=[16, 16]",
]


def _config(*settings: str, buffer: str = "per", preset: str = "ddpg") -> Any:
    flags = {"preset": preset, "env": "wallmaze", "buffer": buffer}
    return resolve(set_data=parse_set([*SHORT, *settings]), flag_data=flags)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return [
            {k: v for k, v in row.items() if k not in ("fps", "wall_s")}
            for row in csv.DictReader(handle)
        ]


# --------------------------------------------------------------------------- PER


def _watch_per(monkeypatch: pytest.MonkeyPatch) -> dict[int, list[tuple[str, np.ndarray]]]:
    """Per PER buffer (by its tree): each draw with the priorities it drew from, each
    feedback with the priorities it left, and each stored episode, in order."""
    events: dict[int, list[tuple[str, np.ndarray]]] = {}
    draw, feedback, add = SumTree.sample, PERBuffer.feedback, PERBuffer.add_episode

    def sample(tree: SumTree, rng: Any, n: int) -> Any:
        events.setdefault(id(tree), []).append(("draw", tree.values().copy()))
        return draw(tree, rng, n)

    def after_update(buffer: PERBuffer, sample_: Any, td_error: Any) -> None:
        feedback(buffer, sample_, td_error)
        events.setdefault(id(buffer.tree), []).append(("feedback", buffer.tree.values().copy()))

    def store(buffer: PERBuffer, episode: Any) -> None:
        add(buffer, episode)
        events.setdefault(id(buffer.tree), []).append(("episode", buffer.tree.values().copy()))

    monkeypatch.setattr(SumTree, "sample", sample)
    monkeypatch.setattr(PERBuffer, "feedback", after_update)
    monkeypatch.setattr(PERBuffer, "add_episode", store)
    return events


def _assert_each_draw_follows_the_update_before_it(events: list[tuple[str, np.ndarray]]) -> None:
    kinds = [kind for kind, _ in events]
    pairs = list(pairwise(events))
    # Schaul et al.'s Algorithm 1: sample, update, set priorities; then the next sample
    assert ("draw", "draw") not in pairwise(kinds)
    followed = [(a, b) for a, b in pairs if a[0] == "feedback" and b[0] == "draw"]
    assert len(followed) >= 10  # batches 2..C of several phases
    for (_, left), (_, drawn_from) in followed:
        assert np.array_equal(left, drawn_from)
    assert any(not np.array_equal(a[1], b[1]) for a, b in pairs if a[0] == "draw")


def test_per_draws_each_batch_from_the_priorities_the_update_before_it_set(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    events = _watch_per(monkeypatch)
    Trial.start(_config("buffer.capacity=2000"), tmp_path / "run").run()
    (only,) = events.values()
    _assert_each_draw_follows_the_update_before_it(only)


def test_a_per_population_member_draws_each_batch_after_its_update_before_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    events = _watch_per(monkeypatch)
    runs = [tmp_path / "s0", tmp_path / "s1"]
    Population.start(_config("buffer.capacity=2000"), [0, 1], runs).run()
    assert len(events) == 2
    for member in events.values():
        _assert_each_draw_follows_the_update_before_it(member)


@pytest.mark.parametrize("buffer", ["gdrb", "fifo", "rs-drb"])
def test_buffers_other_than_per_give_the_numbers_of_drawing_a_phase_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, buffer: str
) -> None:
    # Their batches are drawn at once (a list) as before PER drew lazily: a run equals one
    # whose phase is materialised up front, losses and all, bit for bit.
    config = _config(buffer=buffer)
    Trial.start(config, tmp_path / "lazy").run()
    import etgl_cli.trial as trial_module
    from etgl_cli import update_phase

    due = update_phase.due_batches
    monkeypatch.setattr(trial_module, "due_batches", lambda *args: list(due(*args)))
    Trial.start(config, tmp_path / "at-once").run()
    for name in ("metrics.csv", "episodes.csv"):
        assert _rows(tmp_path / "lazy" / name) == _rows(tmp_path / "at-once" / name)
    assert float(_rows(tmp_path / "lazy" / "metrics.csv")[-1]["critic_loss"]) > 0


# --------------------------------------------------------------------------- success

PRESSED = range(5, 8)  # the steps (1-based) at which the scripted env says is_success


def _press_and_let_go(monkeypatch: pytest.MonkeyPatch, any_step: bool) -> None:
    """Wall-maze whose episodes run past success: ``is_success`` on steps 5-7 only (the
    button pressed, then let go), never terminated; ``any_step``: the env declares that an
    episode succeeds at any step (``success_at_any_step``, Meta-World's rule)."""
    from etgl_plugins.envs.wallmaze.env import WallMaze

    reset, step = WallMaze.reset, WallMaze.step

    def scripted_reset(env: WallMaze, **kw: Any) -> Any:
        env.steps_taken = 0
        return reset(env, **kw)

    def scripted_step(env: WallMaze, action: Any) -> Any:
        obs, reward, _, truncated, info = step(env, action)
        env.steps_taken += 1
        return obs, reward, False, truncated, {**info, "is_success": env.steps_taken in PRESSED}

    monkeypatch.setattr(WallMaze, "reset", scripted_reset)
    monkeypatch.setattr(WallMaze, "step", scripted_step)
    monkeypatch.setattr(WallMaze, "success_at_any_step", any_step, raising=False)


@pytest.mark.parametrize("any_step", [True, False])
def test_training_and_evaluation_judge_an_episode_that_lets_go_by_one_rule(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, any_step: bool
) -> None:
    _press_and_let_go(monkeypatch, any_step)
    config = _config("buffer.e_capacity=1000", "buffer.beta_capacity=5000", buffer="gdrb")
    trial = Trial.start(config, tmp_path / "run")
    trial.run()
    episodes = _rows(tmp_path / "run" / "episodes.csv")
    evaluations = _rows(tmp_path / "run" / "metrics.csv")
    assert len(episodes) == 6 and {row["length"] for row in episodes} == {"100"}
    # The env's rule, in training (the episode row, and GDRB's D_e) and in evaluation alike
    expected = 1 if any_step else 0
    assert {int(row["success"]) for row in episodes} == {expected}
    assert len(trial.comps.buffer.e) == (600 if any_step else 0)
    assert {float(row["eval_success"]) for row in evaluations} == {float(expected)}
