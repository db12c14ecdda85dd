"""The population update against single runs: K DDPG, TD3 or SAC members updated as one
(stacked networks, ``stacked_population``) against K single ``update`` calls, side by side
in one process on one torch thread. Prints CPU milliseconds per member-update and the ratio
for each K, plus a single run's time at small and large batches (what is per-call overhead and
what is arithmetic).

    python benchmarks/bench_population_update.py --ks 1,2,5,10,20 --rounds 40
    python benchmarks/bench_population_update.py --algo td3 --ks 1,5,10   # or --algo sac
    python benchmarks/bench_population_update.py --ks 10,20 --allocator glibc   # run beside held

``--device cuda`` puts the population's stacked update on the GPU (the single runs stay on the
CPU) and times both in wall milliseconds, the GPU synchronised before each clock read:

    python benchmarks/bench_population_update.py --ks 1,10,64 --device cuda

``--allocator glibc`` leaves glibc's default thresholds (``keep_freed_memory`` not applied), to
measure what holding freed memory gains; run it alternately with the default, ``held``.

The networks are the presets' (3 x 128 ReLU layers, batch 128, preact_l2 = 1e-3, the main
job's); only the update is timed (acting, envs and the explorer are not batched yet).
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np
import torch

from etgl_cli.algorithms import population as population_module
from etgl_cli.algorithms.ddpg import DDPG, DDPGConfig
from etgl_cli.algorithms.population import stacked_population
from etgl_cli.algorithms.sac import SAC, SACConfig
from etgl_cli.algorithms.td3 import TD3, TD3Config
from etgl_cli.numerics import machine
from etgl_cli.protocols import Targets
from etgl_cli.seeding import component_rng, component_seed

ALGOS = {
    "ddpg": (DDPG, DDPGConfig(preact_l2=1e-3)),
    "td3": (TD3, TD3Config()),
    "sac": (SAC, SACConfig()),
}


def member_ctx(seed: int) -> SimpleNamespace:
    return SimpleNamespace(
        obs_dim=6,
        goal_dim=2,
        act_dim=2,
        horizon=500,
        gamma=0.99,
        action_low=np.array([-1.0, -0.25], np.float32),
        action_high=np.array([1.0, 0.25], np.float32),
        rng=lambda name: component_rng(seed, name),
        seed_for=lambda name: component_seed(seed, name),
    )


def random_targets(rng: np.random.Generator, batch: int) -> Targets:
    return Targets(
        inputs=rng.standard_normal((batch, 8)).astype(np.float32),
        actions=rng.uniform(-1, 1, (batch, 2)).astype(np.float32),
        ret=rng.standard_normal(batch).astype(np.float32),
        discount=np.full(batch, 0.99, np.float32),
        bootstrap_input=rng.standard_normal((batch, 8)).astype(np.float32),
    )


def cpu_ms_per_update(step, batches: list, count: int, clock=time.process_time) -> float:
    step(batches[0])  # warm the kernels
    start = clock()
    for batch in batches[1:]:
        step(batch)
    return 1e3 * (clock() - start) / (count * (len(batches) - 1))


def synchronised_wall_clock() -> float:
    torch.cuda.synchronize()
    return time.perf_counter()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ks", default="1,2,5,10,20")
    parser.add_argument("--rounds", type=int, default=40)
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--algo", choices=tuple(ALGOS), default="ddpg")
    parser.add_argument("--allocator", choices=("held", "glibc"), default="held")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    args = parser.parse_args()
    if args.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA GPU here")
    # on the GPU, wall time (the CPU waits while it works); on the CPU, CPU time
    clock = synchronised_wall_clock if args.device == "cuda" else time.process_time
    unit = "wall ms" if args.device == "cuda" else "CPU ms"
    if args.allocator == "glibc":  # before any population exists, so nothing was set yet
        population_module.keep_freed_memory = lambda: False
    torch.set_num_threads(1)
    algo, config = ALGOS[args.algo]
    rng = np.random.default_rng(0)
    print(
        f"machine: {machine()}; torch {torch.__version__}, 1 thread; {args.algo}; "
        f"allocator: {args.allocator}; population on {args.device}"
        + (f" ({torch.cuda.get_device_name()})" if args.device == "cuda" else "")
    )
    single = algo(config, member_ctx(0))
    for batch in (8, args.batch, 4 * args.batch):
        data = [random_targets(rng, batch) for _ in range(args.rounds)]
        ms = cpu_ms_per_update(single.update, data, 1, clock)
        print(f"single run, batch {batch:>4}: {ms:6.2f} {unit} per update")
    if args.device == "cpu":  # the arithmetic floor: a 128-wide layer's matmul, alone and K-batched
        a, w = torch.randn(10, args.batch, 128), torch.randn(10, 128, 128)
        alone = cpu_ms_per_update(lambda _: torch.mm(a[0], w[0]), [None] * 201, 1, clock)
        batched = cpu_ms_per_update(lambda _: torch.bmm(a, w), [None] * 201, 1, clock)
        size = f"{args.batch} x 128 x 128"
        print(f"one {size} matmul: {1e3 * alone:.0f} us; ten batched: {1e3 * batched:.0f} us")
    print(f"\n{unit} per member-update:")
    print(f"{'K':>3} {'K single runs':>15} {'population':>12} {'ratio':>6}")
    for k in (int(v) for v in args.ks.split(",")):
        data = [[random_targets(rng, args.batch) for _ in range(k)] for _ in range(args.rounds)]
        singles = [algo(config, member_ctx(seed)) for seed in range(k)]
        members = [algo(config, member_ctx(seed)) for seed in range(k)]
        population = stacked_population(members, args.device)

        def each(row: list, singles: list = singles) -> None:
            for algo, batch in zip(singles, row, strict=True):
                algo.update(batch)

        alone = cpu_ms_per_update(each, data, k, clock)
        together = cpu_ms_per_update(population.update, data, k, clock)
        print(f"{k:>3} {alone:>15.2f} {together:>12.2f} {alone / together:>5.2f}x")


if __name__ == "__main__":
    main()
