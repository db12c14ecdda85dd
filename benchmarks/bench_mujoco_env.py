"""Steps per second: etgl's U-maze against Gymnasium-Robotics' PointMaze_UMaze-v3.

Both take the same number of uniformly random actions, resetting at every episode end, in two
ways: actions drawn up front (the cost of ``env.step`` alone) and actions drawn with
``env.action_space.sample()`` inside the loop (a typical random-agent loop; Gymnasium's
``Box.sample`` costs tens of microseconds, about as much as a step). The runs alternate for
``--rounds`` rounds and the best round of each counts, so a burst of load on a shared machine
hurts neither side more. etgl's U-maze is timed as the bare class (how the etgl loop uses it)
and through ``gymnasium.make`` (with Gymnasium's wrappers, as PointMaze is); the ratios compare
the ``gymnasium.make`` runs. Point-push (solid blocks) is timed for reference.

PointMaze is a different robot (a force-actuated ball, scale 1, Euler integration): this
compares the cost of a step, not the tasks. etgl's step runs one RK4 ``mj_step`` (four
forward passes with collision detection), which is most of its time.

    python benchmarks/bench_mujoco_env.py [--steps 20000] [--rounds 3]

Gymnasium-Robotics is the optional extra ``robotics``: ``pip install -e '.[robotics]'``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np

import etgl_plugins.envs  # noqa: F401  (registers the etgl gymnasium ids)
from etgl_plugins.envs.pointpush import PointPush
from etgl_plugins.envs.umaze import UMaze

POINTMAZE = "gymnasium-robotics PointMaze_UMaze-v3 (gymnasium.make)"
UMAZE_MADE = "etgl U-maze (gymnasium.make)"
UMAZE_BARE = "etgl U-maze (class)"
POINTPUSH = "etgl Point-push, solid blocks (class)"


def rate_predrawn(env: Any, actions: np.ndarray, seed: int) -> float:
    """Step ``env`` through ``actions``, resetting at episode ends; steps per second."""
    env.reset(seed=seed)
    step, reset = env.step, env.reset
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = step(action)
        if terminated or truncated:
            reset()
    return len(actions) / (time.perf_counter() - start)


def rate_sampled(env: Any, steps: int, seed: int) -> float:
    """The same with ``env.action_space.sample()`` drawn in the loop; steps per second."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    step, reset, sample = env.step, env.reset, env.action_space.sample
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = step(sample())
        if terminated or truncated:
            reset()
    return steps / (time.perf_counter() - start)


def random_actions(space: gymnasium.spaces.Box, steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(space.low, space.high, size=(steps, *space.shape)).astype(space.dtype)


def make_pointmaze() -> Any | None:
    try:
        import gymnasium_robotics
    except ImportError:
        return None
    gymnasium.register_envs(gymnasium_robotics)
    return gymnasium.make("PointMaze_UMaze-v3")


def report(title: str, best: dict[str, float], with_pointmaze: bool) -> None:
    print(title)
    width = max(len(name) for name in best)
    for name, rate in best.items():
        print(f"  {name:<{width}}  {rate:9.0f} steps/s")
    if with_pointmaze:
        reference = best[POINTMAZE]
        made, bare = best[UMAZE_MADE] / reference, best[UMAZE_BARE] / reference
        print(f"  ratio etgl U-maze / PointMaze_UMaze-v3 (both gymnasium.make): {made:.2f}x")
        print(f"  ratio etgl U-maze (class) / PointMaze_UMaze-v3:               {bare:.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per run and env")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (best counts)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    makers: dict[str, Callable[[], Any]] = {
        UMAZE_BARE: UMaze,
        UMAZE_MADE: lambda: gymnasium.make("etgl_plugins.envs:etgl/UMaze-v0"),
        POINTPUSH: PointPush,
    }
    pointmaze = make_pointmaze()
    if pointmaze is None:
        print(
            "gymnasium-robotics is not installed, so PointMaze_UMaze-v3 is skipped. "
            "Install it with: pip install -e '.[robotics]'"
        )
    else:
        makers[POINTMAZE] = lambda: pointmaze
    envs = {name: make() for name, make in makers.items()}
    actions = {
        name: random_actions(env.action_space, args.steps, args.seed) for name, env in envs.items()
    }
    sampled_names = [name for name in envs if name != POINTPUSH]

    predrawn = dict.fromkeys(envs, 0.0)
    sampled = dict.fromkeys(sampled_names, 0.0)
    for _ in range(args.rounds):
        for name, env in envs.items():
            predrawn[name] = max(predrawn[name], rate_predrawn(env, actions[name], args.seed))
        for name in sampled_names:
            sampled[name] = max(sampled[name], rate_sampled(envs[name], args.steps, args.seed))

    have_pointmaze = pointmaze is not None
    report(
        f"{args.steps} random steps per run, actions drawn up front (env.step alone), "
        f"best of {args.rounds} rounds:",
        predrawn,
        have_pointmaze,
    )
    report(
        f"{args.steps} random steps per run, actions from action_space.sample() in the loop, "
        f"best of {args.rounds} rounds:",
        sampled,
        have_pointmaze,
    )


if __name__ == "__main__":
    main()
