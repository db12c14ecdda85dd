"""The authors' stored Meta-World success curves (``ZeroAlster/AlphaExploration``), per seed.

Each ``success_rates`` file is a pickled list of evaluation success rates, one every 10k frames
(200 points over their 2M frames; two of their button-press ETGL seeds ran on to 6M, 600
points, so "at 2M" reads point 200, as the issue's table of their means does). This prints,
for each method and budget, every seed's success at that budget, how many seeds had any success
by then, and each seed's first success: the "authors' stored curves" rows of the README's
Meta-World tables.

    python benchmarks/authors_curves.py --repo /work/.mirror/ZeroAlster+AlphaExploration/repo \
        --task press-button --frames 60000,250000

``--repo`` is a clone or a bare git directory of the release (the fetch tool's snapshot).
``--folder`` reads one results folder of the release instead (their mazes: U-maze is
``mujoco``, Wall-maze ``maze``, Point-push ``push``), and ``--csv`` writes its curves, one
column per seed, for results/ (docs/results.md's "authors' stored curves" tables):

    python benchmarks/authors_curves.py --repo REPO --first 30000 \
        --folder "our_method/results/mujoco/full (perfect model)" \
        --csv results/authors-umaze-etgl-model/curves.csv

Their maze runs evaluate every 10k frames after a 2e4-frame warm-up, so point j is at 30k +
10k j frames (``--first 30000``; their ``main.py`` at 2c71c4f); their Meta-World runs'
500-frame warm-up puts point j at 10k (j + 1), the default.
"""

from __future__ import annotations

import argparse
import csv
import pickle
import subprocess
from pathlib import Path

METHODS = {
    "ETGL-DDPG": "our_method/results/{task}",
    "DDPG": "DDPG/results/{task}",
    "SAC": "PG-baselines/SAC/{task}",
    "TD3": "PG-baselines/TD3/{task}",
}
FRAMES_PER_POINT = 10_000


def git(repo: Path, *args: str) -> bytes:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True).stdout


def curves(repo: Path, folder: str) -> dict[str, list[float]]:
    """Each agent's curve under ``folder`` at the release's HEAD."""
    names = git(repo, "ls-tree", "-r", "--name-only", "HEAD", "--", folder).decode().splitlines()
    out = {}
    for name in sorted(n for n in names if n.endswith("/success_rates")):
        agent = name.split("/")[-2]
        out[agent] = [float(v) for v in pickle.loads(git(repo, "show", f"HEAD:{name}"))]
    return out


def first_success(curve: list[float]) -> int | None:
    return next(((i + 1) * FRAMES_PER_POINT for i, v in enumerate(curve) if v > 0), None)


def write_csv(path: Path, seeds: dict[str, list[float]], first: int) -> None:
    """frames, then one column per seed (agent1, agent2, ...), a row per stored point."""
    names = sorted(seeds, key=lambda name: (len(name), name))
    length = min(len(c) for c in seeds.values())
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["frames", *names])
        for i in range(length):
            writer.writerow([first + i * FRAMES_PER_POINT, *(f"{seeds[n][i]:g}" for n in names)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repo", type=Path, required=True)
    parser.add_argument("--task", default="press-button", help="press-button, soccer, window-open")
    parser.add_argument("--frames", default="60000,250000", help="budgets, comma-separated")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--folder", help="one results folder of the release instead of --task's")
    parser.add_argument("--first", type=int, default=FRAMES_PER_POINT, help="frames at point 0")
    parser.add_argument("--csv", type=Path, help="--folder: write its curves to this CSV")
    args = parser.parse_args()
    if args.folder:
        seeds = curves(args.repo, args.folder)
        if not seeds:
            raise SystemExit(f"no success_rates under '{args.folder}' in {args.repo}")
        if args.csv:
            write_csv(args.csv, seeds, args.first)
        print(
            f"{args.folder}: {len(seeds)} seeds, {sorted({len(c) for c in seeds.values()})} points"
        )
        return
    budgets = [int(b) for b in args.frames.split(",")]
    for method in args.methods.split(","):
        seeds = curves(args.repo, METHODS[method].format(task=args.task))
        if not seeds:
            print(f"{method}: no curves for {args.task}")
            continue
        lengths = sorted({len(c) for c in seeds.values()})
        print(f"{method} on {args.task}: {len(seeds)} seeds, {lengths} points")
        for budget in budgets:
            at = [c[budget // FRAMES_PER_POINT - 1] for c in seeds.values()]
            by = sum(any(v > 0 for v in c[: budget // FRAMES_PER_POINT]) for c in seeds.values())
            shown = ", ".join(f"{v:.1f}" for v in at)
            print(
                f"  at {budget:,}: {shown}; seeds with success > 0 at it: "
                f"{sum(v > 0 for v in at)} of {len(at)}; any by it: {by} of {len(at)}"
            )
        firsts = [first_success(c) for c in seeds.values()]
        print("  first success: " + ", ".join("never" if f is None else f"{f:,}" for f in firsts))
        at_2m = [c[2_000_000 // FRAMES_PER_POINT - 1] for c in seeds.values()]
        print(f"  at 2,000,000: mean {sum(at_2m) / len(at_2m):.2f}")


if __name__ == "__main__":
    main()
