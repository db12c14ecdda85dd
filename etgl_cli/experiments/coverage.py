"""``etgl coverage``: environment coverage per explorer and budget N (thesis Table 5.6, Fig 5.4).

A plan of trials: every explorer x budget x seed, each an ordinary run folder under
``<out>/trials/<id>/``, run by the sweep engine (``run_sweep``), so rerunning the same command
finishes only what is missing. Coverage is read from each trial's final visit grid
(``visits.npy``) with the run's threshold K (``etgl_cli.coverage``), and the coverage curve
from the ``coverage`` column of its ``metrics.csv``.

Explorers: the columns a plugin registers (``catalogue.py``: a preset, the explorer switched
in over it, and reference values to print beside; the built-ins are in
``etgl_plugins/studies/coverage.py`` with the thesis's Table 5.6).

Protocols:

- thesis (default): each trial trains the agent for ``--frames`` (1M, as Table 5.6) with the
  preset's schedule, and coverage is read at the end;
- ``--pure``: exploration alone: epsilon = 1 throughout (``epsilon = decay = floor = 1``),
  no update (``updates_per_episode = 0``, ``warmup = frames``, the explorer acting during
  warm-up), so every action comes from the explorer; minutes instead of hours. The replay
  buffer's capacities shrink to ``PURE_BUFFER_CAPACITY`` transitions (nothing reads them;
  checkpoints stay small), unless ``--set`` gives one. It is not the thesis's protocol (the
  thesis's agent learns and epsilon decays), and the outputs say so.

Both evaluate every ``frames / 10`` (so Fig 5.4's curve has ten points; ``--set
schedule.eval_every=...`` overrides it); ``--pure`` evaluates with one episode, as the policy
is never trained and only the coverage column matters there. Evaluation never changes the
training numbers (its own env and stream).

Statistic: per explorer and budget, the mean over seeds with a 95% percentile bootstrap
confidence interval (``bootstrap_ci``: 10,000 resamples of the seeds, a seeded generator, so
the same data always give the same interval). A catalogue's reference value (the thesis's
Table 5.6 for the built-ins) is shown beside each cell of the envs it covers.
"""

from __future__ import annotations

import csv
import math
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from etgl_cli.errors import UserError, did_you_mean
from etgl_cli.experiments.catalogue import ExplorerChoice, installed
from etgl_cli.experiments.options import (
    DeviceOpt,
    DryRunOpt,
    ExecutorOpt,
    NoLiveOpt,
    PopulationOpt,
    RayAddressOpt,
    SeedsOpt,
    SetOpt,
    WorkersOpt,
)

if TYPE_CHECKING:
    from etgl_cli.config import RunConfig

# --------------------------------------------------------------------------- explorers


def thesis_value(env: str, explorer: str, budget: int) -> float | None:
    """The installed catalogues' reference coverage for this cell, or None where none has one."""
    return installed().reference_value(env, explorer, budget)


DEFAULT_STEP = 5  # ``5..50`` steps by 5, as Table 5.6's rows
# --pure: transitions each replay storage holds (no update reads them; one MuJoCo episode is
# 500 steps, a batch 128).
PURE_BUFFER_CAPACITY = 5_000

# --------------------------------------------------------------------------- parsing

_WHOLE = re.compile(r"[0-9]+")
_BUDGET_HINT = (
    "Write a range such as 5..50 (steps of 5, as Table 5.6), a range with its step such as "
    "5..50:10, or a list such as 5,20,50; every budget is a whole number of at least 1."
)


def _whole(part: str, text: str, what: str = "budget") -> int:
    part = part.strip()
    if not _WHOLE.fullmatch(part):
        shown = f"'{part}'" if part else "an empty part"
        raise UserError(f"--budget '{text}': {shown} is not a whole-number {what}. {_BUDGET_HINT}")
    value = int(part)
    if value < 1:
        raise UserError(f"--budget '{text}': a {what} of {value} is not allowed. {_BUDGET_HINT}")
    return value


MAX_BUDGETS = 200  # budgets of one plan: above this a typo (a missing step) is likelier
PLANNING_FPS = 2_000  # frames/s of a typical trial here, to say what a refused plan would cost


