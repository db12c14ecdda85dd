"""One seed of the learning regression (tests/test_learning.py), also run by
benchmarks/learning_test_reliability.py to measure the test's false-failure rate.

ETGL-DDPG with the perfect model on U-maze: the main job (quickstart-umaze.toml) paused at
``STOP_AT`` frames, so its numbers are those of the main job's first half. Besides the greedy
policy's best evaluation, it reads three things that do not depend on the greedy policy: how
often exploration reached the goal, how many successful episodes D_e holds, and how well the
critic fits the longest-return (Monte-Carlo) targets of those episodes (R^2 over D_e).
"""

from __future__ import annotations

import csv
import os
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch

from etgl_cli.config import load_config_file, parse_set, resolve
from etgl_cli.trial import Trial

STOP_AT = 300_000  # the first half of the main job's 600k-frame schedule
MAIN_JOB = Path(__file__).resolve().parents[1] / "examples" / "configs" / "quickstart-umaze.toml"


def probe_config(seed: int) -> Any:
    """The main job's own config (its schedule runs unchanged up to ``STOP_AT``)."""
    return resolve(file_data=load_config_file(MAIN_JOB), set_data=parse_set([f"seed={seed}"]))


def monte_carlo_fit(comps: Any, gamma: float) -> float:
    """R^2 of the critic's Q(s_t, a_t) against the Monte-Carlo returns of D_e's episodes."""
    storage = comps.buffer.e
    q_all, y_all = [], []
    for ep in storage.live_episodes():
        slots = storage.episode_slots(int(ep))
        rewards = storage.reward[slots].astype(np.float64)
        # y_t = sum_j gamma^j r_{t+j}: every D_e episode ends at the goal (no bootstrap)
        y = np.zeros(len(slots))
        acc = 0.0
        for t in range(len(slots) - 1, -1, -1):
            acc = rewards[t] + gamma * acc
            y[t] = acc
        x = torch.from_numpy(np.concatenate([storage.obs[slots], storage.desired[slots]], 1))
        with torch.no_grad():
            q_all.append(comps.algo.critic(x, torch.from_numpy(storage.action[slots])).numpy())
        y_all.append(y)
    if not y_all:
        return float("nan")
    q, y = np.concatenate(q_all), np.concatenate(y_all)
    return float(1.0 - ((q - y) ** 2).sum() / max(((y - y.mean()) ** 2).sum(), 1e-12))


def csv_checks(run_dir: Path, stop_at: int, e_capacity: int) -> dict[str, Any]:
    """What the run folder says by ``stop_at`` frames: the best evaluation, the training
    episodes that reached the goal, and how many of them D_e (FIFO of ``e_capacity``
    transitions) holds then. Reads any run of this schedule, also one that went on."""
    episodes = []
    with (run_dir / "episodes.csv").open() as f:
        for row in csv.DictReader(f):  # to the episode boundary the pause stops at
            episodes.append(row)
            if int(row["frames"]) >= stop_at:
                break
    boundary = int(episodes[-1]["frames"])
    with (run_dir / "metrics.csv").open() as f:
        evals = [
            float(r["eval_success"]) for r in csv.DictReader(f) if int(r["frames"]) <= boundary
        ]
    lengths = [int(r["length"]) for r in episodes if int(r["success"])]
    kept, room = 0, e_capacity
    for length in reversed(lengths):  # D_e keeps the newest successful episodes
        if length > room:
            break
        kept, room = kept + 1, room - length
    return {
        "best_success": max(evals, default=0.0),
        "explore_successes": len(lengths),
        "de_episodes": kept,
    }


def probe(seed: int, run_dir: str) -> dict[str, Any]:
    torch.set_num_threads(1)
    trial = Trial.start(probe_config(seed), Path(run_dir))
    result = trial.run(stop_at=STOP_AT)
    counts = csv_checks(Path(run_dir), STOP_AT, trial.config.buffer["e_capacity"])
    return {
        "seed": seed,
        **counts,
        "de_episodes_in_buffer": trial.comps.buffer.e.num_episodes,
        "final_success": result.final_success,
        "critic_r2": monte_carlo_fit(trial.comps, trial.comps.ctx.gamma),
        "wall_s": result.wall_s,
    }


# ----------------------------------------------------------------- run beside the suite

SEEDS = (0, 1)  # the learning test's seeds
_background: dict[str, Any] = {}


def _lower_priority() -> None:
    os.nice(10)  # the rest of the suite first; the probes take the core it leaves idle


def start_in_background() -> None:
    """Start the learning test's probes now (at collection), two workers at a low priority,
    so they run beside the rest of the suite instead of after it."""
    if _background:
        return
    folder = Path(tempfile.mkdtemp(prefix="etgl-learning-"))
    pool = ProcessPoolExecutor(
        min(2, os.cpu_count() or 1), mp_context=get_context("spawn"), initializer=_lower_priority
    )
    futures = [pool.submit(probe, seed, str(folder / f"s{seed}")) for seed in SEEDS]
    _background.update(pool=pool, folder=folder, futures=futures)


def results() -> list[dict[str, Any]]:
    """The probes' results: those started in the background, else run now."""
    start_in_background()
    return [future.result() for future in _background["futures"]]


def stop_background() -> None:
    """End the probes with the session, finished or not (a failed suite does not wait)."""
    if _background:
        pool = _background["pool"]
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        shutil.rmtree(_background["folder"], ignore_errors=True)
        _background.clear()
