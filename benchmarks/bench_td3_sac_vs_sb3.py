"""etgl TD3 and SAC vs Stable-Baselines3's TD3 and SAC on Wall-maze at identical settings.

Each pair runs side by side in one process, one torch thread each, on the same frames and
warm-up, with 3x128 ReLU networks, batch 128, gamma 0.99, a 1e6 buffer and Gaussian action
noise N(0, 0.2):

- TD3: one learning rate 1e-3 for actor and critics (SB3 has a single one), tau 0.01,
  smoothing noise 0.2 clipped 0.5, policy delay 2, C updates after each episode
  (SB3: ``train_freq=(1, "episode"), gradient_steps=C``).
- SAC, update-bound: lr 3e-4 for actor, critics and temperature, tau 5e-3, automatic
  temperature from 1.0 with target entropy -|A|, C updates after each episode.
- SAC, Table 5.1's schedule: the same, with one update every 12 frames (etgl:
  ``schedule.update_every = 12``, carried over between episodes; SB3: ``train_freq=(12,
  "step"), gradient_steps=1``); acting dominates here.

Both add the action noise to SAC's sampled action (SB3's ``action_noise``; etgl's ``gaussian``
explorer on SAC's behaviour policy). SB3 acts uniformly at random during warm-up, etgl with
its explorer, as in ``bench_ddpg_vs_sb3.py``. Prints frames/s of each and the ratio etgl / SB3
(target: at least 1.5x for each algorithm); with ``--repeats N`` each side runs N times,
alternating, and the ratio is of the best run of each.

    .venv/bin/python benchmarks/bench_td3_sac_vs_sb3.py [--frames 20000] [--warmup 2000]
        [--updates 20] [--repeats 1] [--only td3,sac,sac-every-12]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

SAC_EVERY = 12


def run_etgl(case: str, frames: int, warmup: int, updates: int, seed: int) -> float:
    from etgl_cli.config import resolve
    from etgl_cli.trial_open import run_trial

    # td3: the td3 preset; sac: SAC on the ddpg preset's schedule (C updates per episode);
    # sac-every-12: the sac preset (Table 5.1: schedule.update_every = 12).
    flags: dict[str, Any] = {
        "td3": {"preset": "td3"},
        "sac": {"preset": "ddpg", "algo": {"name": "sac"}},
        "sac-every-12": {"preset": "sac"},
    }[case]
    algo = (
        {"actor_lr": 1e-3, "critic_lr": 1e-3, "tau": 0.01}
        if case == "td3"
        else {"actor_lr": 3e-4, "critic_lr": 3e-4, "alpha_lr": 3e-4, "tau": 5e-3}
    )
    config = resolve(
        set_data={
            "seed": seed,
            "algo": algo,
            "explorer": {"name": "gaussian", "sigma": 0.2},
            "buffer": {"name": "fifo", "capacity": 1_000_000},
            "schedule": {
                "frames": frames,
                "warmup": warmup,
                "updates_per_episode": updates,
                "batch_size": 128,
                "eval_every": 10 * frames,
                "eval_episodes": 1,
            },
        },
        flag_data={"env": {"name": "wallmaze"}, **flags},
    )
    out = Path(tempfile.mkdtemp()) / "run"
    result = run_trial(config, out)
    shutil.rmtree(out.parent)
    # Loop time only (from the first frame), as for SB3's learn(): construction excluded.
    return result.fps


def run_sb3(case: str, frames: int, warmup: int, updates: int, seed: int) -> float:
    import numpy as np
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    from etgl_plugins.envs.wallmaze.env import WallMaze

    common: dict[str, Any] = {
        "buffer_size": 1_000_000,
        "learning_starts": warmup,
        "batch_size": 128,
        "gamma": 0.99,
        "action_noise": NormalActionNoise(np.zeros(2), np.full(2, 0.2)),
        "policy_kwargs": {"net_arch": [128, 128, 128]},
        "seed": seed,
        "device": "cpu",
        "verbose": 0,
    }
    env = WallMaze()
    if case == "td3":
        model: Any = TD3(
            "MultiInputPolicy",
            env,
            learning_rate=1e-3,
            tau=0.01,
            train_freq=(1, "episode"),
            gradient_steps=updates,
            policy_delay=2,
            target_policy_noise=0.2,
            target_noise_clip=0.5,
            **common,
        )
    else:
        freq = (SAC_EVERY, "step") if case == "sac-every-12" else (1, "episode")
        model = SAC(
            "MultiInputPolicy",
            env,
            learning_rate=3e-4,
            tau=5e-3,
            train_freq=freq,
            gradient_steps=1 if case == "sac-every-12" else updates,
            ent_coef="auto_1.0",
            target_entropy="auto",
            **common,
        )
    start = time.perf_counter()  # construction excluded, as for etgl
    model.learn(total_timesteps=frames)
    return frames / (time.perf_counter() - start)


CASES = {
    "td3": "TD3, {updates} updates per episode",
    "sac": "SAC, {updates} updates per episode",
    "sac-every-12": f"SAC, an update every {SAC_EVERY} frames (Table 5.1)",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--warmup", type=int, default=2_000)
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="runs of each side, alternating SB3 and etgl; the ratio is of the best of each "
        "(on a loaded machine the fastest run is the least disturbed)",
    )
    parser.add_argument(
        "--only", default=",".join(CASES), help=f"comma-separated cases: {', '.join(CASES)}"
    )
    args = parser.parse_args()
    cases = [c.strip() for c in args.only.split(",") if c.strip()]
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        parser.error(f"unknown case(s) {', '.join(unknown)}; choose from {', '.join(CASES)}")
    torch.set_num_threads(1)
    print(
        f"Wall-maze, {args.frames} frames, warm-up {args.warmup}, batch 128, 3x128, "
        f"1 torch thread, {args.repeats} run(s) of each"
    )
    for case in cases:
        print(f"{CASES[case].format(updates=args.updates)}:")
        sb3, etgl = [], []
        for _ in range(args.repeats):
            sb3.append(run_sb3(case, args.frames, args.warmup, args.updates, args.seed))
            etgl.append(run_etgl(case, args.frames, args.warmup, args.updates, args.seed))
        print(f"  Stable-Baselines3 : {_runs(sb3)} frames/s")
        print(f"  etgl              : {_runs(etgl)} frames/s")
        print(f"  ratio etgl / SB3  : {max(etgl) / max(sb3):8.2f}x  (target >= 1.5x)")


def _runs(values: list[float]) -> str:
    return f"{max(values):8.0f}" + (
        f"  (runs: {', '.join(f'{v:.0f}' for v in values)})" if len(values) > 1 else ""
    )


if __name__ == "__main__":
    main()
