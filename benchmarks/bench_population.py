"""Frames per CPU-second of a K-seed population (``etgl train --seeds``) against K single runs
of the same seeds, side by side in one process on one torch thread.

    python benchmarks/bench_population.py --k 10 --frames 30000 --warmup 5000
    python benchmarks/bench_population.py --k 4 --frames 10000 --warmup 2000 --configs wallmaze:ddpg
    python benchmarks/bench_population.py --k 10 --configs wallmaze:ddpg --device cuda

Each case trains the same seeds twice: one after another as single runs, then as one
population; the ratio is population frames per CPU-second over the single runs'.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from etgl_cli.config import parse_set, resolve
from etgl_cli.population import Population
from etgl_cli.trial import Trial

CONFIGS = ("wallmaze:ddpg", "wallmaze:etgl-model", "umaze:etgl-model")


def config_for(env: str, preset: str, frames: int, warmup: int):
    sets = [f"schedule.frames={frames}", f"schedule.warmup={warmup}"]
    sets += [f"schedule.eval_every={frames}", "schedule.eval_episodes=2"]
    sets += [f"schedule.checkpoint_every={frames}"]
    return resolve(set_data=parse_set(sets), flag_data={"env": {"name": env}, "preset": preset})


def singles(config, seeds: list[int], root: Path) -> tuple[int, float]:
    frames, start = 0, time.process_time()
    for seed in seeds:
        member = config.model_copy(update={"seed": seed})
        frames += Trial.start(member, root / f"single-s{seed}").run().frames
    return frames, time.process_time() - start


def population(config, seeds: list[int], root: Path, device: str) -> tuple[int, float, float]:
    start, wall = time.process_time(), time.perf_counter()
    dirs = [root / f"pop-s{seed}" for seed in seeds]
    results = Population.start(config, seeds, dirs, device=device).run()
    frames = sum(r.frames for r in results)
    return frames, time.process_time() - start, time.perf_counter() - wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--k", type=int, default=10)
    parser.add_argument("--frames", type=int, default=30_000)
    parser.add_argument("--warmup", type=int, default=5_000)
    parser.add_argument("--configs", default=",".join(CONFIGS), help="env:preset, ...")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(args.k))
    print(
        f"K = {args.k}, {args.frames:,} frames each ({args.warmup:,} warm-up), one thread; "
        f"the population's update on {args.device}"
    )
    print(
        "| env:preset | single runs (frames/CPU-s) | population (frames/CPU-s) | ratio "
        "| population (frames/wall-s) |"
    )
    print("| --- | ---: | ---: | ---: | ---: |")
    for case in args.configs.split(","):
        env, preset = case.split(":")
        config = config_for(env, preset, args.frames, args.warmup)
        with tempfile.TemporaryDirectory() as folder:
            f_single, cpu_single = singles(config, seeds, Path(folder))
            f_pop, cpu_pop, wall_pop = population(config, seeds, Path(folder), args.device)
        rate_single, rate_pop = f_single / cpu_single, f_pop / cpu_pop
        print(
            f"| {case} | {rate_single:,.0f} | {rate_pop:,.0f} | {rate_pop / rate_single:.2f}x "
            f"| {f_pop / wall_pop:,.0f} |"
        )


if __name__ == "__main__":
    main()
