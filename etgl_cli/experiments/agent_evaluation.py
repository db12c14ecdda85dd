"""One agent's evaluation: N greedy episodes on a fresh env seeded once, their rows (the
episode's end point), the success rate with its 95% Wilson interval, and the files
``etgl evaluate`` writes for it (summary.json, episodes.csv, the ends over the layout)."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from etgl_cli.signals import StopSignal, signal_name
from etgl_cli.video import greedy_episodes

if TYPE_CHECKING:
    from etgl_cli.api import Agent

WILSON_Z = 1.959963984540054  # the 97.5% normal quantile: a 95% interval
MAX_EPISODES = 1_000_000  # a success rate to +-0.1% (95%); days of episodes on a CPU
MAX_VIDEO_EPISODES = 100  # a video holds MAX_VIDEO_FRAMES frames: a few each, at most


def wilson_interval(successes: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """The Wilson score interval of a success rate (sound at 0 and n successes too)."""
    if n <= 0:
        raise ValueError("a success rate needs at least one episode")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass
class Evaluation:
    """One run's evaluation: its summary and one row per episode."""

    run_dir: Path
    checkpoint: str
    checkpoint_frames: int
    actor: str
    seed: int
    episodes: list[dict[str, Any]] = field(default_factory=list)
    requested: int | None = None  # the episodes asked for (None: as many as it holds)
    interrupted: str | None = None  # the signal that stopped it short of ``requested``

    @property
    def success_rate(self) -> float:
        return sum(e["success"] for e in self.episodes) / len(self.episodes)

    @property
    def interval(self) -> tuple[float, float]:
        return wilson_interval(sum(e["success"] for e in self.episodes), len(self.episodes))

    def summary(self) -> dict[str, Any]:
        n = len(self.episodes)
        low, high = self.interval
        return {
            "run_dir": str(self.run_dir),
            "checkpoint": self.checkpoint,
            "checkpoint_frames": self.checkpoint_frames,
            "actor": self.actor,
            "seed": self.seed,
            "episodes": n,
            "success_rate": self.success_rate,
            "success_low_95": low,
            "success_high_95": high,
            "mean_return": sum(e["return"] for e in self.episodes) / n,
            "mean_length": sum(e["length"] for e in self.episodes) / n,
            "episodes_requested": self.requested if self.requested is not None else n,
            "interrupted": self.interrupted,
        }


def episode_rows(agent: Any, env: Any, episodes: int, seed: int) -> Iterator[dict[str, Any]]:
    """``episodes`` greedy episodes of ``agent`` on ``env`` (reset with ``seed`` first, then
    unseeded), a row each for episodes.csv, each as soon as it ends."""
    from etgl_cli.episodes import end_point  # numpy: not on `etgl --help`'s path

    for i in range(episodes):
        (track,) = greedy_episodes(agent, env, 1, seed if i == 0 else None)
        yield {
            "episode": i + 1,
            "success": int(track["success"]),
            "return": track["return"],
            "length": track["length"],
            **end_point(track["final"]),
        }


def evaluate_agent(
    agent: Agent,
    episodes: int,
    seed: int,
    signals: StopSignal | None = None,
    done: Callable[[], None] = lambda: None,
) -> Evaluation:
    """A run's loaded agent over ``episodes`` episodes (``done()`` after each). A signal caught
    by ``signals`` ends it after the episode under way (a second one: at once, that episode
    dropped), keeping the episodes that finished; ``interrupted`` names the signal."""
    env = agent.make_env()
    evaluation = Evaluation(
        agent.run_dir, agent.checkpoint, agent.checkpoint_frames, agent.actor, seed, [], episodes
    )
    try:
        for row in episode_rows(agent, env, episodes, seed):
            evaluation.episodes.append(row)
            done()
            if signals is not None and signals.received is not None:
                break
    except KeyboardInterrupt:  # a second signal, mid-episode
        if signals is None:
            raise
    finally:
        env.close()
    if len(evaluation.episodes) < episodes:
        evaluation.interrupted = signal_name(signals.received if signals else None)
    return evaluation


def write_evaluation(evaluation: Evaluation, folder: Path) -> list[Path]:
    """summary.json, episodes.csv and (envs with a layout) ends.png into ``folder``."""
    from etgl_cli.runfolder.files import atomic_write

    folder.mkdir(parents=True, exist_ok=True)
    atomic_write(folder / "summary.json", json.dumps(evaluation.summary(), indent=2))
    with open(folder / "episodes.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(evaluation.episodes[0]))
        writer.writeheader()
        writer.writerows(evaluation.episodes)
    written = [folder / "summary.json", folder / "episodes.csv"]
    figure = _ends_figure(evaluation)
    if figure is not None:
        figure.savefig(folder / "ends.png")
        written.append(folder / "ends.png")
    return written


def _ends_figure(evaluation: Evaluation) -> Any:
    from etgl_cli.build import make_env
    from etgl_cli.plots import agg_figure
    from etgl_cli.runfolder.run_config import load_run_config

    env = make_env(load_run_config(evaluation.run_dir))
    draw = getattr(env.unwrapped, "plot_layout", None)
    if not callable(draw):
        return None
    fig = agg_figure(5.0, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    draw(ax)
    for success, colour, label in ((1, "tab:green", "reached the goal"), (0, "tab:red", "not")):
        points = [
            (e["final_x"], e["final_y"]) for e in evaluation.episodes if e["success"] == success
        ]
        if points:
            xs, ys = zip(*points, strict=True)
            ax.scatter(xs, ys, s=12, color=colour, alpha=0.6, label=f"{label} ({len(points)})")
    low, high = evaluation.interval
    ax.set_title(
        f"where {len(evaluation.episodes)} evaluation episodes ended\nsuccess "
        f"{evaluation.success_rate:.2f} [{low:.2f}, {high:.2f}] ({evaluation.actor} actor, "
        f"checkpoint at {evaluation.checkpoint_frames:,} frames)",
        fontsize=8,
    )
    ax.legend(fontsize=7, loc="best")
    return fig


def evaluation_name(evaluation: Evaluation) -> str:
    n = len(evaluation.episodes)
    which = "best-" if evaluation.checkpoint == "best.pt" else ""
    return f"{which}f{evaluation.checkpoint_frames}-{evaluation.actor}-n{n}-s{evaluation.seed}"
