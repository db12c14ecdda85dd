"""``etgl plot DIR...``: the figures of run or sweep folders (thesis Figs 5.2-5.3, 5.5-5.9).

- ``success.<fmt>``: evaluation success rate against training frames, one panel per
  environment (and protocol), one curve per method: the mean with one standard deviation
  shaded (clipped to [0, 1]), as the thesis (``--stat mean``); ``success-iqm.<fmt>``: the
  IQM with its 95% stratified bootstrap CI (``--stat iqm``, ``stats.iqm_intervals`` at every
  evaluation point), so neither statistic overwrites the other;
- ``coverage.<fmt>`` (``coverage-iqm.<fmt>``): the same for the ``coverage`` column (envs
  with a coverage spec);
- ``terminal-<env>.<fmt>`` (Figs 5.7-5.9): where training episodes ended (``final_x``,
  ``final_y`` of ``episodes.csv``) drawn over the maze layout (the env's ``plot_layout``),
  coloured by training progress (frames / planned frames), one panel per method, all of its
  runs pooled; as the thesis, only some episodes are drawn (``--points`` per panel, spread
  evenly over each run's training).

Curves are drawn on the evaluation grid k x eval_every (k = 1, 2, ...): a run's value at a
grid point is its first evaluation at or after it (evaluations land at episode ends). The
x-axis is training frames, or with ``--x env-steps`` every env step (frames + the tree steps
real-time trees walk, which are not frames), and the axis label says which. A curve
uses the finished runs of its method (every run with evaluations, if none finished) and goes
to the end of the longest: past a shorter run's end it is dashed, over the runs that go on,
and the notes say from where. Every run a curve leaves out (unfinished beside finished ones,
or evaluated only before the grid's first point) is named in the notes and on the terminal.
A lone run's method (its preset and every setting it changed) is shortened in the legend: the
settings all of a panel's curves share are written "..." and said once in the notes, and a
label still too long is cut, with its full name in the notes. Titles say the protocol ("quick
protocol" only when every run is a ``--quick`` trial), the notes the frames, seeds, statistic
and the commands. Matplotlib runs on its Agg canvas only (no display).
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from etgl_cli.errors import UserError
from etgl_cli.options import count_option
from etgl_cli.wording import plural

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from etgl_cli.experiments.runs import RunRecord
    from etgl_cli.experiments.stats import Backend

FORMATS = ("png", "svg", "pdf")
STATS = ("mean", "iqm")
MAX_POINTS = 2_000
PALETTE = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
)


# --------------------------------------------------------------------------- data


@dataclass
class Curve:
    """One method's curve in one panel: grid frames, statistic, band, runs used."""

    method: str
    frames: list[int]
    centre: list[float]
    low: list[float]
    high: list[float]
    runs: int
    cut: str | None  # where the curve goes on over fewer runs, if it does
    counts: list[int] = field(default_factory=list)  # runs with a value at each point

    @property
    def full(self) -> int:
        """Points drawn over every run (the rest, past a shorter run's end, over fewer)."""
        return next((i for i, n in enumerate(self.counts) if n < self.runs), len(self.frames))


AXES = {"frames": "training frames", "env-steps": "environment steps (frames + tree steps)"}
METRIC_RANGE = (0.0, 1.0)  # success rates and coverage are shares: a band never leaves them


def _value(run: RunRecord, x: int, metric: str, axis: str = "frames") -> float | None:
    for e in run.evals:
        if e.at_axis(axis) >= x:
            value = e.success if metric == "success" else e.coverage
            if value is not None:
                return value
    return None


def _has_metric(run: RunRecord, metric: str) -> bool:
    return any((e.success if metric == "success" else e.coverage) is not None for e in run.evals)