def parse_budgets(text: str, trials_per_budget: int = 1, frames: int | None = None) -> list[int]:
    """``5..50`` -> 5, 10, ..., 50; ``5..50:10`` -> 5, 15, ..., 45; ``5,20,50`` -> [5, 20, 50].

    ``a..b[:step]`` counts from a by step (5 when left out, as Table 5.6's rows) up to b
    (included when a step lands on it); a list is sorted and may not repeat a budget. A
    malformed, reversed, empty or zero range, a zero budget or step, or a non-integer raises
    ``UserError``.
    """
    raw = text.strip()
    if not raw:
        raise UserError(f"--budget is empty. {_BUDGET_HINT}")
    if ".." in raw:
        low_text, _, rest = raw.partition("..")
        high_text, colon, step_text = rest.partition(":")
        low = _whole(low_text, raw)
        high = _whole(high_text, raw)
        step = _whole(step_text, raw, "step") if colon else DEFAULT_STEP
        if low > high:
            raise UserError(
                f"--budget '{raw}' is reversed ({low} > {high}); write {high}..{low}. "
                f"{_BUDGET_HINT}"
            )
        budgets = range(low, high + 1, step)  # sized before anything is built
        hint = f"Give a larger step (e.g. {low}..{high}:{max(step, (high - low) // 10 or 1)})."
        _check_size(raw, len(budgets), trials_per_budget, frames, hint)
        return list(budgets)
    if ":" in raw:
        raise UserError(f"--budget '{raw}': a step (':') needs a range (a..b:step). {_BUDGET_HINT}")
    _check_size(raw, raw.count(",") + 1, trials_per_budget, frames, "List fewer budgets.")
    values = [_whole(part, raw) for part in raw.split(",")]
    repeated = sorted({v for v in values if values.count(v) > 1})
    if repeated:
        raise UserError(
            f"--budget '{raw}' lists {', '.join(map(str, repeated))} more than once; give each "
            "budget once."
        )
    return sorted(values)


def _check_size(raw: str, count: int, per_budget: int, frames: int | None, hint: str) -> None:
    if count <= MAX_BUDGETS:
        return
    from etgl_cli.errors import cut_for_message

    trials = count * per_budget
    cost = (
        f", about {trials * frames / PLANNING_FPS / 3600:,.0f} CPU-hours at "
        f"{PLANNING_FPS:,} frames/s"
        if frames
        else ""
    )
    raise UserError(
        f"--budget '{cut_for_message(raw)}' gives {count:,} budgets, {trials:,} trials{cost}; "
        f"a coverage plan takes at most {MAX_BUDGETS} budgets. {hint}"
    )


def default_explorers() -> str:
    """The explorers run without ``--explorers``: what the installed catalogues name."""
    catalogue = installed()
    return ",".join(catalogue.defaults or list(catalogue.explorers))


def parse_explorers(text: str) -> list[ExplorerChoice]:
    """``et-greedy:env,ez-greedy`` -> their ``ExplorerChoice``; unknown or repeated: UserError."""
    explorers = installed().explorers
    known = ", ".join(explorers) or "none is installed"
    labels = [part.strip() for part in text.split(",")]
    if not any(labels):
        raise UserError(f"--explorers is empty; name one or more of: {known}.")
    chosen: list[ExplorerChoice] = []
    for label in labels:
        if label not in explorers:
            shown = f"'{label}'" if label else "an empty name"
            raise UserError(
                f"--explorers '{text}': {shown} is not an explorer of etgl coverage."
                f"{did_you_mean(label, explorers)} Known: {known} (comma-separated)."
            )
        if explorers[label] in chosen:
            raise UserError(f"--explorers '{text}' names '{label}' twice; name each once.")
        chosen.append(explorers[label])
    return chosen


# --------------------------------------------------------------------------- the plan

# Settings the command decides from its own flags; ``--set`` may not change them.
OWNED_KEYS = {
    "preset": "--explorers",
    "seed": "--seeds",
    "env.name": "--env",
    "explorer.name": "--explorers",
    "explorer.budget": "--budget",
    "schedule.frames": "--frames",
}
PURE_OWNED_KEYS = {
    "explorer.epsilon": "--pure",
    "explorer.decay": "--pure",
    "explorer.floor": "--pure",
    "schedule.warmup": "--pure",
    "schedule.updates_per_episode": "--pure",
    "schedule.update_every": "--pure",
    "schedule.warmup_acting": "--pure",
}


