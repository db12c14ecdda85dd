"""Seconds from `etgl train` being started to its first frame, for one or more checkouts side
by side (each with its own .venv), median of --repeats runs taken in turn.

    .venv/bin/python benchmarks/bench_startup.py --repeats 5
    .venv/bin/python benchmarks/bench_startup.py --checkout /path/to/old --checkout .

The child runs etgl's own CLI entry with one change: the trial's first episode, where the
first frame is taken, prints the wall clock and exits. So the figure holds the interpreter,
every import, the registry and plugins, the config checks, the run folder and the build of
env, explorer, buffer and agent. The child's CPU time is printed beside it: on a loaded
machine the wall time grows, the CPU time much less.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = """
import os, sys, time
import etgl_cli.trial as trial

def first_frame(self):
    usage = os.times()
    print(f"FIRST_FRAME {time.time()} {usage.user + usage.system}", flush=True)
    os._exit(0)

trial.Trial.run_episode = first_frame
from etgl_cli.cli import main
sys.argv = ["etgl", *sys.argv[1:]]
main()
"""

TRAIN = [
    "train", "--env", "wallmaze", "--preset", "etgl-model", "--frames", "1000",
    "--set", "schedule.warmup=100", "--set", "schedule.eval_every=100", "--quiet",
]  # fmt: skip


def one_start(python: Path, cwd: Path) -> tuple[float, float]:
    """(wall seconds to the first frame, the child's CPU seconds by then)."""
    with tempfile.TemporaryDirectory() as out:
        started = time.time()
        done = subprocess.run(
            [str(python), "-c", CHILD, *TRAIN, "--out", f"{out}/run"],
            cwd=cwd, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    line = next((x for x in done.stdout.splitlines() if x.startswith("FIRST_FRAME")), None)
    if line is None:
        raise SystemExit(f"{cwd}: no first frame\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
    _, at, cpu = line.split()
    return float(at) - started, float(cpu)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkout", type=Path, action="append", help="repeatable; default .")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    checkouts = [c.resolve() for c in (args.checkout or [Path(".")])]
    times: dict[Path, list[tuple[float, float]]] = {c: [] for c in checkouts}
    for _ in range(args.repeats):
        for checkout in checkouts:  # in turn, so load drifts alike over both
            times[checkout].append(one_start(checkout / ".venv" / "bin" / "python", checkout))
    load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
    print(f"start to first frame, median of {args.repeats} (load average {load}):")
    for checkout, runs in times.items():
        wall = statistics.median(t for t, _ in runs)
        cpu = statistics.median(c for _, c in runs)
        print(f"  {checkout}: {wall:.2f} s wall, {cpu:.2f} CPU s")
    if len(checkouts) > 1:
        base = statistics.median(c for _, c in times[checkouts[0]])
        for checkout in checkouts[1:]:
            cpu = statistics.median(c for _, c in times[checkout])
            print(f"  CPU ratio {checkout.name} / {checkouts[0].name}: {cpu / base:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