def curve_runs(
    runs: list[RunRecord], metric: str, axis: str = "frames"
) -> tuple[list[RunRecord], list[tuple[RunRecord, str]]]:
    """The runs a method's curve uses (its finished runs; every run with evaluations if none
    finished, each with a value on the grid k x eval_every), and each run it leaves out, with
    why. Runs that never measured ``metric`` (coverage on an env without a grid) are neither."""
    finished = [r for r in runs if r.finished]
    pool = finished or [r for r in runs if r.evals]
    chosen = {id(r) for r in pool}
    step = max((r.eval_every for r in pool), default=1)
    used: list[RunRecord] = []
    dropped: list[tuple[RunRecord, str]] = []
    for run in runs:
        if not _has_metric(run, metric):
            continue
        if id(run) not in chosen:
            dropped.append((run, f"it is {run.status} and its method has finished runs"))
        elif _value(run, step, metric, axis) is None:
            last = run.evals[-1].at_axis(axis)
            dropped.append(
                (
                    run,
                    f"its evaluations end at {last:,} before the curve's first point, "
                    f"{step:,} (the grid is k x eval_every)",
                )
            )
        else:
            used.append(run)
    return used, dropped


def curve_matrix(
    runs: list[RunRecord], metric: str, axis: str = "frames"
) -> tuple[list[int], Any, str | None]:
    """(grid points, values[run, point], note): the grid k x eval_every on ``axis`` (frames,
    or env steps) up to the end of the longest run; NaN where a run has ended; the note says
    from where the curve goes on over fewer runs."""
    import numpy as np

    if not runs:
        return [], np.zeros((0, 0)), None
    step = max(r.eval_every for r in runs)
    ends = sorted({r.evals[-1].at_axis(axis) if r.evals else 0 for r in runs})
    grid: list[int] = []
    columns: list[list[float]] = []
    for k in range(1, ends[-1] // step + 1):
        values = [_value(r, k * step, metric, axis) for r in runs]
        if all(v is None for v in values):
            break
        grid.append(k * step)
        columns.append([math.nan if v is None else float(v) for v in values])
    matrix = np.array(columns, dtype=np.float64).T if columns else np.zeros((len(runs), 0))
    counts = (~np.isnan(matrix)).sum(axis=0)
    note = None
    if grid and counts.min() < len(runs):
        full = int(np.argmax(counts < len(runs)))
        unit = "frames" if axis == "frames" else "env steps"
        past = f"past {grid[full - 1]:,} {unit}" if full else "from its first point"
        note = (
            f"{past} the curve is dashed: over the runs that go on ({int(counts[-1])} of "
            f"{len(runs)} at its end; runs end between {ends[0]:,} and {ends[-1]:,})"
        )
    return grid, matrix, note


def _blocks(present: Any) -> list[tuple[int, int]]:
    """Runs of columns in which the same runs have a value: [start, stop) each."""
    out: list[tuple[int, int]] = []
    for column in range(present.shape[1]):
        if out and (present[:, column] == present[:, out[-1][0]]).all():
            out[-1] = (out[-1][0], column + 1)
        else:
            out.append((column, column + 1))
    return out


def make_curve(
    method: str,
    runs: list[RunRecord],
    metric: str,
    stat: str,
    reps: int,
    seed: int,
    backend: Backend,
    axis: str = "frames",
) -> Curve | None:
    """The statistic at every grid point over the runs that have a value there (a bootstrap
    per block of points that share those runs); mean +- std is clipped to the metric's range."""
    import numpy as np

    from etgl_cli.experiments.stats import iqm_intervals

    used, _ = curve_runs(runs, metric, axis)
    grid, matrix, note = curve_matrix(used, metric, axis)
    if not grid:
        return None
    present = ~np.isnan(matrix)
    centre: list[float] = []
    low: list[float] = []
    high: list[float] = []
    for start, stop in _blocks(present):
        block = matrix[present[:, start], start:stop]
        if stat == "iqm":
            intervals = iqm_intervals(block, reps=reps, seed=seed, backend=backend)
            centre += [i.point for i in intervals]
            low += [i.low for i in intervals]
            high += [i.high for i in intervals]
        else:
            mean, std = block.mean(axis=0), block.std(axis=0)
            centre += mean.tolist()
            low += np.clip(mean - std, *METRIC_RANGE).tolist()
            high += np.clip(mean + std, *METRIC_RANGE).tolist()
    counts = [int(n) for n in present.sum(axis=0)]
    return Curve(method, grid, centre, low, high, len(used), note, counts)


def not_drawn(
    runs: list[RunRecord], axis: str = "frames", metrics: tuple[str, ...] = ("success", "coverage")
) -> list[str]:
    """Every run a curve of ``metrics`` leaves out, by folder, with why."""
    lines: dict[str, None] = {}
    for metric in metrics:
        for methods in sections(runs).values():
            for method, mine in methods.items():
                for run, why in curve_runs(mine, metric, axis)[1]:
                    lines[f"{method}: {run.run_dir} not drawn in the {metric} curves: {why}"] = None
    return list(lines)


def sections(runs: list[RunRecord]) -> dict[tuple[str, str], dict[str, list[RunRecord]]]:
    """(env, protocol) -> method -> runs, in the order the runs come."""
    out: dict[tuple[str, str], dict[str, list[RunRecord]]] = {}
    for run in runs:
        out.setdefault((run.env, run.protocol), {}).setdefault(run.method, []).append(run)
    return out


def colours(runs: list[RunRecord]) -> dict[str, str]:
    methods = list(dict.fromkeys(r.method for r in runs))
    return {m: PALETTE[i % len(PALETTE)] for i, m in enumerate(methods)}


LABEL_CHARS = 34  # a legend entry of a 6 pt legend that stays inside a 4.6-inch panel


def _method_parts(method: str) -> tuple[str, list[str]]:
    """``preset[a=1,b=[2,3]]`` -> ("preset", ["a=1", "b=[2,3]"]) (a lone run's method)."""
    if not method.endswith("]") or "[" not in method:
        return method, []
    head, body = method[: method.index("[")], method[method.index("[") + 1 : -1]
    parts, depth, current = [], 0, ""
    for char in body:
        depth += {"[": 1, "]": -1}.get(char, 0)
        if char == "," and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += char
    return head, [*parts, current] if current else parts


def short_labels(methods: list[str]) -> tuple[dict[str, str], list[str]]:
    """Legend labels of a panel's methods and the caption lines that give them in full: the
    settings every method shares are written once as "..." (said in the caption), and a
    label still longer than ``LABEL_CHARS`` is cut there."""
    parsed = {m: _method_parts(m) for m in methods}
    lists = [parts for _, parts in parsed.values()]
    shared = set.intersection(*map(set, lists)) if len(lists) > 1 and all(lists) else set()
    labels: dict[str, str] = {}
    caption: list[str] = []
    if shared:
        order = [p for p in lists[0] if p in shared]
        caption.append(f"... in a label: {','.join(order)} (every curve of the panel sets it)")
    for method, (head, parts) in parsed.items():
        rest = [p for p in parts if p not in shared]
        inside = ",".join((["..."] if shared else []) + rest)
        label = f"{head}[{inside}]" if inside else head
        cut = len(label) > LABEL_CHARS
        if cut:
            label = label[: LABEL_CHARS - 2] + "~]"
        while label in labels.values():
            label += "'"
        labels[method] = label
        if cut:
            caption.append(f"{label}: {method}")
    return labels, caption


# --------------------------------------------------------------------------- notes


def source_lines(
    runs: list[RunRecord], statistic: str, command: str, keys: list[tuple[str, str]]
) -> list[str]:
    """Protocol, frames and seeds per panel, the statistic and the commands."""
    from etgl_cli.experiments.quick import protocol_text

    lines = []
    for env, protocol in keys:
        mine = [r for r in runs if (r.env, r.protocol) == (env, protocol)]
        planned = sorted({r.planned_frames for r in mine})
        seeds = sorted({r.seed for r in mine})
        one = planned[0] if len(planned) == 1 else None
        lines.append(
            f"{env}: {protocol_text(protocol, one, [r.config for r in mine])}; frames "
            f"{', '.join(f'{p:,}' for p in planned)}"
            f"; seeds {len(seeds)}"
        )
    lines.append(f"statistic: {statistic}")
    for made in dict.fromkeys(r.command for r in runs if r.command):
        lines.append(f"runs made by: {made}")
    lines.append(f"figure: {command}")
    return lines


def _statistic_text(stat: str, reps: int, seed: int, backend: Backend) -> str:
    from etgl_cli.experiments.stats import backend_text

    if stat == "iqm":
        return (
            f"IQM over runs, shaded 95% stratified bootstrap CI ({reps:,} resamples, seed "
            f"{seed}; {backend_text(backend)})"
        )
    return "mean over runs, shaded one standard deviation (as the thesis), clipped to [0, 1]"


# --------------------------------------------------------------------------- figures


def _figure(width: float, height: float) -> Figure:
    from etgl_cli.plots import agg_figure

    return agg_figure(width, height)


FOOT_LINE_IN = 0.1  # height of one 6 pt footnote line, inches
FOOT_CHARS_PER_IN = 19  # 6 pt monospace characters per inch
TITLE_LINE_IN, TITLE_CHARS_PER_IN = 0.16, 13  # a 9 pt title line: its height, its characters


def _wrap(lines: list[str], width_in: float) -> list[str]:
    """The notes wrapped to the figure's width (continuation lines indented)."""
    width = max(40, int(width_in * FOOT_CHARS_PER_IN))
    out: list[str] = []
    for line in lines:
        out += textwrap.wrap(line, width, subsequent_indent="  ") or [""]
    return out


def _footnote(fig: Figure, lines: list[str]) -> None:
    fig.text(0.01, 0.005, "\n".join(lines), fontsize=6, va="bottom", ha="left", family="monospace")


def _grid(n: int, ncols_max: int) -> tuple[int, int]:
    ncols = min(n, ncols_max)
    return math.ceil(n / ncols), ncols


def curves_figure(
    runs: list[RunRecord],
    metric: str,
    *,
    stat: str = "mean",
    reps: int | None = None,
    seed: int | None = None,
    backend: Backend | None = None,
    command: str = "etgl plot",
    axis: str = "frames",
) -> Figure | None:
    """Success (``metric="success"``) or coverage curves: a panel per (env, protocol) with
    data, a curve per method, against ``axis`` (``AXES``). None when no run has any value."""
    from etgl_cli.experiments.stats import BOOTSTRAP_REPS, BOOTSTRAP_SEED, default_backend

    reps = reps or BOOTSTRAP_REPS
    seed = BOOTSTRAP_SEED if seed is None else seed
    backend = backend or default_backend()
    panels: list[tuple[tuple[str, str], list[Curve]]] = []
    for key, methods in sections(runs).items():
        curves = [
            c
            for m, mine in methods.items()
            if (c := make_curve(m, mine, metric, stat, reps, seed, backend, axis)) is not None
        ]
        if curves:
            panels.append((key, curves))
    if not panels:
        return None
    keys = [key for key, _ in panels]
    labels: dict[tuple[str, str], dict[str, str]] = {}
    captions: list[str] = []
    for key, curves in panels:
        labels[key], caption = short_labels([c.method for c in curves])
        captions += [f"{key[0]}: {line}" for line in caption]
    notes = [
        f"{key[0]}, {labels[key][c.method]}: {c.cut}" for key, cs in panels for c in cs if c.cut
    ]
    notes += not_drawn(runs, axis, (metric,))
    lines = source_lines(runs, _statistic_text(stat, reps, seed, backend), command, keys)
    lines = [*lines, *captions, *notes]
    nrows, ncols = _grid(len(panels), 3)
    width = max(6.5, 4.6 * ncols)
    lines = _wrap(lines, width)
    foot = FOOT_LINE_IN * (len(lines) + 1)
    height = 3.4 * nrows + 1.0 + foot
    fig = _figure(width, height)
    axes = fig.subplots(
        nrows,
        ncols,
        squeeze=False,
        gridspec_kw={"bottom": (foot + 0.55) / height, "top": 1 - 0.55 / height, "hspace": 0.5},
    )
    palette = colours(runs)
    for k, (key, curves) in enumerate(panels):
        ax = axes[k // ncols][k % ncols]
        _draw_panel(ax, key, curves, labels[key], palette, runs)
        ax.set_xlabel(AXES[axis], fontsize=8)
        ax.set_ylabel("success rate" if metric == "success" else "coverage", fontsize=8)
    for k in range(len(panels), nrows * ncols):
        axes[k // ncols][k % ncols].remove()
    what = "evaluation success rate" if metric == "success" else "coverage"
    head = "quick protocol: " if all(r.protocol == "quick" for r in runs) else ""
    shown = "IQM, 95% CI" if stat == "iqm" else "mean +- 1 std"
    fig.suptitle(f"{head}{what} during training ({shown})", fontsize=9)
    _footnote(fig, lines)
    return fig


def _draw_panel(
    ax: Any,
    key: tuple[str, str],
    curves: list[Curve],
    labels: dict[str, str],
    palette: dict[str, str],
    runs: list[RunRecord],
) -> None:
    """One panel's curves: solid over all of a method's runs, dashed past a shorter run's end
    (over the runs that go on), a marker on each point of a curve of few points."""
    from etgl_cli.experiments.quick import protocol_title

    env, protocol = key
    ax.set_label(f"panel:{env}:{protocol}")
    mine = [r for r in runs if (r.env, r.protocol) == key]
    planned = sorted({r.planned_frames for r in mine})
    for c in curves:
        colour, full = palette[c.method], c.full
        marker = "o" if len(c.frames) <= 3 else None
        label = f"{labels[c.method]} ({c.runs})"
        ax.plot(c.frames[:full], c.centre[:full], "-", color=colour, marker=marker, label=label)
        if full < len(c.frames):  # joined to the solid part at its last point
            rest = slice(max(full - 1, 0), None)
            dashed = label if full == 0 else None
            ax.plot(c.frames[rest], c.centre[rest], "--", color=colour, marker=marker, label=dashed)
        ax.fill_between(c.frames, c.low, c.high, color=colour, alpha=0.18, linewidth=0)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlim(left=0, right=1.02 * max(c.frames[-1] for c in curves))
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    title = protocol_title(protocol, planned, [r.config for r in mine])
    ax.set_title(f"{env}: {title}", fontsize=8)
    ax.legend(fontsize=6, loc="best", title="method (runs)", title_fontsize=6)


def _layout_env(run: RunRecord) -> Any:
    from etgl_cli.build import make_env

    try:
        return make_env(run.config)
    except UserError:
        return None


def read_final_positions(run: RunRecord) -> Any:
    """[episodes, 3]: final_x, final_y, training progress (frames / planned frames)."""
    import csv

    import numpy as np

    path = run.run_dir / "episodes.csv"
    if not path.is_file():
        return np.zeros((0, 3))
    rows = []
    with open(path, newline="") as handle:
        for row in csv.DictReader(handle):
            try:
                x, y, f = float(row["final_x"]), float(row["final_y"]), float(row["frames"])
            except (KeyError, TypeError, ValueError):
                continue
            if math.isfinite(x) and math.isfinite(y):
                rows.append((x, y, f / run.planned_frames))
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def _spread(points: Any, count: int) -> Any:
    """``count`` rows spread evenly over ``points`` (all of them if fewer)."""
    import numpy as np

    if len(points) <= count:
        return points
    return points[np.linspace(0, len(points) - 1, count).round().astype(int)]


def terminal_figure(
    env: str,
    protocol: str,
    methods: dict[str, list[RunRecord]],
    *,
    max_points: int = MAX_POINTS,
    command: str = "etgl plot",
) -> Figure:
    """Figs 5.7-5.9: training episodes' final positions over the layout, a panel per method."""
    from etgl_cli.experiments.quick import protocol_title

    runs = [r for mine in methods.values() for r in mine]
    lines = source_lines(
        runs,
        "final position of training episodes (episodes.csv), colour = frames / planned frames;"
        f" at most {max_points:,} episodes per panel, spread evenly over each run",
        command,
        [(env, protocol)],
    )
    labels, caption = short_labels(list(methods))
    lines += caption
    nrows, ncols = _grid(len(methods), 4)
    width = max(6.5, 3.3 * ncols + 1.3)
    lines = _wrap(lines, width)
    planned = sorted({r.planned_frames for r in runs})
    title = textwrap.wrap(
        f"{env}: {protocol_title(protocol, planned, [r.config for r in runs])}: where training "
        "episodes ended (Figs 5.7-5.9)",
        int(width * TITLE_CHARS_PER_IN),
    )
    foot, head = FOOT_LINE_IN * (len(lines) + 1), 0.45 + TITLE_LINE_IN * len(title)
    height = 3.3 * nrows + 0.95 + head + foot
    fig = _figure(width, height)
    axes = fig.subplots(
        nrows,
        ncols,
        squeeze=False,
        gridspec_kw={"bottom": (foot + 0.4) / height, "top": 1 - head / height, "hspace": 0.4},
    )
    layout = _layout_env(runs[0])
    scatter = None
    try:
        for k, (method, mine) in enumerate(methods.items()):
            ax = axes[k // ncols][k % ncols]
            ax.set_label(f"panel:{method}")
            drawn = _terminal_panel(ax, labels[method], mine, layout, max_points, legend=k == 0)
            scatter = drawn if drawn is not None else scatter
    finally:
        if layout is not None:
            layout.close()
    for k in range(len(methods), nrows * ncols):
        axes[k // ncols][k % ncols].remove()
    if scatter is not None:
        panels = [a for a in fig.axes if a.get_label().startswith("panel:")]
        bar = fig.colorbar(scatter, ax=panels, shrink=0.8, pad=0.02)
        bar.set_label("training progress (frames / planned frames)", fontsize=7)
        bar.ax.set_label("colorbar")
    fig.suptitle("\n".join(title), fontsize=9)
    _footnote(fig, lines)
    return fig


def _terminal_panel(
    ax: Any, label: str, runs: list[RunRecord], layout: Any, max_points: int, legend: bool
) -> Any:
    """One method's panel of the terminal figure: the layout (with coordinates, and a legend
    of its start and goal where ``legend``), the runs' final positions; the scatter, if any.
    A panel says in words what it lacks (no layout drawing, no final positions)."""
    import numpy as np

    from etgl_cli.plots import frame_layout

    base = layout.unwrapped if layout is not None else None
    missing = []
    if callable(getattr(base, "plot_layout", None)):
        base.plot_layout(ax)
    else:
        missing.append("no layout drawing (the env has no plot_layout)")
    chunks = [c for c in (read_final_positions(r) for r in runs) if len(c)]
    per_run = max(1, max_points // max(1, len(chunks)))
    total = sum(len(c) for c in chunks)
    shown = [_spread(c, per_run) for c in chunks]
    points = np.concatenate(shown) if shown else np.zeros((0, 3))
    scatter = None
    if len(points):
        points = points[np.argsort(points[:, 2], kind="stable")]  # late episodes on top
        scatter = ax.scatter(
            points[:, 0],
            points[:, 1],
            c=points[:, 2],
            cmap="viridis",
            vmin=0.0,
            vmax=1.0,
            s=6,
            alpha=0.8,
            linewidths=0,
            zorder=3,
            gid="final-positions",
        )
    else:
        missing.append("no training episode with a final position")
    if callable(getattr(base, "coverage_spec", None)):
        x0, x1, y0, y1 = base.coverage_spec().bounds[:4]  # a 3-D grid: seen from above
        ax.set_xlim(x0 - 0.1, x1 + 0.1)
        ax.set_ylim(y0 - 0.1, y1 + 0.1)
    ax.set_aspect("equal")
    frame_layout(ax, legend=legend)
    if missing:
        ax.text(
            0.5,
            0.98,
            "\n".join(missing),
            transform=ax.transAxes,
            ha="center",
            va="top",
            fontsize=6,
            bbox={"facecolor": "white", "alpha": 0.8, "linewidth": 0},
        )
    ax.set_title(
        f"{label}\n{plural(len(runs), 'run')}, {len(points):,} of {total:,} episodes", fontsize=7
    )
    return scatter


def _safe(name: str) -> str:
    from etgl_cli.experiments.sweep import trial_id

    return trial_id(name) or "env"


def curves_name(metric: str, stat: str) -> str:
    """A curves figure's file name, by its statistic: ``success`` (mean +- std, the thesis's
    and the report's), ``success-iqm``; so one statistic never overwrites the other."""
    return metric if stat == "mean" else f"{metric}-{stat}"


def write_figures(
    runs: list[RunRecord],
    out: Path,
    *,
    stat: str = "mean",
    fmt: str = "png",
    reps: int | None = None,
    backend: Backend | None = None,
    max_points: int = MAX_POINTS,
    command_dirs: list[Path] | None = None,
    command_args: list[str] | None = None,
    axis: str = "frames",
) -> list[Path]:
    """Every figure of ``runs`` into ``out``; returns the files written."""
    import shlex

    dirs = command_dirs if command_dirs is not None else sorted({r.run_dir for r in runs})
    command = shlex.join(["etgl", "plot", *map(str, dirs), *(command_args or [])])
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for metric in ("success", "coverage"):
        fig = curves_figure(
            runs, metric, stat=stat, reps=reps, backend=backend, command=command, axis=axis
        )
        if fig is not None:
            path = out / f"{curves_name(metric, stat)}.{fmt}"
            fig.savefig(path, format=fmt)
            written.append(path)
    grouped = sections(runs)
    envs = [env for env, _ in grouped]
    for (env, protocol), methods in grouped.items():
        if not any(read_final_positions(r).size for mine in methods.values() for r in mine):
            continue
        fig = terminal_figure(env, protocol, methods, max_points=max_points, command=command)
        suffix = f"-{protocol}" if envs.count(env) > 1 else ""
        path = out / f"terminal-{_safe(env)}{suffix}.{fmt}"
        fig.savefig(path, format=fmt)
        written.append(path)
    return written


# --------------------------------------------------------------------------- the command

PlotDirsArg = Annotated[
    list[Path],
    typer.Argument(
        help="Run folders, sweep folders, or folders holding them (e.g. runs/).",
        show_default=False,
    ),
]
StatOpt = Annotated[
    str,
    typer.Option(
        "--stat",
        help="mean: mean +- 1 std shaded (the thesis; success.png); iqm: IQM with a 95% CI "
        "band (success-iqm.png).",
    ),
]
FormatOpt = Annotated[str, typer.Option("--format", help="png, svg or pdf.")]
PlotOutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out", help="Where the figures go (default: the folder given, if it is a sweep folder)."
    ),
]
PointsOpt = Annotated[
    int,
    count_option("--points", "Terminal-state figures: episodes drawn per panel.", minimum=1),
]
AxisOpt = Annotated[
    str,
    typer.Option(
        "--x",
        help="The curves' x-axis: frames (stored steps, the thesis's) or env-steps (frames + "
        "the extra env steps real-time trees walk, so etgl-realtime compares fairly with "
        "methods that only interact).",
    ),
]


def _checked_options(stat: str, fmt: str, x: str) -> tuple[str, str]:
    """``--stat``, ``--format`` and ``--x`` checked; the format and axis in lower case."""
    if stat not in STATS:
        raise UserError(f"--stat '{stat}' is not a statistic; use mean (the thesis's) or iqm.")
    fmt = fmt.lower()  # PNG, Png: the same format
    if fmt not in FORMATS:
        raise UserError(f"--format '{fmt}' is not a figure format; use png, svg or pdf.")
    axis = x.lower()
    if axis not in AXES:
        raise UserError(f"--x '{x}' is not an x-axis; use frames or env-steps.")
    return fmt, axis


def plot(
    dirs: PlotDirsArg,
    stat: StatOpt = "mean",
    fmt: FormatOpt = "png",
    out: PlotOutOpt = None,
    points: PointsOpt = MAX_POINTS,
    x: AxisOpt = "frames",
    reps: Annotated[
        int | None,
        count_option("--reps", "--stat iqm: bootstrap resamples (default 2000).", minimum=10),
    ] = None,
    backend: Annotated[
        str | None, typer.Option("--backend", help="--stat iqm: rliable or numpy.")
    ] = None,
) -> None:
    """Figures of runs: success and coverage curves, where episodes ended (Figs 5.7-5.9)."""
    from rich.console import Console

    from etgl_cli.experiments.runs import (
        collect_runs,
        output_folder,
        parse_backend,
        warn_damaged,
    )

    fmt, axis = _checked_options(stat, fmt, x)
    chosen = parse_backend(backend)
    target = output_folder(dirs, out, "plot")
    runs = collect_runs(dirs)
    warn_damaged(runs)
    args = [
        *(["--stat", stat] if stat != "mean" else []),
        *(["--format", fmt] if fmt != "png" else []),
        *(["--x", axis] if axis != "frames" else []),
        *(["--out", str(out)] if out is not None else []),
    ]
    written = write_figures(
        runs,
        target,
        stat=stat,
        fmt=fmt,
        reps=reps,
        backend=chosen,
        max_points=points,
        command_dirs=dirs,
        command_args=args,
        axis=axis,
    )
    console = Console()
    left_out = not_drawn(runs, axis)
    for line in left_out:
        console.print(f"note: {line}", highlight=False, markup=False, soft_wrap=True)
    if not written:
        why = "every run is left out (above)" if left_out else "no run has an evaluation yet"
        console.print(f"nothing to draw: {why}", highlight=False)
        return
    console.print(
        f"{', '.join(p.name for p in written)} written to {target}", highlight=False, markup=False
    )