@dataclass(frozen=True)
class CoveragePlan:
    """What ``etgl coverage`` was asked for (also what its outputs say they were made from)."""

    env: str
    budgets: list[int]
    explorers: list[ExplorerChoice]
    frames: int
    seeds: int
    pure: bool
    scale_threshold: bool
    sets: list[str] = field(default_factory=list)

    @property
    def protocol(self) -> str:
        return "pure" if self.pure else "thesis"

    def command(self) -> str:
        """The command line that makes this plan (written into every table and figure)."""
        args = [
            "etgl",
            "coverage",
            "--env",
            self.env,
            "--budget",
            ",".join(map(str, self.budgets)),
            "--explorers",
            ",".join(c.label for c in self.explorers),
            "--frames",
            str(self.frames),
            "--seeds",
            str(self.seeds),
        ]
        if self.pure:
            args.append("--pure")
        if self.scale_threshold:
            args.append("--scale-threshold")
        for item in self.sets:
            args += ["--set", item]
        return shlex.join(args)


def coverage_trial_id(choice: ExplorerChoice, budget: int, seed: int, width: int = 2) -> str:
    """Readable and filesystem-safe (the sweep's ``trial_id``): ``et-greedy-env_N05_s0``."""
    from etgl_cli.experiments.sweep import trial_id

    return trial_id(choice.label, f"N{budget:0{width}d}", f"s{seed}")


