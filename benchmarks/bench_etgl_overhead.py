"""CPU cost of ETGL-DDPG next to DDPG per frame, on Wall-maze, U-maze and Point-push side by side.

For each environment two runs of the same frames: the ``ddpg`` preset and the ``etgl-model``
preset, each with its own C (updates per episode), buffer and returns, as the thesis compares
them (5.5: 1.5x). Per line: the process CPU seconds of the training loop and where they went,
timed per call in CPU time of the thread (one torch thread):

- ``explorer``: epsilon_t-greedy's (or the Gaussian noise's) ``act`` and ``observe``, the
  greedy action's actor forward included; ``trees' MuJoCo``: of it, MuJoCo's own steps inside
  the tree searches (native batch steps and ``mj_step``; none on Wall-maze, a numpy model);
- ``env``: the training env's ``step``; ``update``: sampling, returns and the updates;
  ``eval``: the evaluations; ``other``: the rest of the loop (episode storage, bookkeeping).

Then, per environment, the ratio etgl-model / ddpg of CPU per frame, and what ETGL's extra CPU
per frame is made of. Start-up (imports, building the components) is outside the timed loop,
and a first untimed run pays one-off costs. Repeats go round-robin over the lines; each line
keeps its run of least CPU (on a shared machine another process's load inflates CPU time too,
less than wall time). ``--same-c`` adds the Wall-maze lines with one C for all (the DDPG preset
with only the explorer switched: perfect model, both stop rules, B_M, real-time trees).

    .venv/bin/python benchmarks/bench_etgl_overhead.py [--envs wallmaze,umaze,pointpush]
        [--frames 20000] [--warmup 2000] [--repeats 2] [--seed 0] [--same-c] [--updates 20]
"""

from __future__ import annotations

import argparse
import copy
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

PARTS = ("explorer", "trees' MuJoCo", "env", "update", "eval")


@dataclass
class Timing:
    result: Any
    cpu_s: float
    parts: dict[str, float] = field(default_factory=dict)

    @property
    def per_frame_us(self) -> float:
        return self.cpu_s / max(self.result.frames, 1) * 1e6

    def part_us(self, name: str) -> float:
        return self.parts.get(name, 0.0) / max(self.result.frames, 1) * 1e6


