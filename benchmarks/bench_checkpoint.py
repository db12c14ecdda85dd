"""The cost of periodic checkpoints on Wall-maze with a full GDRB buffer, side by side.

Two trials of ETGL-DDPG (``etgl-model``) on Wall-maze start from the same state: GDRB's D_beta
filled to its Table 5.2 capacity (5e5 transitions) and D_e to 5e4, as after about 1M frames of
training, since the buffers are what makes a checkpoint large. One trial checkpoints only at
the end; the other every ``--interval`` frames (far more often than the default 250k, so the
difference is measurable). Printed: both wall times, the cost of one checkpoint, the share of
wall time checkpoints take at the default interval (target <= 3%), and the checkpoint's size.

    .venv/bin/python benchmarks/bench_checkpoint.py [--frames 40000] [--interval 10000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

DEFAULT_INTERVAL = 250_000


def fill(trial, beta: int, e: int, seed: int = 0) -> None:
    """Random-walk Wall-maze episodes of 100 steps into D_beta, and ``e`` frames of
    'successful' ones into D_e (GDRB routes an episode marked successful to both)."""
    from etgl_cli.storage import EpisodeBuilder

    ctx, env = trial.comps.ctx, trial.comps.env
    rng = np.random.default_rng(seed)
    builder = EpisodeBuilder(ctx.obs_dim, ctx.goal_dim, ctx.act_dim, ctx.horizon)
    stored = 0
    while stored < beta:
        obs, _ = env.reset(seed=int(rng.integers(1 << 31)))
        builder.reset()
        for _ in range(ctx.horizon):
            action = rng.uniform(ctx.action_low, ctx.action_high).astype(np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            builder.append(obs, action, reward, next_obs, terminated, True)
            obs = next_obs
            if terminated or truncated:
                break
        success = stored < e
        trial.comps.buffer.add_episode(builder.finish(truncated=not success, success=success))
        stored += builder.length


def timed_trial(frames: int, interval: int, out: Path) -> tuple[float, float, int]:
    from etgl_cli.config import parse_set, resolve
    from etgl_cli.trial import Trial

    config = resolve(
        set_data=parse_set(
            [
                f"schedule.frames={frames}",
                "schedule.warmup=0",
                f"schedule.eval_every={frames}",
                f"schedule.checkpoint_every={interval}",
            ]
        ),
        flag_data={"preset": "etgl-model", "env": {"name": "wallmaze"}},
    )
    trial = Trial.start(config, out)
    buffer_config = config.options("buffer")
    fill(trial, buffer_config.beta_capacity, buffer_config.e_capacity)
    saves = [0.0, 0]
    original = trial.checkpoint

    def counted() -> None:
        start = time.perf_counter()
        original()
        saves[0] += time.perf_counter() - start
        saves[1] += 1

    trial.checkpoint = counted  # type: ignore[method-assign]
    result = trial.run()
    return result.wall_s, saves[0] / max(saves[1], 1), (out / "checkpoint.pt").stat().st_size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40_000)
    parser.add_argument("--interval", type=int, default=10_000)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        end_only, _, _ = timed_trial(args.frames, 10**12, Path(tmp) / "end-only")
        periodic, per_save, size = timed_trial(args.frames, args.interval, Path(tmp) / "periodic")
    saves = args.frames // args.interval
    fps = args.frames / end_only
    share = per_save / (DEFAULT_INTERVAL / fps + per_save)
    print(f"Wall-maze etgl-model, {args.frames:,} frames, GDRB full (5e5 + 5e4 transitions)")
    print(f"  checkpoint only at the end     : {end_only:7.2f} s ({fps:,.0f} frames/s)")
    print(f"  + one every {args.interval:>7,} frames : {periodic:7.2f} s ({saves} more)")
    print(f"  measured extra wall time       : {(periodic - end_only) / end_only:+.1%}")
    print(f"  one checkpoint (mean of {saves + 1})   : {per_save:7.3f} s, {size / 2**20:.1f} MiB")
    print(f"  at the default {DEFAULT_INTERVAL:,} frames : {share:.2%} of wall time (target <= 3%)")


if __name__ == "__main__":
    main()
