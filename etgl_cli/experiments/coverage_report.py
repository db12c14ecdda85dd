"""``etgl coverage``'s results: each finished trial's coverage read from its run folder, the
statistic per explorer and budget, and the tables and figures (coverage.csv, coverage.md,
coverage.png, coverage_curves.png, coverage_visits.png) that say how they were made.

Coverage is read from each trial's final visit grid (``visits.npy``) with the run's threshold K
(``etgl_cli.coverage``), and the coverage curve from the ``coverage`` column of its
``metrics.csv``. Statistic: per explorer and budget, the mean over seeds with a 95% percentile
bootstrap confidence interval (``bootstrap_ci``: ``stats.mean_intervals``, 10,000 resamples of
the seeds from a seeded generator, so the same data always give the same interval). A
catalogue's reference value (the thesis's Table 5.6 for the built-ins) is shown beside each
cell of the envs it covers.
"""

from __future__ import annotations

import csv
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from etgl_cli.experiments.catalogue import installed
from etgl_cli.wording import WholeLine, print_whole, table_notes

if TYPE_CHECKING:
    from etgl_cli.config import RunConfig
    from etgl_cli.experiments.coverage_request import CoverageRequest
    from etgl_cli.experiments.report_stats import Cell


def thesis_value(env: str, explorer: str, budget: int) -> float | None:
    """The installed catalogues' reference coverage for this cell, or None where none has one."""
    return installed().reference_value(env, explorer, budget)


# --------------------------------------------------------------------------- statistics

BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


