"""One trial, one entry point: ``run_trial(config, run_dir)`` (design.md section 1).

``etgl train`` calls it, and so will the sweep executors and ``--resume``: nothing a trial
needs lives outside its config. The loop below is thesis Algorithm 2 (act until success or the
time limit) followed by Algorithm 3 (store the episode, then C updates), and reads top to
bottom; it calls components only through their Protocols and is the only code that steps the
real environment.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from etgl_cli.build import Components, build_components
from etgl_cli.config import RunConfig, dump_for_file
from etgl_cli.errors import UserError
from etgl_cli.protocols import Transition
from etgl_cli.records import EPISODE_COLUMNS, METRIC_COLUMNS, CsvSink, Sink, TensorBoardSink
from etgl_cli.seeding import component_seed
from etgl_cli.storage import EpisodeBuilder

RUN_FILES = ("config.toml", "metrics.csv", "episodes.csv", "checkpoint.pt", "summary.json")


@dataclass
class TrialResult:
    run_dir: Path
    frames: int
    episodes: int
    final_success: float
    best_success: float
    final_return: float
    tree_steps: int
    updates: int
    wall_s: float
    fps: float
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k not in ("run_dir", "extra")}
        out["run_dir"] = str(self.run_dir)
        out.update(self.extra)
        return out


def default_run_dir(config: RunConfig, root: Path = Path("runs")) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    env = config.env["name"].replace(":", "-").replace("/", "-")
    return root / f"{env}-{config.preset}-s{config.seed}-{stamp}"


def check_run_dir(path: Path) -> Path:
    """Refuse a file, or a folder that already holds run data (nothing is created)."""
    if path.exists() and not path.is_dir():
        raise UserError(f"--out '{path}' is a file; give a folder for the run (it is created).")
    if path.is_dir() and any((path / name).exists() for name in RUN_FILES):
        raise UserError(
            f"--out '{path}' already holds a run; etgl never overwrites run data. Pick a new "
            "folder, or leave --out off for a fresh one under runs/."
        )
    return path


def prepare_run_dir(path: Path) -> Path:
    """Create the run folder after ``check_run_dir``'s checks."""
    check_run_dir(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"Cannot create the run folder '{path}': {err.strerror}.") from None
    return path


def atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def evaluate(comps: Components, episodes: int, seed: int | None) -> tuple[float, float]:
    """Success rate and mean return of the deterministic policy on the evaluation env."""
    env = comps.eval_env
    policy = comps.algo.policy()
    successes = 0
    total_return = 0.0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed if i == 0 else None)
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total_return += float(reward)
            if terminated or truncated:
                successes += bool(info.get("is_success", terminated))
                break
    return successes / episodes, total_return / episodes


