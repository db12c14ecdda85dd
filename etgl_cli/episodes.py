"""One greedy episode, as every evaluation runs it (the trial's evaluations, ``etgl evaluate``,
the videos), and the fields of an episode row that say where an episode ended."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from etgl_cli.protocols import Obs, evaluation_end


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
    """One episode of ``policy`` on ``env``, reset with ``seed`` (None: unseeded), ended as an
    evaluation episode ends (``evaluation_end``). ``watch(obs)`` sees the observation after the
    reset and after every step. ``stop()`` is asked before every step; when it is true the
    episode is dropped: None."""
    over = evaluation_end(env)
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
        if over(terminated, truncated, info):
            return GreedyEpisode(rewards, obs, bool(info.get("is_success", terminated)))


def end_point(achieved_goal: Any) -> dict[str, float | str]:
    """An episode row's ``final_x`` and ``final_y``: its last achieved goal (``final_y`` is
    blank for a one-number goal)."""
    return {
        "final_x": float(achieved_goal[0]),
        "final_y": float(achieved_goal[1]) if len(achieved_goal) > 1 else "",
    }