def bootstrap_ci(samples: Any, confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the mean over seeds and its 95% percentile bootstrap interval
    (``stats.mean_intervals``: ``BOOTSTRAP_RESAMPLES`` resamples from a generator seeded
    ``BOOTSTRAP_SEED``, so the same samples always give the same interval)."""
    from etgl_cli.experiments.stats import mean_intervals

    interval = mean_intervals(
        samples, reps=BOOTSTRAP_RESAMPLES, seed=BOOTSTRAP_SEED, confidence=confidence
    )[0]
    return interval.point, interval.low, interval.high


# --------------------------------------------------------------------------- results


@dataclass
class TrialCoverage:
    """One finished trial's coverage (one row of ``coverage.csv``) and its data."""

    explorer: str
    budget: int
    seed: int
    frames: int
    threshold: float
    coverage: float
    visits: Any  # float64 [nx, ny]
    curve: list[tuple[int, float]]  # (frames, coverage) at each evaluation


CSV_COLUMNS = ("env", "explorer", "budget", "seed", "frames", "K", "coverage")


def read_curve(metrics_csv: Path) -> list[tuple[int, float]]:
    """(frames, coverage) of every evaluation row of a run's ``metrics.csv``."""
    if not metrics_csv.is_file():
        return []
    with open(metrics_csv, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return [
        (int(float(row["frames"])), float(row["coverage"]))
        for row in rows
        if row.get("coverage") not in (None, "")
    ]


def trial_coverage(
    env_name: str,
    free: Any,
    labels: dict[str, Any],
    config: RunConfig,
    run_dir: Path,
    summary: dict[str, Any],
) -> TrialCoverage:
    """One finished trial's coverage from its run folder: ``visits.npy`` read with the run's
    K over the ``free`` cells, and the curve from ``metrics.csv``."""
    import numpy as np

    from etgl_cli.coverage import coverage_of, effective_threshold

    visits_path = run_dir / "visits.npy"
    if not visits_path.is_file():
        raise FileNotFoundError(f"{visits_path} is missing: the trial kept no visit grid")
    visits = np.load(visits_path)
    threshold = effective_threshold(config, env_name, config.schedule.frames)
    return TrialCoverage(
        explorer=str(labels["explorer"]),
        budget=int(labels["budget"]),
        seed=int(labels["seed"]),
        frames=int(summary.get("frames", config.schedule.frames)),
        threshold=threshold,
        coverage=coverage_of(visits, free, threshold),
        visits=visits,
        curve=read_curve(run_dir / "metrics.csv"),
    )


def summarise(results: list[TrialCoverage]) -> dict[tuple[str, int], Cell]:
    """Mean and 95% bootstrap CI over seeds, per (explorer, budget): a report ``Cell``
    whose interval's point is the mean."""
    from etgl_cli.experiments.report_stats import Cell
    from etgl_cli.experiments.stats import Interval

    groups: dict[tuple[str, int], list[float]] = {}
    for r in sorted(results, key=lambda r: (r.explorer, r.budget, r.seed)):
        groups.setdefault((r.explorer, r.budget), []).append(r.coverage)
    cells = {}
    for key, values in groups.items():
        mean, low, high = bootstrap_ci(values)
        cells[key] = Cell(values, len(values), Interval(mean, low, high), mean)
    return cells


# --------------------------------------------------------------------------- reports


@dataclass
class ReportContext:
    """What every table and figure says about how it was made."""

    plan: CoverageRequest
    spec: Any  # CoverageSpec
    threshold: float
    threshold_text: str
    wall_s: float | None = None  # this invocation of the sweep
    trial_wall_s: float | None = None  # the trials' own wall times, summed

    def lines(self) -> list[str]:
        p = self.plan
        if p.pure:
            protocol = (
                "pure exploration (--pure): epsilon = 1 throughout, no updates; not the thesis's "
                "protocol (its agent learns while epsilon decays)"
            )
        else:
            protocol = "thesis: each explorer's ETGL agent trains, coverage read at the end"
        reachable = int(self.spec.free.sum())
        out = [
            f"protocol: {protocol}",
            f"frames: {p.frames:,} per trial; seeds: {p.seeds} (0..{p.seeds - 1})",
            f"threshold: {self.threshold_text}; cells: "
            f"{' x '.join([f'{self.spec.cell:g}'] * self.spec.dims)}, {reachable} reachable",
            "statistic: mean over seeds, 95% percentile bootstrap CI "
            f"({BOOTSTRAP_RESAMPLES:,} resamples, seed {BOOTSTRAP_SEED})",
        ]
        if p.env in installed().reference:
            out.append(f"reference values: {installed().sources[p.env]}")
        if self.wall_s is not None or self.trial_wall_s is not None:
            parts = []
            if self.trial_wall_s is not None:
                parts.append(f"{self.trial_wall_s:,.0f} s summed over the trials")
            if self.wall_s is not None:
                parts.append(f"{self.wall_s:,.0f} s for this invocation of the sweep")
            out.append(f"wall time: {'; '.join(parts)}")
        out.append(WholeLine(f"command: {shlex.join(p.command())}"))
        return out


def threshold_text(plan: CoverageRequest, config: RunConfig) -> tuple[float, str]:
    """K of the plan's trials and how it was chosen (every trial shares it)."""
    from etgl_cli.coverage import (
        REFERENCE_FRAMES,
        effective_threshold,
        env_threshold,
        env_threshold_origin,
    )

    value = effective_threshold(config, plan.env, plan.frames)
    if config.coverage.threshold is not None:
        origin = f"{config.coverage.threshold:g} (coverage.threshold)"
    else:
        origin = f"{env_threshold(plan.env)} ({env_threshold_origin(plan.env)})"
    if config.coverage.scale_threshold:
        return value, (
            f"K = {origin} x frames / {REFERENCE_FRAMES:,} = {value:g} (scaled threshold)"
        )
    return value, f"K = {origin}"


def _cell_text(cell: Cell | None, sep: str = " ") -> str:
    if cell is None:
        return "-"
    i = cell.interval
    assert i is not None  # every cell of the table holds a seed's coverage
    if len(cell.values) == 1:
        return f"{i.point:.2f}"
    return f"{i.point:.2f}{sep}[{i.low:.2f}, {i.high:.2f}]"


def _thesis_text(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def table_rows(
    plan: CoverageRequest, cells: dict[tuple[str, int], Cell], sep: str = " "
) -> tuple[list[str], list[list[str]]]:
    """Header and rows laid out as Table 5.6: budget rows, per explorer ours (and thesis)."""
    with_thesis = plan.env in installed().reference
    header = ["budget N"]
    statistic = "mean [95% CI]" if plan.seeds > 1 else "1 seed"
    for choice in plan.explorers:
        header.append(f"{choice.label}{sep}{statistic}")
        if with_thesis:
            header.append(installed().labels[plan.env])
    rows = []
    for budget in plan.budgets:
        row = [str(budget)]
        for choice in plan.explorers:
            row.append(_cell_text(cells.get((choice.label, budget)), sep))
            if with_thesis:
                row.append(_thesis_text(thesis_value(plan.env, choice.label, budget)))
        rows.append(row)
    return header, rows


def write_csv(path: Path, env: str, results: list[TrialCoverage]) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for r in sorted(results, key=lambda r: (r.explorer, r.budget, r.seed)):
            writer.writerow(
                [
                    env,
                    r.explorer,
                    r.budget,
                    r.seed,
                    r.frames,
                    f"{r.threshold:g}",
                    f"{r.coverage:.6f}",
                ]
            )


def write_markdown(
    path: Path, ctx: ReportContext, cells: dict[tuple[str, int], Cell], failed: list[str]
) -> None:
    header, rows = table_rows(ctx.plan, cells)
    lines = [
        f"# Coverage on {ctx.plan.env} (thesis Table 5.6 layout)",
        "",
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---:" for _ in header) + " |",
        *("| " + " | ".join(row) + " |" for row in rows),
        "",
        *(f"- {line}" for line in ctx.lines()),
    ]
    if failed:
        lines.append(f"- trials not finished (not in the table): {', '.join(failed)}")
    path.write_text("\n".join(lines) + "\n")


def print_table(console: Any, ctx: ReportContext, cells: dict[tuple[str, int], Cell]) -> None:
    from rich.table import Table

    header, rows = table_rows(ctx.plan, cells, sep="\n")
    caption, commands = table_notes(ctx.lines())
    table = Table(
        title=f"etgl coverage: {ctx.plan.env} (Table 5.6 layout)",
        caption=caption,
        caption_justify="left",
    )
    for i, name in enumerate(header):
        style = "dim" if name == installed().labels.get(ctx.plan.env) else None
        table.add_column(name, justify="right", style=style, no_wrap=i == 0)
    for row in rows:
        table.add_row(*row)
    console.print(table)
    print_whole(console, commands)


def collect(
    plan: CoverageRequest, spec: Any, configs: dict[str, RunConfig], outcomes: list[Any]
) -> tuple[list[TrialCoverage], list[str]]:
    """Each finished trial's coverage; the ids of the trials that did not finish."""
    results: list[TrialCoverage] = []
    unfinished: list[str] = []
    for outcome in outcomes:
        if outcome.status != "finished":
            unfinished.append(outcome.id)
            continue
        run_dir, summary = Path(outcome.run_dir), outcome.summary or {}
        results.append(
            trial_coverage(
                plan.env, spec.free, outcome.labels, configs[outcome.id], run_dir, summary
            )
        )
    return results, unfinished
