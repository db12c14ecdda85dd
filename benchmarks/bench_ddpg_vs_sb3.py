"""etgl DDPG vs Stable-Baselines3 DDPG on Wall-maze at identical settings, side by side.

Both train goal-conditioned DDPG with 3x128 ReLU actor and critic, batch 128, Adam at one
learning rate (SB3 has a single one), tau 0.01, gamma 0.99, Gaussian noise N(0, 0.2), a
1e6 buffer, updates after each episode (SB3: train_freq=(1, "episode"), gradient_steps=C),
the same warm-up and the same number of frames, one torch thread each. Prints frames/s of
each and the ratio etgl / SB3.

    .venv/bin/python benchmarks/bench_ddpg_vs_sb3.py [--frames 20000] [--warmup 2000] [--updates 20]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import torch


def run_etgl(frames: int, warmup: int, updates: int, seed: int) -> float:
    from etgl_cli.config import resolve
    from etgl_cli.trial_open import run_trial

    config = resolve(
        set_data={
            "seed": seed,
            "algo": {"actor_lr": 1e-3, "critic_lr": 1e-3},
            "schedule": {
                "frames": frames,
                "warmup": warmup,
                "updates_per_episode": updates,
                "eval_every": frames,  # the closing evaluation alone
                "eval_episodes": 1,
            },
        },
        flag_data={"env": {"name": "wallmaze"}, "preset": "ddpg"},
    )
    out = Path(tempfile.mkdtemp()) / "run"
    result = run_trial(config, out)
    shutil.rmtree(out.parent)
    # Loop time only (from the first frame), as for SB3's learn(): construction excluded.
    return result.fps


def run_sb3(frames: int, warmup: int, updates: int, seed: int) -> float:
    import numpy as np
    from stable_baselines3 import DDPG
    from stable_baselines3.common.noise import NormalActionNoise

    from etgl_plugins.envs.wallmaze.env import WallMaze

    env = WallMaze()
    model = DDPG(
        "MultiInputPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=1_000_000,
        learning_starts=warmup,
        batch_size=128,
        tau=0.01,
        gamma=0.99,
        train_freq=(1, "episode"),
        gradient_steps=updates,
        action_noise=NormalActionNoise(np.zeros(2), np.full(2, 0.2)),
        policy_kwargs={"net_arch": [128, 128, 128]},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    start = time.perf_counter()  # construction excluded, as for etgl
    model.learn(total_timesteps=frames)
    elapsed = time.perf_counter() - start
    return frames / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--warmup", type=int, default=2_000)
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"Wall-maze DDPG, {args.frames} frames, warm-up {args.warmup}, "
        f"{args.updates} updates per episode, batch 128, 3x128, 1 torch thread"
    )
    sb3 = run_sb3(args.frames, args.warmup, args.updates, args.seed)
    print(f"  Stable-Baselines3 DDPG : {sb3:8.0f} frames/s")
    etgl = run_etgl(args.frames, args.warmup, args.updates, args.seed)
    print(f"  etgl DDPG              : {etgl:8.0f} frames/s")
    print(f"  ratio etgl / SB3       : {etgl / sb3:8.2f}x  (target >= 2x)")


if __name__ == "__main__":
    main()
