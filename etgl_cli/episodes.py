"""How an episode is judged, one greedy episode as every evaluation runs it (the trial's
evaluations, ``etgl evaluate``, the videos), and the fields of an episode row that say where
an episode ended.

Success is one rule, the env's, for training (the episode row, the ``success`` a buffer gets
with the episode) and evaluation alike. By default an episode is a success when
``info["is_success"]`` holds at its last step (without that key: when it terminated); on an env
whose episodes end at success the two are the same step. An env whose episodes may run past
success and whose success is reached at any step declares ``success_at_any_step = True`` (a
success rate that counts an episode which succeeded at any step, as some benchmarks' do): an
episode is then a success from the first step at which ``is_success`` holds, whatever follows,
and an evaluation episode ends there, as nothing after it can change the verdict (a training
episode runs on: its steps are data).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from etgl_cli.protocols import Obs


class EpisodeSuccess:
    """One episode's verdict by its env's rule (module doc), told each step as it comes."""

    def __init__(self, env: Any) -> None:
        base = getattr(env, "unwrapped", env)
        self.any_step = bool(getattr(base, "success_at_any_step", False))
        self.success = False

    def step(self, terminated: bool, info: dict[str, Any]) -> bool:
        """The verdict so far, after a step that ``terminated`` (or not) with ``info``."""
        now = bool(info.get("is_success", terminated))
        self.success = (self.success or now) if self.any_step else now
        return self.success

    def ends_evaluation(self, terminated: bool, truncated: bool) -> bool:
        """Whether an evaluation episode ends after this step."""
        return bool(terminated or truncated or (self.any_step and self.success))


@dataclass
class GreedyEpisode:
    """What one greedy episode gave: its rewards in order, its last observation, its verdict."""

    rewards: list[float]
    last_obs: Obs
    success: bool

    @property
    def length(self) -> int:
        return len(self.rewards)

    def add_return(self, total: float = 0.0) -> float:
        """``total`` plus this episode's rewards, added one at a time in order (``sum`` of
        floats is compensated from Python 3.12 on, and would move the last bits)."""
        for reward in self.rewards:
            total += reward
        return total


def greedy_episode(
    env: Any,
    policy: Callable[[Obs], Any],
    seed: int | None,
    watch: Callable[[Obs], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> GreedyEpisode | None:
    """One episode of ``policy`` on ``env``, reset with ``seed`` (None: unseeded), ended and
    judged as an evaluation episode is (``EpisodeSuccess``). ``watch(obs)`` sees the
    observation after the reset and after every step. ``stop()`` is asked before every step;
    when it is true the episode is dropped: None."""
    verdict = EpisodeSuccess(env)
    obs, _ = env.reset(seed=seed)
    rewards: list[float] = []
    if watch is not None:
        watch(obs)
    while True:
        if stop is not None and stop():
            return None
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rewards.append(float(reward))
        if watch is not None:
            watch(obs)
        success = verdict.step(terminated, info)
        if verdict.ends_evaluation(terminated, truncated):
            return GreedyEpisode(rewards, obs, success)


def end_point(achieved_goal: Any) -> dict[str, float | str]:
    """An episode row's ``final_x`` and ``final_y``: its last achieved goal (``final_y`` is
    blank for a one-number goal)."""
    return {
        "final_x": float(achieved_goal[0]),
        "final_y": float(achieved_goal[1]) if len(achieved_goal) > 1 else "",
    }