def trial_config(
    plan: CoveragePlan, choice: ExplorerChoice, budget: int, seed: int, set_data: dict[str, Any]
) -> RunConfig:
    """The run config of one trial: the explorer's preset, then ``--set``, then the plan."""
    from etgl_cli import config as cfg

    base: dict[str, Any] = {"preset": choice.preset}
    if choice.explorer is not None:
        base["explorer"] = {"name": choice.explorer}
    user_schedule = set_data.get("schedule", {})
    explorer: dict[str, Any] = {"budget": budget}
    schedule: dict[str, Any] = {"frames": plan.frames}
    if "eval_every" not in user_schedule:
        schedule["eval_every"] = max(1, plan.frames // 10)
    if plan.pure:
        explorer.update(epsilon=1.0, decay=1.0, floor=1.0)
        schedule.update(
            warmup=plan.frames, updates_per_episode=0, update_every=None, warmup_acting="explorer"
        )
        if "eval_episodes" not in user_schedule:
            schedule["eval_episodes"] = 1
    flags: dict[str, Any] = {
        "env": {"name": plan.env},
        "seed": seed,
        "explorer": explorer,
        "schedule": schedule,
    }
    if plan.scale_threshold:
        flags["coverage"] = {"scale_threshold": True}
    config = cfg.resolve(file_data=base, set_data=set_data, flag_data=flags)
    if not plan.pure:
        return config
    # No update ever reads the buffer: hold a few episodes, not 5e5 transitions (a 1M-frame
    # checkpoint of 72 MB -> about 1 MB), unless --set chose a capacity.
    user_buffer = set_data.get("buffer", {})
    small = {
        key: PURE_BUFFER_CAPACITY
        for key, value in config.buffer.items()
        if (key == "capacity" or key.endswith("_capacity"))
        and isinstance(value, int)
        and key not in user_buffer
    }
    if not small:
        return config
    flags["buffer"] = small
    return cfg.resolve(file_data=base, set_data=set_data, flag_data=flags)


def parse_sets(sets: list[str], pure: bool) -> dict[str, Any]:
    """``--set`` items as data, refusing the keys the command sets from its own flags."""
    from etgl_cli import config as cfg

    data = cfg.parse_set(sets)
    owned = {**OWNED_KEYS, **(PURE_OWNED_KEYS if pure else {})}
    for key in cfg.flatten(data):
        if key in owned:
            raise UserError(
                f"--set {key}=... cannot be used with etgl coverage: the command sets it "
                f"itself from {owned[key]}; use that flag instead."
            )
    return data


def check_env(config: RunConfig) -> tuple[Any, Any]:
    """The env (built once) and its coverage spec; an env without one is a ``UserError``."""
    from etgl_cli import registry
    from etgl_cli.build import make_env
    from etgl_cli.protocols import HasCoverage

    env = make_env(config)
    base = env.unwrapped
    if not isinstance(base, HasCoverage):
        env.close()
        name = config.env["name"]
        raise UserError(
            f"Environment '{name}' has no coverage_spec (the grid of reachable cells "
            "coverage is measured on), so etgl coverage cannot measure it. Environments with "
            f"one: {', '.join(registry.envs_offering('coverage_spec')) or 'none'}."
        )
    return env, base.coverage_spec()


def build_plan(plan: CoveragePlan) -> list[Any]:
    """Every trial (``TrialSpec``) of the plan; every config resolved and checked first.

    The env is built once (it must have a coverage spec), and one set of components per
    explorer is built and dropped, so a capability an explorer needs and the env lacks (e.g.
    real-time trees on Point-push) stops the command before anything is written.
    """
    from etgl_cli import config as cfg
    from etgl_cli.build import build_components
    from etgl_cli.experiments.sweep import TrialSpec

    set_data = parse_sets(plan.sets, plan.pure)
    first = [trial_config(plan, c, plan.budgets[0], 0, set_data) for c in plan.explorers]
    env, _ = check_env(first[0])
    env.close()
    for config in first:
        comps = build_components(config)
        comps.env.close()
        comps.eval_env.close()
        pure = "" if plan.pure else "give --pure (exploration alone, no update), "
        cfg.refuse_misfit_schedule(config.schedule, "Each trial", pure)
    width = len(str(max(plan.budgets)))
    trials: list[Any] = []
    for choice in plan.explorers:
        for budget in plan.budgets:
            for seed in range(plan.seeds):
                trials.append(
                    TrialSpec(
                        id=coverage_trial_id(choice, budget, seed, width),
                        config=trial_config(plan, choice, budget, seed, set_data),
                        labels={"explorer": choice.label, "budget": budget, "seed": seed},
                    )
                )
    return trials


# --------------------------------------------------------------------------- statistics

BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


def bootstrap_ci(
    samples: Any,
    confidence: float = 0.95,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float, float]:
    """(mean, low, high): the mean and its percentile bootstrap interval.

    Each of ``resamples`` resamples draws len(samples) values with replacement (a generator
    seeded with ``seed``, so the same samples always give the same interval); the interval is
    the (1 - confidence) / 2 and (1 + confidence) / 2 quantiles of the resampled means. One
    sample (or equal samples) gives a zero-width interval.
    """
    import numpy as np

    values = np.asarray(samples, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise ValueError("bootstrap_ci needs at least one sample")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    mean = float(values.mean())
    if values.size == 1:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, values.size, size=(resamples, values.size))
    means = values[picks].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return mean, float(low), float(high)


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


@dataclass
class Cell:
    """One explorer x budget cell of the table: the seeds' coverage and their statistic."""

    values: list[float]
    mean: float
    low: float
    high: float


def summarise(results: list[TrialCoverage]) -> dict[tuple[str, int], Cell]:
    """Mean and 95% bootstrap CI over seeds, per (explorer, budget)."""
    groups: dict[tuple[str, int], list[float]] = {}
    for r in sorted(results, key=lambda r: (r.explorer, r.budget, r.seed)):
        groups.setdefault((r.explorer, r.budget), []).append(r.coverage)
    cells = {}
    for key, values in groups.items():
        mean, low, high = bootstrap_ci(values)
        cells[key] = Cell(values, mean, low, high)
    return cells


# --------------------------------------------------------------------------- reports


@dataclass
class ReportContext:
    """What every table and figure says about how it was made."""

    plan: CoveragePlan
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
        out.append(f"command: {p.command()}")
        return out


def threshold_text(plan: CoveragePlan, config: RunConfig) -> tuple[float, str]:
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
    if len(cell.values) == 1:
        return f"{cell.mean:.2f}"
    return f"{cell.mean:.2f}{sep}[{cell.low:.2f}, {cell.high:.2f}]"


def _thesis_text(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def table_rows(
    plan: CoveragePlan, cells: dict[tuple[str, int], Cell], sep: str = " "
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
    table = Table(
        title=f"etgl coverage: {ctx.plan.env} (Table 5.6 layout)",
        caption="\n".join(ctx.lines()),
        caption_justify="left",
    )
    for i, name in enumerate(header):
        style = "dim" if name == installed().labels.get(ctx.plan.env) else None
        table.add_column(name, justify="right", style=style, no_wrap=i == 0)
    for row in rows:
        table.add_row(*row)
    console.print(table)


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


def _colours(plan: CoveragePlan) -> dict[str, str]:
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
        stats = [cells[(choice.label, b)] for b in budgets]
        colour = colours[choice.label]
        ax.plot(budgets, [s.mean for s in stats], "o-", color=colour, label=choice.label)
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


def heatmap_budget(plan: CoveragePlan, preset_budget: int | None) -> int:
    """The budget of the heat-map: the env's default N if planned, else the middle one."""
    if preset_budget in plan.budgets:
        return int(preset_budget)
    return plan.budgets[(len(plan.budgets) - 1) // 2]


# --------------------------------------------------------------------------- the command


EnvOpt = Annotated[
    str | None,
    typer.Option(
        "--env",
        help="Environment with a coverage_spec (see `etgl envs`; default: the plugins' default).",
    ),
]
BudgetOpt = Annotated[
    str,
    typer.Option(
        "--budget",
        help="Budgets N: a range 5..50 (steps of 5), 5..50:10, or a list 5,20,50.",
    ),
]
ExplorersOpt = Annotated[
    str | None,
    typer.Option(
        "--explorers",
        help="Comma-separated explorers the installed plugins register (the built-ins: "
        "epsilon_t-greedy with each tree model, epsilon_z-greedy); default: the ones they "
        "name for Table 5.6; an unknown name lists them.",
    ),
]
CovFramesOpt = Annotated[
    int, typer.Option("--frames", min=1, help="Training frames per trial (Table 5.6: 1M).")
]
PureOpt = Annotated[
    bool,
    typer.Option(
        "--pure", help="Exploration alone: epsilon = 1 throughout, no learning (minutes)."
    ),
]
ScaleOpt = Annotated[
    bool,
    typer.Option(
        "--scale-threshold",
        help="Scale K by frames / 1e6 (for runs shorter than Table 5.6's 1M frames).",
    ),
]
CovOutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out",
        help="Sweep folder (default runs/coverage-<env>-<plan hash>); rerunning the same "
        "command finishes what is missing.",
    ),
]


def coverage(
    env: EnvOpt = None,
    budget: BudgetOpt = "5..50",
    explorers: ExplorersOpt = None,
    frames: CovFramesOpt = 1_000_000,
    seeds: SeedsOpt = 3,
    pure: PureOpt = False,
    scale_threshold: ScaleOpt = False,
    workers: WorkersOpt = None,
    executor: ExecutorOpt = None,
    ray_address: RayAddressOpt = None,
    no_live: NoLiveOpt = False,
    population: PopulationOpt = 1,
    device: DeviceOpt = "cpu",
    out: CovOutOpt = None,
    set_: SetOpt = None,
    dry_run: DryRunOpt = False,
) -> None:
    """Coverage per explorer and budget N (thesis Table 5.6, Fig 5.4) over a sweep of trials."""
    from etgl_cli import registry
    from etgl_cli.experiments.options import sweep_options

    env = env or registry.default("env")

    options = sweep_options(workers, executor, ray_address, no_live, population, device)
    chosen = parse_explorers(explorers if explorers is not None else default_explorers())
    plan = CoveragePlan(
        env=env,
        budgets=parse_budgets(budget, len(chosen) * seeds, frames),
        explorers=chosen,
        frames=frames,
        seeds=seeds,
        pure=pure,
        scale_threshold=scale_threshold,
        sets=list(set_ or []),
    )
    if dry_run:
        print_dry_run(plan, out, options)
        return
    run_plan(plan, out, options)


def print_dry_run(plan: CoveragePlan, out: Path | None, options: Any) -> None:
    """The plan and its estimated cost: a short probe of each explorer (nothing is written)."""
    from rich.console import Console

    from etgl_cli.experiments.plan import (
        CostEstimate,
        MethodCost,
        planned_workers,
        print_cost,
        probe_fps,
    )
    from etgl_cli.experiments.sweep import default_sweep_dir, trial_dir
    from etgl_cli.runfolder.status import read_status

    console = Console()
    trials = build_plan(plan)  # every check, as a real run makes them
    out = out if out is not None else default_sweep_dir(f"coverage-{plan.env}", trials)
    by_explorer: dict[str, list[Any]] = {}
    for trial in trials:
        by_explorer.setdefault(str(trial.labels["explorer"]), []).append(trial)
    console.print(
        f"coverage plan: {len(trials)} trials ({len(by_explorer)} explorers x "
        f"{len(plan.budgets)} budgets x {plan.seeds} seeds), {plan.frames:,} frames each"
        f"{', --pure' if plan.pure else ''}; sweep folder {out}",
        highlight=False,
        markup=False,
        soft_wrap=True,
    )
    costs = []
    for label, mine in by_explorer.items():
        left = [
            t for t in mine if (read_status(trial_dir(out, t.id)) or {}).get("status") != "finished"
        ]
        console.print(f"probing {label} ...", highlight=False, markup=False)
        fps = probe_fps(left[0].config) if left else 0.0
        costs.append(MethodCost(label, len(left), plan.frames, fps, "probe" if left else "-"))
    print_cost(console, CostEstimate(costs, planned_workers(options)), options)


def run_plan(
    plan: CoveragePlan, out: Path | None = None, options: Any = None, console: Any = None
) -> list[TrialCoverage]:
    """Plan, run (``run_sweep``), read and report; exit 1 if a trial failed (130 if stopped).

    ``out`` defaults to ``runs/coverage-<env>-<plan hash>``: the same command always lands in
    the same folder, so rerunning it finishes only what is missing.
    """
    from rich.console import Console

    from etgl_cli.experiments.sweep import (
        SweepOptions,
        default_sweep_dir,
        report_outcome,
        run_sweep,
        say_step,
    )

    console = console or Console()
    options = options if options is not None else SweepOptions()
    trials = build_plan(plan)  # every check happens here: nothing is written before it
    out = out if out is not None else default_sweep_dir(f"coverage-{plan.env}", trials)
    configs = {t.id: t.config for t in trials}
    env, spec = check_env(trials[0].config)
    try:
        threshold, text = threshold_text(plan, trials[0].config)
        result = run_sweep(
            "coverage",
            trials,
            out,
            options,
            console,
            command=shlex.split(plan.command()),
        )
        say_step(console, "coverage", f"reading {len(result.finished)} trials' visit counts")
        results, unfinished = collect(plan, spec, configs, result.outcomes)
        if results:
            trial_wall = sum(float((o.summary or {}).get("wall_s", 0.0)) for o in result.finished)
            ctx = ReportContext(plan, spec, threshold, text, result.wall_s, trial_wall)
            say_step(console, "coverage", "the tables (bootstrap CIs) and the figures")
            cells = summarise(results)
            write_reports(out, ctx, env, results, cells, unfinished, _preset_budget(trials))
            print_table(console, ctx, cells)
            console.print(
                f"coverage.csv, coverage.md, coverage.png, coverage_curves.png and "
                f"coverage_visits.png written to {out}",
                highlight=False,
            )
    finally:
        env.close()
    code = report_outcome(result, console)
    if code:
        raise typer.Exit(code)
    return results


def _preset_budget(trials: list[Any]) -> int | None:
    """The env's default N of the first explorer's preset (for the heat-map's budget)."""
    from etgl_cli import config as cfg

    first = trials[0].config
    default = cfg.resolve(file_data={"preset": first.preset}, flag_data={"env": first.env})
    value = default.explorer.get("budget")
    return int(value) if isinstance(value, int) else None


def collect(
    plan: CoveragePlan, spec: Any, configs: dict[str, RunConfig], outcomes: list[Any]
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
