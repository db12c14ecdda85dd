"""Wall-clock cost of epsilon_t-greedy next to DDPG on Wall-maze, same frames, side by side.

Targets (thesis 5.5 reports 1.5x and 2x; ours are tighter):

- ETGL with the perfect model / DDPG <= 1.15x, with the same updates per episode C for both
  (the DDPG preset with only the explorer switched), and also each preset with its own C
  (``etgl-model``: C = 10, GDRB, longest n-step; ``ddpg``: C = 20); the perfect model with the
  authors' stopping rule (``explorer.stop=goal``: N nodes per tree, no stop at phi = 0) beside
  the thesis's (``unvisited``);
- real-time trees / DDPG <= 1.5x (same C), with the extra environment steps they cost (tree
  steps: traversal steps, not frames). Skipped with a message when ``WallMaze`` has no
  ``action_towards``.

Per line: the training loop's wall time (``TrialResult.wall_s``: first frame to the end, so
construction and imports are excluded), the process CPU time of the trial, and the time spent
inside the explorer (``act`` + ``observe``). On a shared machine the update phases' time
varies by 10% from run to run, more than the explorer costs, so besides the plain wall ratio
the benchmark prints the explorer's own cost added to DDPG's loop,
(wall_DDPG - explorer_DDPG + explorer_X) / wall_DDPG, which that noise does not reach.
Repeats go round-robin over the lines; each line keeps its fastest run. One torch thread,
the same seed everywhere.

    .venv/bin/python benchmarks/bench_etgl_overhead.py [--frames 20000] [--warmup 2000]
        [--updates 20] [--seed 0] [--repeats 3]
"""

from __future__ import annotations

import argparse
import copy
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass
class Timing:
    result: Any
    cpu_s: float
    explorer_s: float

    @property
    def wall_s(self) -> float:
        return self.result.wall_s


def _timed(fn: Any, box: list[float]) -> Any:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            box[0] += time.perf_counter() - start

    return wrapper


