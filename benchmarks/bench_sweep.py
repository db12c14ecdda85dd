"""Sweep throughput: the same 4-trial sweep one by one, on 2 local workers, and through Ray.

Four short Wall-maze trials (seeds 0-3 of one preset, 20k frames each, small warm-up) run
three times, side by side in one process:

- sequentially (``workers=1``: in this process, one after another);
- on the local pool with ``workers=2`` (a process per trial from a forkserver; its start-up,
  the forkserver importing torch, is included, as the sequential run includes this process's
  own first imports). Target: sequential / pool wall time >= 1.8x on 2 cores;
- through a local Ray instance with 2 CPUs: Ray's start-up (``ray.init``) is timed apart, and
  the per-trial overhead is (Ray sweep - pool sweep) / trials.

Each run starts in a fresh folder; the three must give the same numbers (every column but
``fps`` and ``wall_s``), which the benchmark checks. On a shared or loaded machine the ratio
drops with the CPU time others take: read it next to the load average it prints.

    .venv/bin/python benchmarks/bench_sweep.py [--frames 20000] [--warmup 2000]
        [--preset ddpg] [--trials 4] [--workers 2] [--no-ray]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from etgl_cli.config import parse_set, resolve
from etgl_cli.experiments.sweep import SweepOptions, run_sweep, trial_id
from etgl_cli.experiments.sweep_trials import TrialSpec

TIMING = ("fps", "wall_s", "run_dir")


def trials(preset: str, frames: int, warmup: int, count: int) -> list[TrialSpec]:
    sets = parse_set(
        [
            f"schedule.frames={frames}",
            f"schedule.warmup={warmup}",
            f"schedule.eval_every={frames}",
        ]
    )
    out = []
    for seed in range(count):
        config = resolve(
            set_data=sets, flag_data={"preset": preset, "env": {"name": "wallmaze"}, "seed": seed}
        )
        out.append(TrialSpec(trial_id(preset, f"s{seed}"), config, {"seed": seed}))
    return out


def timed_sweep(specs: list[TrialSpec], out: Path, options: SweepOptions) -> float:
    start = time.perf_counter()
    result = run_sweep("bench", specs, out, options, Console(quiet=True))
    wall = time.perf_counter() - start
    bad = [o.id for o in result.outcomes if o.status != "finished"]
    if bad:
        raise SystemExit(f"trials did not finish: {bad} ({result.outcomes[0].error_line})")
    return wall


def numbers(out: Path, specs: list[TrialSpec]) -> list[dict[str, Any]]:
    found = []
    for spec in specs:
        summary = json.loads((out / "trials" / spec.id / "summary.json").read_text())
        found.append({k: v for k, v in summary.items() if k not in TIMING})
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--warmup", type=int, default=2_000)
    parser.add_argument("--preset", default="ddpg")
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-ray", action="store_true", help="Skip the Ray executor.")
    args = parser.parse_args()

    specs = trials(args.preset, args.frames, args.warmup, args.trials)
    root = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    console = Console()
    console.print(
        f"{args.trials} trials of {args.frames:,} Wall-maze frames ({args.preset}, warm-up "
        f"{args.warmup:,}) on {os.cpu_count()} cores; load average before: "
        f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}"
    )
    rows: list[tuple[str, str, str]] = []
    try:
        sequential = timed_sweep(specs, root / "sequential", SweepOptions(workers=1))
        rows.append(("sequential (workers=1, in-process)", f"{sequential:.1f}", "1.00x"))
        pool = timed_sweep(specs, root / "pool", SweepOptions(workers=args.workers))
        rows.append(
            (f"local pool (workers={args.workers})", f"{pool:.1f}", f"{sequential / pool:.2f}x")
        )
        reference = numbers(root / "sequential", specs)
        assert numbers(root / "pool", specs) == reference, "the pool changed the numbers"
        if not args.no_ray:
            import ray

            start = time.perf_counter()
            ray.init(
                num_cpus=args.workers,
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.WARNING,
            )
            startup = time.perf_counter() - start
            try:
                options = SweepOptions(workers=args.workers, executor="ray")
                on_ray = timed_sweep(specs, root / "ray", options)
            finally:
                ray.shutdown()
            assert numbers(root / "ray", specs) == reference, "Ray changed the numbers"
            rows.append(
                (
                    f"Ray ({args.workers} CPUs, after start-up)",
                    f"{on_ray:.1f}",
                    f"{sequential / on_ray:.2f}x",
                )
            )
            rows.append(("Ray start-up (ray.init)", f"{startup:.1f}", ""))
    finally:
        shutil.rmtree(root, ignore_errors=True)

    table = Table(title="sweep wall time (same trials, same numbers)")
    table.add_column("executor")
    table.add_column("wall s", justify="right")
    table.add_column("throughput vs sequential", justify="right")
    for row in rows:
        table.add_row(*row)
    console.print(table)
    console.print(
        f"throughput ratio, {args.workers} workers / sequential: {sequential / pool:.2f}x "
        "(target >= 1.8x on 2 cores)"
    )
    if not args.no_ray:
        console.print(
            f"Ray per-trial overhead: {(on_ray - pool) / args.trials:+.2f} s "
            f"((Ray sweep - pool sweep) / {args.trials} trials); Ray start-up {startup:.1f} s"
        )
    console.print(f"load average after: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
