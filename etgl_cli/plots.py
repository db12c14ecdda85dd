"""Figures of one run folder, drawn from its CSV files alone (``etgl train`` calls them at the end).

``plot_success_curve(run_dir)`` writes ``success_curve.png``: the deterministic policy's
evaluation success rate at every evaluation (``metrics.csv``), and the share of training
episodes that reached the goal in windows of frames (``episodes.csv``: exploration and policy
together), with epsilon on a second axis where the explorer reports one. It is a by-product:
it never raises (a missing column, an unwritable folder or a broken matplotlib leave the run
as it is and return None), and it costs well under a second.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path
from typing import Any

SUCCESS_CURVE = "success_curve.png"
TRAIN_WINDOWS = 40
"""Windows of frames over which the training-episode success share is averaged."""


def agg_figure(width: float, height: float, dpi: int = 110) -> Any:
    """A matplotlib figure on the Agg canvas (no display needed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def frame_layout(ax: Any, legend: bool = True) -> None:
    """A drawn layout (an env's ``plot_layout``) made readable: its coordinates on both axes
    (layouts hide the ticks), x and y labelled, and a legend of what the drawing labelled
    (start, goal) where ``legend``."""
    from matplotlib.ticker import AutoLocator

    ax.xaxis.set_major_locator(AutoLocator())
    ax.yaxis.set_major_locator(AutoLocator())
    ax.tick_params(labelsize=6)
    ax.set_xlabel("x", fontsize=7, labelpad=1)
    ax.set_ylabel("y", fontsize=7, labelpad=1)
    handles, labels = ax.get_legend_handles_labels()
    if legend and handles:
        ax.legend(handles, labels, fontsize=6, loc="best", framealpha=0.8)


def _read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _number(text: str | None) -> float | None:
    try:
        value = float(text) if text not in (None, "") else None
    except ValueError:
        return None
    return value if value is not None and math.isfinite(value) else None


def _series(rows: list[dict[str, str]], x: str, y: str) -> tuple[list[float], list[float]]:
    xs, ys = [], []
    for row in rows:
        a, b = _number(row.get(x)), _number(row.get(y))
        if a is not None and b is not None:
            xs.append(a)
            ys.append(b)
    return xs, ys


def _windowed(frames: list[float], values: list[float], total: float) -> tuple[list, list]:
    """Mean of ``values`` in ``TRAIN_WINDOWS`` equal windows of frames (empty windows skipped)."""
    if not frames or total <= 0:
        return [], []
    width = total / TRAIN_WINDOWS
    sums = [0.0] * TRAIN_WINDOWS
    counts = [0] * TRAIN_WINDOWS
    for f, v in zip(frames, values, strict=True):
        i = min(int(f / width), TRAIN_WINDOWS - 1)
        sums[i] += v
        counts[i] += 1
    centres = [(i + 0.5) * width for i in range(TRAIN_WINDOWS) if counts[i]]
    means = [sums[i] / counts[i] for i in range(TRAIN_WINDOWS) if counts[i]]
    return centres, means


def _title(run_dir: Path) -> str:
    """``umaze, etgl-model, seed 0`` from the run's config.toml (the folder name without one)."""
    try:
        import tomllib

        config = tomllib.loads((run_dir / "config.toml").read_text())
        return f"{config['env']['name']}, {config['preset']}, seed {config['seed']}"
    except (OSError, KeyError, ValueError):
        return run_dir.name


def plot_success_curve(run_dir: Path, path: Path | None = None) -> Path | None:
    """Draw the run's success curve to ``path`` (default ``run_dir/success_curve.png``).

    Returns the file written, or None when there is nothing to draw or drawing failed; never
    raises, so a finished run is never turned into a failed one by its figure.
    """
    target = Path(path) if path else Path(run_dir) / SUCCESS_CURVE
    try:
        return _draw(Path(run_dir), target)
    except Exception as err:  # a figure is never worth failing a run for; say why it is missing
        print(
            f"warning: the success curve {target} was not drawn ({type(err).__name__}: "
            f"{str(err)[:200]}); the run's numbers are in its metrics.csv.",
            file=sys.stderr,
        )
        return None


def _draw(run_dir: Path, path: Path) -> Path | None:
    metrics = _read_rows(run_dir / "metrics.csv")
    eval_x, eval_y = _series(metrics, "frames", "eval_success")
    if not eval_x:
        return None
    episodes: list[dict[str, str]] = []
    if (run_dir / "episodes.csv").is_file():
        episodes = _read_rows(run_dir / "episodes.csv")
    total = max(eval_x)
    train_x, train_y = _windowed(*_series(episodes, "frames", "success"), total)
    eps_x, eps_y = _series(episodes, "frames", "epsilon")

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4.4), dpi=100)
    FigureCanvasAgg(fig)
    ax: Any = fig.add_subplot()
    ax.plot(eval_x, eval_y, "o-", color="tab:blue", label="eval success (greedy policy)")
    if train_x:
        ax.plot(
            train_x,
            train_y,
            "-",
            color="tab:orange",
            alpha=0.8,
            label="training episodes reaching the goal",
        )
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlim(0, total * 1.02)
    ax.set_xlabel("training frames")
    ax.set_ylabel("success rate")
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    if eps_x:
        step = max(1, len(eps_x) // 400)  # a few hundred points draw the same line
        twin = ax.twinx()
        twin.plot(eps_x[::step], eps_y[::step], "--", color="tab:gray", label="epsilon")
        twin.set_ylim(-0.03, 1.03)
        twin.set_ylabel("epsilon")
        more_h, more_l = twin.get_legend_handles_labels()
        handles, labels = handles + more_h, labels + more_l
    ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, fontsize=8)
    best = max(eval_y)
    ax.set_title(
        f"{_title(run_dir)}: final eval success {eval_y[-1]:.2f}, best {best:.2f}", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(path, format="png")
    return path