class Clock:
    """CPU time of the calling thread spent in wrapped calls, by part; MuJoCo's steps are
    counted (as "trees' MuJoCo") only inside the explorer's calls."""

    def __init__(self) -> None:
        self.parts = dict.fromkeys(PARTS, 0.0)
        self.in_explorer = False

    def wrap(self, fn: Callable[..., Any], part: str) -> Callable[..., Any]:
        clock, parts = time.thread_time, self.parts

        def timed(*args: Any, **kwargs: Any) -> Any:
            start = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                parts[part] += clock() - start

        return timed

    def wrap_explorer(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        timed = self.wrap(fn, "explorer")

        def inside(*args: Any, **kwargs: Any) -> Any:
            self.in_explorer = True
            try:
                return timed(*args, **kwargs)
            finally:
                self.in_explorer = False

        return inside

    def wrap_native(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        clock, parts = time.thread_time, self.parts

        def native(*args: Any) -> Any:
            if not self.in_explorer:
                return fn(*args)
            start = clock()
            try:
                return fn(*args)
            finally:
                parts["trees' MuJoCo"] += clock() - start

        return native


def run(preset: str, env: str, frames: int, warmup: int, seed: int, **sections: Any) -> Timing:
    """One trial; times its loop's CPU and its parts."""
    import mujoco

    import etgl_cli.trial as trial
    import etgl_cli.trial_checks as trial_checks
    from etgl_cli.config import resolve
    from etgl_cli.evaluation import evaluate
    from etgl_cli.trial_open import run_trial
    from etgl_plugins.envs.point_robot.simulate import StateRows

    schedule = {
        "frames": frames,
        "warmup": warmup,
        "eval_every": frames,
        "eval_episodes": 1,
        **sections.pop("schedule", {}),
    }
    config = resolve(
        set_data={"seed": seed, "schedule": schedule, **sections},
        flag_data={"env": {"name": env}, "preset": preset},
    )
    clock = Clock()
    build = trial_checks.build_components

    def timed_build(cfg: Any) -> Any:
        comps = build(cfg)
        comps.explorer.act = clock.wrap_explorer(comps.explorer.act)
        comps.explorer.observe = clock.wrap_explorer(comps.explorer.observe)
        comps.env.step = clock.wrap(comps.env.step, "env")
        comps.algo.update = clock.wrap(comps.algo.update, "update")
        comps.buffer.sample_batches = clock.wrap(comps.buffer.sample_batches, "update")
        comps.returns.targets = clock.wrap(comps.returns.targets, "update")
        return comps

    out = Path(tempfile.mkdtemp()) / "run"
    saved = (mujoco.mj_step, StateRows.step)
    trial_checks.build_components = timed_build
    trial.evaluate = clock.wrap(evaluate, "eval")
    mujoco.mj_step = clock.wrap_native(saved[0])
    StateRows.step = clock.wrap_native(saved[1])  # type: ignore[method-assign]
    cpu = time.process_time()
    try:
        result = run_trial(config, out)
    finally:
        trial_checks.build_components, trial.evaluate = build, evaluate
        mujoco.mj_step, StateRows.step = saved  # type: ignore[method-assign]
        shutil.rmtree(out.parent)
    return Timing(result, time.process_time() - cpu, clock.parts)


def same_c_lines(c: int, has_walk: bool) -> list[tuple[str, str, str, dict[str, Any]]]:
    """Wall-maze with one C for every line: the DDPG preset with only the explorer switched."""
    same_c = {"schedule": {"updates_per_episode": c}}

    def et(model: str, **options: Any) -> dict[str, Any]:
        return {**same_c, "explorer": {"name": "et-greedy", "model": model, **options}}

    lines = [
        (f"wallmaze ddpg (C={c})", "wallmaze", "ddpg", same_c),
        (f"wallmaze et-greedy env (C={c})", "wallmaze", "ddpg", et("env")),
        (f"wallmaze env stop=goal (C={c})", "wallmaze", "ddpg", et("env", stop="goal")),
        (f"wallmaze et-greedy buffer (C={c})", "wallmaze", "ddpg", et("buffer")),
    ]
    if has_walk:
        per_frames = et("realtime")
        per_frames["schedule"] = {**per_frames["schedule"], "update_scale": "frames"}
        lines += [
            (f"wallmaze realtime (C={c})", "wallmaze", "ddpg", et("realtime")),
            (f"wallmaze realtime (C={c}/100 fr)", "wallmaze", "ddpg", per_frames),
        ]
    return lines


def print_line(label: str, t: Timing) -> None:
    parts = "  ".join(f"{name} {t.part_us(name):6.0f}" for name in PARTS)
    other = t.per_frame_us - sum(t.part_us(name) for name in PARTS if name != "trees' MuJoCo")
    print(
        f"{label:34s} cpu {t.cpu_s:6.2f} s {t.per_frame_us:6.0f} us/frame | {parts}  other "
        f"{other:5.0f} | episodes {t.result.episodes:4d} updates {t.result.updates:5d}",
        flush=True,
    )


def print_ratios(envs: list[str], results: dict[str, Timing]) -> None:
    print("\netgl-model / ddpg, each preset with its own C (CPU per frame):")
    for env in envs:
        ddpg, etgl = results[f"{env} ddpg"], results[f"{env} etgl-model"]
        extra = {name: etgl.part_us(name) - ddpg.part_us(name) for name in PARTS}
        total = etgl.per_frame_us - ddpg.per_frame_us
        trees = etgl.part_us("trees' MuJoCo")
        print(
            f"  {env:9s} {etgl.per_frame_us / ddpg.per_frame_us:5.2f}x  (target <= 1.3; thesis "
            f"1.5)  extra {total:5.0f} us/frame: explorer {extra['explorer']:+5.0f} (trees' "
            f"MuJoCo {trees:4.0f}, the rest {extra['explorer'] - trees:+5.0f}), env "
            f"{extra['env']:+4.0f}, update {extra['update']:+5.0f}, eval {extra['eval']:+4.0f}"
        )
    floors = []
    for env in envs:
        etgl, ddpg = results[f"{env} etgl-model"], results[f"{env} ddpg"]
        without = etgl.per_frame_us - etgl.part_us("trees' MuJoCo")
        floors.append(f"{env} {without / ddpg.per_frame_us:.2f}x")
    print(
        "  without the trees' MuJoCo steps (what the Python around them costs): "
        + ", ".join(floors)
    )


def print_same_c(results: dict[str, Timing], c: int, has_walk: bool) -> None:
    base = results[f"wallmaze ddpg (C={c})"]
    print(f"\nWall-maze, same C = {c} (CPU per frame against DDPG's):")
    for label in [k for k in results if k.startswith("wallmaze ") and f"C={c}" in k]:
        if label != f"wallmaze ddpg (C={c})":
            t = results[label]
            print(f"  {label:34s} {t.per_frame_us / base.per_frame_us:.3f}x")
    if not has_walk:
        print("  real-time trees: SKIPPED - WallMaze has no action_towards(state, target_state).")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="wallmaze,umaze,pointpush")
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--warmup", type=int, default=2_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2, help="runs per line (least CPU kept)")
    parser.add_argument("--same-c", action="store_true", help="add Wall-maze's same-C lines")
    parser.add_argument("--updates", type=int, default=20, help="C of the same-C lines")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    from etgl_plugins.envs.wallmaze.env import WallMaze

    envs = args.envs.split(",")
    lines: list[tuple[str, str, str, dict[str, Any]]] = []
    for env in envs:
        lines += [(f"{env} ddpg", env, "ddpg", {}), (f"{env} etgl-model", env, "etgl-model", {})]
    has_walk = callable(getattr(WallMaze, "action_towards", None))
    if args.same_c:
        lines += same_c_lines(args.updates, has_walk)
    # An untimed short run first: the first trial of a process pays one-off costs (torch's
    # first backward, allocator warm-up) that would otherwise land on whichever line is first.
    run("ddpg", envs[0], 2 * args.warmup, args.warmup // 2, args.seed)
    results: dict[str, Timing] = {}
    for _ in range(args.repeats):
        for label, env, preset, sections in lines:
            timing = run(
                preset, env, args.frames, args.warmup, args.seed, **copy.deepcopy(sections)
            )
            if label not in results or timing.cpu_s < results[label].cpu_s:
                results[label] = timing
    print(
        f"\n{args.frames} frames, warm-up {args.warmup}, seed {args.seed}; each line the least "
        f"CPU of {args.repeats} runs; parts in CPU us a frame"
    )
    for label, *_ in lines:
        print_line(label, results[label])
    print_ratios(envs, results)
    if args.same_c:
        print_same_c(results, args.updates, has_walk)


if __name__ == "__main__":
    main()
