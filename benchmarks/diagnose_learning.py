"""Why did a run's greedy policy (not) learn? Reads a run folder's checkpoint and episodes.

Prints, for a DDPG-family run on a 2-D maze (U-maze, Wall-maze, Point-push):
- training episodes that reached the goal, per block of episodes, and where the last ones ended;
- what D_e and D_beta hold, and the share of each update phase's batches D_e gives (GDRB);
- the greedy policy from the start: where it goes, Q(s, mu(s)) on the way, its action and
  dQ/da where it ends;
- the successful episodes in D_e: the critic's Q(s_t, a_t) against their longest-return
  (Monte-Carlo) targets along the path, and Q(s_0, mu(s_0)) against Q(s_0, a_0) at the start;
- V(x, y) = Q(s, mu(s)) over the maze (heading and velocities of the start state).

    python benchmarks/diagnose_learning.py runs/<run>
"""

from __future__ import annotations

import argparse
import csv
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from etgl_cli.build import build_components
from etgl_cli.component_state import restore_checkpoint
from etgl_cli.runfolder.checkpoints import load_checkpoint
from etgl_cli.runfolder.run_config import load_run_config
from etgl_plugins.buffers.gdrb import gdrb_split


def q_value(algo, x: np.ndarray, a: np.ndarray | None = None) -> np.ndarray:
    with torch.no_grad():
        xt = torch.as_tensor(x, dtype=torch.float32)
        at = algo.actor(xt) if a is None else torch.as_tensor(a, dtype=torch.float32)
        q = algo.critic(xt, at)
        if isinstance(q, tuple):
            q = q[0]
        return q.numpy()


def training_summary(run_dir: Path, blocks: int) -> None:
    with (run_dir / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    size = max(len(rows) // blocks, 1)
    print(f"training episodes: {len(rows)}; reached the goal, per block of {size}:")
    parts = []
    for start in range(0, len(rows), size):
        block = rows[start : start + size]
        parts.append(
            f"{sum(int(r['success']) for r in block)}/{len(block)} "
            f"(to {int(block[-1]['frames']) // 1000}k)"
        )
    print("  " + ", ".join(parts))
    last = rows[-200:]
    ends = Counter(
        (round(float(r["final_x"])), round(float(r["final_y"])))
        for r in last
        if not int(r["success"])
    )
    failed = sum(ends.values())
    top = ", ".join(f"({x}, {y}) x{n}" for (x, y), n in ends.most_common(4))
    print(f"  last {len(last)} episodes: {failed} failed, ending around {top}")


def buffer_summary(comps, config) -> None:
    buffer = comps.buffer
    for name in ("beta", "e"):
        storage = getattr(buffer, name, None)
        if storage is not None:
            lengths = storage.episode_length[storage.live_episodes()]
            mean = f", mean length {lengths.mean():.0f}" if len(lengths) else ""
            print(f"D_{name}: {storage.num_episodes} episodes, {len(storage)} transitions{mean}")
    if hasattr(buffer, "e"):
        count = config.schedule.updates_per_episode
        split = [f"{p:.1f}: {count - gdrb_split(count, p)}" for p in np.linspace(0, 1, 11)]
        print(f"batches from D_e of {count}, by progress: " + ", ".join(split))


def greedy_rollout(comps, algo, seed: int) -> None:
    env = comps.eval_env
    policy = algo.policy()
    obs, _ = env.reset(seed=seed)
    inputs, path = [], []
    success = False
    while True:
        x = np.concatenate([obs["observation"], obs["desired_goal"]]).astype(np.float32)
        inputs.append(x)
        path.append(obs["achieved_goal"].copy())
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            success = bool(info.get("is_success", terminated))
            break
    inputs_arr = np.stack(inputs)
    q = q_value(algo, inputs_arr)
    marks = np.linspace(0, len(inputs) - 1, 6).astype(int)
    print(f"greedy episode: {len(inputs)} steps, success {success}")
    for t in marks:
        px, py = path[t][:2]
        print(f"  t={t:3d} at ({px:6.2f}, {py:6.2f})  Q(s, mu(s)) = {q[t]:+.4f}")
    end = torch.as_tensor(inputs_arr[-1:])
    action = algo.actor(end).detach().requires_grad_(True)
    qa = algo.critic(end, action)
    qa = qa[0] if isinstance(qa, tuple) else qa
    qa.sum().backward()
    print(
        f"  at the end: mu(s) = {np.round(action.detach().numpy()[0], 3)}, "
        f"dQ/da = {np.round(action.grad.numpy()[0], 5)}"
    )


def success_paths(comps, algo, gamma: float, episodes: int) -> None:
    storage = getattr(comps.buffer, "e", None)
    if storage is None or not storage.num_episodes:
        print("D_e is empty: no successful episode to read")
        return
    print(f"successful episodes in D_e (the {episodes} newest): Q(s_t, a_t) / target along them")
    for ep in storage.live_episodes()[-episodes:]:
        slots = storage.episode_slots(int(ep))
        x = np.concatenate([storage.obs[slots], storage.desired[slots]], axis=1)
        rewards = storage.reward[slots].astype(np.float64)
        targets = np.zeros(len(slots))
        acc = 0.0
        for t in range(len(slots) - 1, -1, -1):  # Monte-Carlo: the episode ended at the goal
            acc = rewards[t] + gamma * acc
            targets[t] = acc
        q = q_value(algo, x, storage.action[slots])
        q_mu = q_value(algo, x[:1])[0]
        marks = np.linspace(0, len(slots) - 1, 5).astype(int)
        along = ", ".join(f"t={t}: {q[t]:+.3f}/{targets[t]:+.3f}" for t in marks)
        a0, mu0 = storage.action[slots[0]], algo.policy().forward(x[:1])[0]
        print(
            f"  {len(slots)} steps, start ({x[0, 0]:.1f}, {x[0, 1]:.1f}): {along}; "
            f"Q(s0, mu(s0)) = {q_mu:+.3f}, a0 = {np.round(a0, 2)}, mu(s0) = {np.round(mu0, 2)}"
        )


def value_map(comps, algo, seed: int, step: float) -> None:
    obs, _ = comps.eval_env.reset(seed=seed)
    base = np.concatenate([obs["observation"], obs["desired_goal"]]).astype(np.float32)
    xs = np.arange(-2 + step / 2, 18, step)
    print("V(x, y) = Q(s, mu(s)) x 100, rows from the top (y), columns x:")
    print("        " + " ".join(f"{x:5.0f}" for x in xs))
    for y in xs[::-1]:
        grid = np.repeat(base[None], len(xs), axis=0)
        grid[:, 0], grid[:, 1] = xs, y
        v = q_value(algo, grid) * 100
        print(f"  {y:5.1f} " + " ".join(f"{val:5.1f}" for val in v))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--blocks", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--map-step", type=float, default=2.0)
    args = parser.parse_args()
    config = load_run_config(args.run_dir)
    comps = build_components(config)
    saved = load_checkpoint(args.run_dir).state
    restore_checkpoint(comps, saved)
    algo = comps.algo
    print(f"run {args.run_dir}: checkpoint at {saved['loop']['frames']:,} frames")
    training_summary(args.run_dir, args.blocks)
    buffer_summary(comps, config)
    greedy_rollout(comps, algo, config.seed)
    success_paths(comps, algo, comps.ctx.gamma, args.episodes)
    value_map(comps, algo, config.seed, args.map_step)


if __name__ == "__main__":
    main()
