"""``etgl coverage``'s figures: coverage per budget with its intervals (coverage.png), the
coverage curves over frames (coverage_curves.png) and the visit heat-maps at one budget
(coverage_visits.png), each with a footnote saying how it was made; and ``write_reports``, the
whole set of a coverage sweep's files (the tables are ``coverage_report``'s)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from etgl_cli.experiments.coverage_report import (
    ReportContext,
    TrialCoverage,
    bootstrap_ci,
    thesis_value,
    write_csv,
    write_markdown,
)

if TYPE_CHECKING:
    from etgl_cli.experiments.coverage_request import CoverageRequest
    from etgl_cli.experiments.report_stats import Cell


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _footnote(fig: Any, ctx: ReportContext) -> None:
    fig.text(
        0.01,
        0.005,
        "\n".join(ctx.lines()),
        fontsize=6.5,
        va="bottom",
        ha="left",
        family="monospace",
        wrap=True,
    )


def _colours(plan: CoverageRequest) -> dict[str, str]:
    palette = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"]
    return {c.label: palette[i % len(palette)] for i, c in enumerate(plan.explorers)}


def plot_budgets(path: Path, ctx: ReportContext, cells: dict[tuple[str, int], Cell]) -> None:
    """coverage.png: coverage vs budget N per explorer, CI bands, thesis values dashed."""
    fig = _figure(7.5, 6.2)
    ax = fig.add_axes((0.1, 0.36, 0.86, 0.56))
    colours = _colours(ctx.plan)
    for choice in ctx.plan.explorers:
        budgets = [b for b in ctx.plan.budgets if (choice.label, b) in cells]
        if not budgets:
            continue
        stats = [cells[(choice.label, b)].interval for b in budgets]
        colour = colours[choice.label]
        ax.plot(budgets, [s.point for s in stats], "o-", color=colour, label=choice.label)
        ax.fill_between(
            budgets, [s.low for s in stats], [s.high for s in stats], color=colour, alpha=0.2
        )
        thesis = [(b, thesis_value(ctx.plan.env, choice.label, b)) for b in ctx.plan.budgets]
        thesis = [(b, v) for b, v in thesis if v is not None]
        if thesis:
            ax.plot(
                *zip(*thesis, strict=True),
                "x--",
                color=colour,
                alpha=0.7,
                label=f"{choice.label} (thesis)",
            )
    ax.set_xlabel("budget N")
    ax.set_ylabel("coverage")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xticks(ctx.plan.budgets)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(
        f"{ctx.plan.env}: coverage vs budget (mean, 95% bootstrap CI over seeds)", fontsize=9
    )
    _footnote(fig, ctx)
    fig.savefig(path, format="png")


def plot_curves(path: Path, ctx: ReportContext, results: list[TrialCoverage]) -> None:
    """coverage_curves.png: coverage vs frames per explorer, one panel per budget (Fig 5.4)."""
    import numpy as np

    budgets = ctx.plan.budgets
    ncols = min(len(budgets), 5)
    nrows = math.ceil(len(budgets) / ncols)
    height = 2.6 * nrows + 2.2  # 1.6 in of footnote and axis label below the panels
    fig = _figure(max(8.0, 3.0 * ncols + 0.6), height)
    colours = _colours(ctx.plan)
    axes = fig.subplots(
        nrows,
        ncols,
        squeeze=False,
        sharey=True,
        gridspec_kw={"bottom": 1.9 / height, "top": 1 - 0.5 / height, "hspace": 0.45},
    )
    for k, budget in enumerate(budgets):
        ax = axes[k // ncols][k % ncols]
        for choice in ctx.plan.explorers:
            curves = [
                r.curve
                for r in results
                if r.explorer == choice.label and r.budget == budget and r.curve
            ]
            if not curves:
                continue
            points = min(len(c) for c in curves)  # evaluation k of every seed
            frames = np.array([[c[i][0] for i in range(points)] for c in curves]).mean(axis=0)
            stats = [bootstrap_ci([c[i][1] for c in curves]) for i in range(points)]
            colour = colours[choice.label]
            ax.plot(frames, [s[0] for s in stats], "-", color=colour, label=choice.label)
            ax.fill_between(
                frames, [s[1] for s in stats], [s[2] for s in stats], color=colour, alpha=0.2
            )
        ax.set_title(f"N = {budget}", fontsize=8)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("frames", fontsize=7)
        if k % ncols == 0:
            ax.set_ylabel("coverage", fontsize=8)
    for k in range(len(budgets), nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    axes[0][0].legend(fontsize=6, loc="lower right")
    fig.suptitle(f"{ctx.plan.env}: coverage during training (Fig 5.4), mean and 95% CI", fontsize=9)
    _footnote(fig, ctx)
    fig.savefig(path, format="png")


def plot_visits(
    path: Path, ctx: ReportContext, env: Any, results: list[TrialCoverage], budget: int
) -> None:
    """A visit heat-map over the maze layout per explorer at one budget (mean over seeds).

    Colour: log10(1 + mean visits per cell); a dot marks a cell whose mean count reaches K.
    A 3-D grid is seen from above: each (x, y) column sums its cells' visits, and its dot
    marks a column with a cell at K.
    """
    import numpy as np
    from matplotlib.colors import Normalize

    spec = ctx.spec
    x0, x1, y0, y1 = spec.bounds[:4]
    free = spec.free if spec.dims == 2 else spec.free.any(axis=2)
    explorers = ctx.plan.explorers
    fig = _figure(4.0 * len(explorers) + 0.8, 5.6)
    axes = fig.subplots(1, len(explorers), squeeze=False, gridspec_kw={"bottom": 0.3, "top": 0.88})[
        0
    ]
    grids = {}
    for choice in explorers:
        mine = [r.visits for r in results if r.explorer == choice.label and r.budget == budget]
        if mine:
            grids[choice.label] = np.mean(mine, axis=0)
    reached = {label: (grid >= ctx.threshold) & spec.free for label, grid in grids.items()}
    if spec.dims == 3:
        reached = {label: cells.any(axis=2) for label, cells in reached.items()}
        grids = {label: grid.sum(axis=2) for label, grid in grids.items()}
    top = max((float(np.log10(1 + g.max())) for g in grids.values()), default=1.0) or 1.0
    norm = Normalize(0.0, top)
    image = None
    for ax, choice in zip(axes, explorers, strict=True):
        grid = grids.get(choice.label)
        if grid is not None:
            shown = np.ma.masked_where(~free.T, np.log10(1 + grid.T))
            image = ax.imshow(
                shown,
                origin="lower",
                extent=(x0, x1, y0, y1),
                cmap="viridis",
                norm=norm,
                interpolation="nearest",
                zorder=0,
            )
            ii, jj = np.nonzero(reached[choice.label])
            ax.plot(
                x0 + (ii + 0.5) * spec.cell,
                y0 + (jj + 0.5) * spec.cell,
                ".",
                color="white",
                markersize=2,
                zorder=1,
            )
        draw_layout = getattr(env.unwrapped, "plot_layout", None)
        if callable(draw_layout):  # optional: the heat map stands without the walls
            draw_layout(ax)
        ax.set_xlim(x0 - 0.1, x1 + 0.1)
        ax.set_ylim(y0 - 0.1, y1 + 0.1)
        seeds = sum(1 for r in results if r.explorer == choice.label and r.budget == budget)
        cell = [r.coverage for r in results if r.explorer == choice.label and r.budget == budget]
        cov = f"coverage {np.mean(cell):.2f}" if cell else "no finished trial"
        noun = "seed" if seeds == 1 else "seeds"
        ax.set_title(f"{choice.label}, N = {budget}\n{cov} ({seeds} {noun})", fontsize=8)
    if image is not None:
        bar = fig.colorbar(image, ax=list(axes), shrink=0.8, pad=0.02)
        unit = "cell" if spec.dims == 2 else "(x, y) column"
        bar.set_label(f"log10(1 + mean visits per {unit}); dots: >= K", fontsize=7)
    fig.suptitle(f"{ctx.plan.env}: where the visits pile up", fontsize=9)
    _footnote(fig, ctx)
    fig.savefig(path, format="png")


def heatmap_budget(plan: CoverageRequest, preset_budget: int | None) -> int:
    """The budget of the heat-map: the env's default N if planned, else the middle one."""
    if preset_budget in plan.budgets:
        return int(preset_budget)
    return plan.budgets[(len(plan.budgets) - 1) // 2]


def write_reports(
    out: Path,
    ctx: ReportContext,
    env: Any,
    results: list[TrialCoverage],
    cells: dict[tuple[str, int], Cell],
    failed: list[str],
    preset_budget: int | None,
) -> None:
    """coverage.csv, coverage.md, coverage.png, coverage_curves.png, coverage_visits.png."""
    write_csv(out / "coverage.csv", ctx.plan.env, results)
    write_markdown(out / "coverage.md", ctx, cells, failed)
    plot_budgets(out / "coverage.png", ctx, cells)
    plot_curves(out / "coverage_curves.png", ctx, results)
    plot_visits(
        out / "coverage_visits.png", ctx, env, results, heatmap_budget(ctx.plan, preset_budget)
    )
