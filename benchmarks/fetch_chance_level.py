"""How often a Fetch task is a success with the arm held still: the chance level a learning
curve on it must beat (run in .venv-metaworld).

    .venv-metaworld/bin/python benchmarks/fetch_chance_level.py [--env FetchPush-v4] [--resets 300]

Each seeded reset (seeds 0..resets-1) runs one episode of zero actions; prints the share whose
last step reports success.
"""

from __future__ import annotations

import argparse

import numpy as np

from etgl_plugins.envs.gym_adapter.env import GymGoalEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="FetchPush-v4")
    parser.add_argument("--resets", type=int, default=300)
    args = parser.parse_args()
    env = GymGoalEnv(env_id=args.env)
    still = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    successes = 0
    for seed in range(args.resets):
        env.reset(seed=seed)
        terminated = truncated = False
        while not (terminated or truncated):
            _, _, terminated, truncated, info = env.step(still)
        successes += bool(info.get("is_success"))
    share = successes / args.resets
    print(f"{args.env}, arm still: {successes} of {args.resets} resets a success ({share:.3f})")


if __name__ == "__main__":
    main()
