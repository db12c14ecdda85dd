"""The curves ``etgl plot`` draws, read from runs: per (env, protocol) panel and method, the
statistic at every point of the evaluation grid over the runs that reach it, which runs a
curve uses and leaves out (and why), and the legend's labels; ``plot.py`` draws them.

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
label still too long is cut, with its full name in the notes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from etgl_cli.experiments.runs import RunRecord
    from etgl_cli.experiments.stats import Backend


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
