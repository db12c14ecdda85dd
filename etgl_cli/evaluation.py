"""A trial's evaluation (thesis 5.1): the success rate and mean return of the deterministic
policy over ``schedule.eval_episodes`` episodes on the evaluation env, and the metrics row an
evaluation writes (with the mean losses since the one before); when a video is due."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from etgl_cli.build import Components
from etgl_cli.episodes import greedy_episode
from etgl_cli.trial_state import LoopState


def evaluate(
    comps: Components,
    episodes: int,
    seed: int | None,
    actor: str = "online",
    stop: Callable[[], bool] = lambda: False,
) -> tuple[float, float, int] | None:
    """Success rate, mean return and steps of the deterministic policy on the evaluation env
    (``actor``: the online actor, or the target one: ``schedule.eval_actor``). None when
    ``stop()`` turns true first (checked every step): the env's stream is then put back as it
    was, so the evaluation can run again, whole, from a checkpoint taken now."""
    env = comps.eval_env
    stream = env.unwrapped.np_random.bit_generator.state
    policy = comps.algo.target_policy() if actor == "target" else comps.algo.policy()
    successes = steps = 0
    total_return = 0.0
    for i in range(episodes):
        episode = greedy_episode(env, policy, seed if i == 0 else None, stop=stop)
        if episode is None:
            env.unwrapped.np_random.bit_generator.state = stream
            return None
        total_return = episode.add_return(total_return)
        steps += episode.length
        successes += episode.success
    return successes / episodes, total_return / episodes, steps


def metrics_row(
    state: LoopState, success: float, mean_return: float, wall: float, explorer: dict[str, Any]
) -> dict[str, Any]:
    """The metrics.csv row of an evaluation at ``state.frames``, ``wall`` seconds into the run
    (``explorer``: the columns the explorer declares)."""
    losses = state.mean_losses()
    return {
        "frames": state.frames,
        "episodes": state.episodes,
        "eval_success": success,
        "eval_return": mean_return,
        "critic_loss": losses.get("critic_loss", ""),
        "actor_loss": losses.get("actor_loss", ""),
        "updates": state.updates,
        "tree_steps": state.tree_steps,
        "fps": state.frames / max(wall, 1e-9),
        "wall_s": wall,
        **explorer,
    }


def video_due(state: LoopState, every: int | None) -> bool:
    """A video at this evaluation: the first one past each multiple of ``every`` frames."""
    if not every:
        return False
    return state.frames // every > max(state.last_eval_frames, 0) // every