def run(preset: str, frames: int, warmup: int, seed: int, **sections: Any) -> Timing:
    """One trial on Wall-maze; times its loop, its CPU and its explorer calls."""
    import etgl_cli.trial as trial
    from etgl_cli.config import resolve

    schedule = {
        "frames": frames,
        "warmup": warmup,
        "eval_every": frames,
        "eval_episodes": 1,
        **sections.pop("schedule", {}),
    }
    config = resolve(
        set_data={"seed": seed, "schedule": schedule, **sections},
        flag_data={"env": {"name": "wallmaze"}, "preset": preset},
    )
    box = [0.0]
    build = trial.build_components

    def timed_build(cfg: Any) -> Any:
        comps = build(cfg)
        comps.explorer.act = _timed(comps.explorer.act, box)
        comps.explorer.observe = _timed(comps.explorer.observe, box)
        return comps

    out = Path(tempfile.mkdtemp()) / "run"
    trial.build_components = timed_build
    cpu = time.process_time()
    try:
        result = trial.run_trial(config, out)
    finally:
        trial.build_components = build
        shutil.rmtree(out.parent)
    return Timing(result, time.process_time() - cpu, box[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--warmup", type=int, default=2_000)
    parser.add_argument("--updates", type=int, default=20, help="C for the same-C comparison")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="runs per line (fastest kept)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    from etgl_plugins.envs.wallmaze import WallMaze

    has_walk = callable(getattr(WallMaze, "action_towards", None))
    c = args.updates
    same_c = {"schedule": {"updates_per_episode": c}}

    def et(model: str, **options: Any) -> dict[str, Any]:
        return {**same_c, "explorer": {"name": "et-greedy", "model": model, **options}}

    ddpg, env, buffer, realtime = (
        f"ddpg (C={c})",
        f"et-greedy env (C={c})",
        f"et-greedy buffer (C={c})",
        f"et-greedy realtime (C={c})",
    )
    own_ddpg, own_etgl = "ddpg preset (own C=20)", "etgl-model preset (own C)"
    env_goal = f"et-greedy env stop=goal (C={c})"
    lines: list[tuple[str, str, dict[str, Any]]] = [
        (ddpg, "ddpg", same_c),
        (env, "ddpg", et("env")),
        (env_goal, "ddpg", et("env", stop="goal")),
        (buffer, "ddpg", et("buffer")),
    ]
    realtime_frames = f"et-greedy realtime (C={c}/100 fr)"
    if has_walk:
        lines.append((realtime, "ddpg", et("realtime")))
        per_frames = et("realtime")
        per_frames["schedule"] = {**per_frames["schedule"], "update_scale": "frames"}
        lines.append((realtime_frames, "ddpg", per_frames))
    lines += [(own_ddpg, "ddpg", {}), (own_etgl, "etgl-model", {})]

    # An untimed short run first: the first trial of a process pays one-off costs (torch's
    # first backward, allocator warm-up) that would otherwise land on whichever line is first.
    run("ddpg", 2 * args.warmup, args.warmup // 2, args.seed)
    results: dict[str, Timing] = {}
    for _ in range(args.repeats):
        for label, preset, sections in lines:
            timing = run(preset, args.frames, args.warmup, args.seed, **copy.deepcopy(sections))
            if label not in results or timing.wall_s < results[label].wall_s:
                results[label] = timing
    for label, *_ in lines:
        t = results[label]
        print(
            f"{label:27s} wall {t.wall_s:6.2f} s  cpu {t.cpu_s:6.2f} s  explorer "
            f"{t.explorer_s:5.2f} s  frames/s {t.result.fps:5.0f}  episodes "
            f"{t.result.episodes:4d}  updates {t.result.updates:5d}  tree steps "
            f"{t.result.tree_steps:6d}",
            flush=True,
        )

    base = results[ddpg]

    def ratios(label: str, against: Timing = base, attribute: bool = True) -> str:
        t = results[label]
        text = f"wall {t.wall_s / against.wall_s:.3f}x, cpu {t.cpu_s / against.cpu_s:.3f}x"
        if attribute:  # only where the two loops do the same env steps and updates
            attributed = (against.wall_s - against.explorer_s + t.explorer_s) / against.wall_s
            text += f", explorer cost added to DDPG's loop {attributed:.3f}x"
        return text

    print(f"\nratios on {args.frames} frames, warm-up {args.warmup} (fastest of {args.repeats}):")
    print(f"  ETGL perfect model / DDPG, same C = {c}: {ratios(env)}  (target <= 1.15)")
    print(f"  ETGL model stop=goal / DDPG, same C = {c}: {ratios(env_goal)}")
    print(
        f"    stop=goal / stop=unvisited: explorer time "
        f"{results[env_goal].explorer_s / results[env].explorer_s:.2f}x, wall "
        f"{results[env_goal].wall_s / results[env].wall_s:.3f}x"
    )
    print(f"  ETGL buffer model  / DDPG, same C = {c}: {ratios(buffer)}")
    if has_walk:
        rt = results[realtime]
        per_update = (rt.wall_s / max(rt.result.updates, 1)) / (
            base.wall_s / max(base.result.updates, 1)
        )
        print(
            f"  real-time trees    / DDPG, same C = {c}: "
            f"{ratios(realtime, attribute=False)}  (target <= 1.5)"
        )
        print(
            f"    extra env steps {rt.result.tree_steps} "
            f"({rt.result.tree_steps / max(rt.result.frames, 1):.2f} per frame); "
            f"{rt.result.episodes} episodes against {base.result.episodes} (traversal steps use "
            f"up the 100-step time limit, and C is per episode), so {rt.result.updates} "
            f"updates against {base.result.updates}; wall per update {per_update:.3f}x"
        )
        print(
            f"  real-time trees    / DDPG, C = {c} per 100 stored frames "
            f"(schedule.update_scale=frames, same updates): "
            f"{ratios(realtime_frames, attribute=False)}  (target <= 1.5)"
        )
    else:
        print(
            "  real-time trees: SKIPPED - WallMaze has no action_towards(state, target_state) "
            "(the reversible capability real-time trees need)."
        )
    print(
        f"  etgl-model preset / ddpg preset, each its own C: "
        f"{ratios(own_etgl, results[own_ddpg], attribute=False)}"
    )
    print(
        f"  (noise gauge: the two identical DDPG C=20 lines differ by "
        f"{abs(results[own_ddpg].wall_s / base.wall_s - 1) * 100:.1f}% in wall time)"
    )


if __name__ == "__main__":
    main()