def run_trial(config: RunConfig, run_dir: Path, sinks: Sequence[Sink] = ()) -> TrialResult:
    """Train one agent from ``config``, writing everything into ``run_dir``.

    Every check (names, values, capabilities, the run folder) happens before anything is
    written, so a mistake never leaves a half-made run folder behind.
    """
    torch.set_num_threads(config.torch_threads)
    check_run_dir(run_dir)
    comps = build_components(config)  # capability checks happen here, before any output
    if config.tensorboard:
        TensorBoardSink.check_available()
    prepare_run_dir(run_dir)
    if config.tensorboard:
        sinks = [*sinks, TensorBoardSink(run_dir)]
    (run_dir / "config.toml").write_text(dump_for_file(config))
    atomic_write(run_dir / "run.json", json.dumps({"status": "running"}).encode())
    env, explorer, buffer, returns, relabel, algo = (
        comps.env,
        comps.explorer,
        comps.buffer,
        comps.returns,
        comps.relabel,
        comps.algo,
    )
    schedule = config.schedule
    ctx = comps.ctx
    explorer_keys = sorted(explorer.stats())
    csv_sink = CsvSink(
        run_dir, [*EPISODE_COLUMNS, *explorer_keys], [*METRIC_COLUMNS, *explorer_keys]
    )
    all_sinks: list[Sink] = [csv_sink, *sinks]

    builder = EpisodeBuilder(ctx.obs_dim, ctx.goal_dim, ctx.act_dim, ctx.horizon)
    env_seed = component_seed(config.seed, "env")
    eval_seed = component_seed(config.seed, "eval_env")
    frames = episodes = tree_steps = updates = 0
    next_eval = schedule.eval_every
    last_eval_frames = -1
    loss_sums: dict[str, Any] = {}
    loss_count = 0
    update_credit = 0.0  # update_scale="frames": updates earned by stored frames, not yet run
    evals: list[tuple[float, float]] = []
    start = time.perf_counter()

    def record_eval() -> None:
        nonlocal loss_sums, loss_count, last_eval_frames
        success, mean_return = evaluate(
            comps, schedule.eval_episodes, eval_seed if not evals else None
        )
        evals.append((success, mean_return))
        wall = time.perf_counter() - start
        losses = {k: float(v) / loss_count for k, v in loss_sums.items()} if loss_count else {}
        row = {
            "frames": frames,
            "episodes": episodes,
            "eval_success": success,
            "eval_return": mean_return,
            "critic_loss": losses.get("critic_loss", ""),
            "actor_loss": losses.get("actor_loss", ""),
            "updates": updates,
            "tree_steps": tree_steps,
            "fps": frames / max(wall, 1e-9),
            "wall_s": wall,
            **explorer.stats(),
        }
        for sink in all_sinks:
            sink.on_eval(row)
        loss_sums, loss_count, last_eval_frames = {}, 0, frames

    try:
        while frames < schedule.frames:
            # Algorithm 2: act until success or the time limit.
            obs, info = env.reset(seed=env_seed if episodes == 0 else None)
            explorer.begin_episode(obs)
            builder.reset()
            policy = algo.policy()
            episode_return = 0.0
            while True:
                choice = explorer.act(obs, policy)
                next_obs, reward, terminated, truncated, info = env.step(choice.action)
                # A traversal step that reaches the goal is stored: success must reach the buffer.
                stored = choice.stored or terminated
                if stored:
                    builder.append(
                        obs, choice.action, reward, next_obs, terminated, choice.exploratory
                    )
                    frames += 1
                    episode_return += float(reward)
                else:
                    tree_steps += 1
                explorer.observe(
                    Transition(obs, choice.action, float(reward), next_obs, terminated, truncated),
                    stored,
                )
                if terminated or truncated:
                    break
                obs = next_obs
            success = bool(info.get("is_success", terminated))
            episodes += 1
            if builder.length:
                buffer.add_episode(builder.finish(truncated=not terminated, success=success))
            final = next_obs["achieved_goal"]
            row = {
                "episode": episodes,
                "frames": frames,
                "return": episode_return,
                "length": builder.length,
                "success": int(success),
                "final_x": float(final[0]),
                "final_y": float(final[1]) if len(final) > 1 else "",
                **explorer.stats(),
            }
            for sink in all_sinks:
                sink.on_episode(row)

            # Algorithm 3: C updates after the episode, once warm-up is over.
            count = 0
            if frames >= schedule.warmup and len(buffer):
                count = schedule.updates_per_episode
                if schedule.update_scale == "frames":
                    update_credit += count * builder.length / ctx.horizon
                    count = int(update_credit)
                    update_credit -= count
            if count:
                progress = min(frames / schedule.frames, 1.0)
                for sample in buffer.sample_batches(count, schedule.batch_size, progress):
                    sample = relabel.relabel(sample)
                    stats = algo.update(returns.targets(sample))
                    buffer.feedback(sample, stats.get("td_error"))
                    for key in ("critic_loss", "actor_loss"):
                        loss_sums[key] = loss_sums.get(key, 0.0) + stats[key]
                    loss_count += 1
                    updates += 1
                algo.sync_inference()

            while frames >= next_eval:
                record_eval()
                next_eval += schedule.eval_every
        if last_eval_frames != frames:
            record_eval()
    finally:
        for sink in all_sinks:
            sink.close()

    wall = time.perf_counter() - start
    final_success, final_return = evals[-1]
    result = TrialResult(
        run_dir=run_dir,
        frames=frames,
        episodes=episodes,
        final_success=final_success,
        best_success=max(s for s, _ in evals),
        final_return=final_return,
        tree_steps=tree_steps,
        updates=updates,
        wall_s=wall,
        fps=frames / max(wall, 1e-9),
    )
    save_checkpoint(
        run_dir,
        comps,
        {
            "frames": frames,
            "episodes": episodes,
            "tree_steps": tree_steps,
            "updates": updates,
            "next_eval": next_eval,
            "update_credit": update_credit,
            "csv_rows": dict(csv_sink.rows),
            "evals": evals,
        },
    )
    atomic_write(run_dir / "summary.json", json.dumps(result.as_dict(), indent=2).encode())
    atomic_write(run_dir / "run.json", json.dumps({"status": "finished"}).encode())
    return result


def save_checkpoint(run_dir: Path, comps: Components, loop: dict[str, Any]) -> None:
    """Everything needed to continue: every component's state, the env streams, counters."""
    state = {
        "loop": loop,
        "algo": comps.algo.state_dict(),
        "explorer": comps.explorer.state_dict(),
        "buffer": comps.buffer.state_dict(),
        "returns": getattr(comps.returns, "state_dict", dict)(),
        "relabel": comps.relabel.state_dict(),
        "env_rng": comps.env.unwrapped.np_random.bit_generator.state,
        "eval_env_rng": comps.eval_env.unwrapped.np_random.bit_generator.state,
        "env_state": _env_state(comps.env),
    }
    tmp = run_dir / "checkpoint.pt.tmp"
    torch.save(state, tmp)
    os.replace(tmp, run_dir / "checkpoint.pt")


def restore_checkpoint(comps: Components, state: dict[str, Any]) -> dict[str, Any]:
    """Load a ``save_checkpoint`` state into freshly built components; returns the counters."""
    comps.algo.load_state_dict(state["algo"])
    comps.explorer.load_state_dict(state["explorer"])
    comps.buffer.load_state_dict(state["buffer"])
    if hasattr(comps.returns, "load_state_dict"):
        comps.returns.load_state_dict(state["returns"])
    comps.relabel.load_state_dict(state["relabel"])
    comps.env.unwrapped.np_random.bit_generator.state = state["env_rng"]
    comps.eval_env.unwrapped.np_random.bit_generator.state = state["eval_env_rng"]
    if state.get("env_state") is not None:
        comps.env.unwrapped.set_state(state["env_state"])
    return state["loop"]


def _env_state(env: Any) -> np.ndarray | None:
    base = env.unwrapped
    return base.get_state() if hasattr(base, "get_state") else None
