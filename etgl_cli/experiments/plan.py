"""The experiment machinery every sweep command shares: the plan of method x seed trials
(its methods and studies are ``methods.py``'s), its printed form and cost, and
``run_experiment``, which runs it and writes the report and figures.

Settings come, later winning, from the method's preset (its per-environment values), the
method's own settings, ``--set`` (every trial) and the command's flags (``--env``, seed,
``--frames``); ``--quick`` rescales the schedule first (``quick.py``).

Every sweep command plans through here: a ``TrialPlan`` (``ExperimentPlan`` for compare and
ablate, ``coverage.CoveragePlan`` for coverage) lists its arms (a method, at one point of the
command's own axis where it has one: coverage's budget N) and says what its flags and its
protocol set; ``build_trials`` resolves and checks every trial the same way for all of them,
and ``run_experiment`` prints, estimates (``--dry-run``), runs and hands the finished sweep
back to the plan for its outputs.
"""

from __future__ import annotations

import os
import shlex
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import typer

from etgl_cli.errors import UserError
from etgl_cli.experiments.methods import METHOD_OWNED, Method
from etgl_cli.options import seeds_args
from etgl_cli.wording import plural

if TYPE_CHECKING:
    from collections.abc import Iterator

    from rich.console import Console

    from etgl_cli.config import RunConfig
    from etgl_cli.experiments.sweep import SweepOptions
    from etgl_cli.experiments.sweep_trials import SweepResult, TrialSpec

PROBE_FRAMES = 3_000  # --dry-run: frames of the probe that measures a method's frames/s
PROBE_WARMUP = 1_000  # ... updates from here on, so the probe's rate includes them
SET_OWNED = {**METHOD_OWNED, "preset": "--methods (or a variant's preset)"}


# --------------------------------------------------------------------------- plans


@dataclass(frozen=True)
class Arm:
    """One column of a plan: a method, at one point of the command's own axis where it has
    one (etgl coverage: an explorer at a budget N). Its trials are this arm x the seeds."""

    method: Method
    id_parts: tuple[str, ...]  # its trials' folder names: <parts>_s<seed> (``trial_id``)
    labels: dict[str, Any] = field(default_factory=dict, hash=False)  # the seed's added
    point: Any = None  # the axis's value (coverage's budget N); None without an axis


class TrialPlan(Protocol):
    """What a sweep command plans (``ExperimentPlan``: compare and ablate;
    ``coverage.CoveragePlan``). ``build_trials`` and ``run_experiment`` take any of them."""

    kind: str  # the command: "compare", "ablate", "coverage"
    env: str
    seeds: int
    frames: int
    sets: list[str]
    method_label: ClassVar[str]  # the label naming a trial's method (cost per method)

    def owned_keys(self) -> dict[str, str]:
        """Keys ``--set`` may not change (the command sets them) -> the flag that does."""
        ...

    def arms(self) -> list[Arm]: ...

    def flags(self, seed: int) -> dict[str, Any]:
        """What the command's flags set in a trial of ``seed`` (over ``--set``)."""
        ...

    def settings(self, arm: Arm, config: RunConfig, fixed: set[str]) -> dict[str, Any]:
        """What the protocol (and the axis's point) change in ``config``, the arm's trial
        as its method, ``--set`` and the flags make it; dotted keys in ``fixed`` (given
        with ``--set``) are the user's."""
        ...

    def trial_labels(self, arm: Arm, seed: int) -> dict[str, Any]: ...

    def check(self, config: RunConfig) -> None:
        """Refuse what the command cannot do, from the first trial's config (``UserError``)."""
        ...

    def misfit_hint(self) -> str:
        """The flag that fits a schedule to fewer frames, for ``refuse_misfit_schedule``."""
        ...

    def command(self) -> list[str]: ...

    def folder_name(self) -> str: ...

    def print_plan(
        self, console: Console, trials: list[TrialSpec], out: Path, dry_run: bool
    ) -> None: ...

    def finish(
        self, out: Path, console: Console, trials: list[TrialSpec], result: SweepResult
    ) -> None:
        """The outputs of a sweep that ran (its tables and figures)."""
        ...


@dataclass
class ExperimentPlan:
    """What ``etgl compare`` / ``etgl ablate`` was asked for (its outputs say it too)."""

    kind: str  # "compare" or "ablate"
    env: str
    methods: list[Method]
    seeds: int
    frames: int
    quick: bool
    sets: list[str] = field(default_factory=list)
    args: list[str] = field(default_factory=list)  # the command's own flags (--methods...)
    study: str | None = None
    method_label: ClassVar[str] = "method"

    @property
    def protocol(self) -> str:
        return "quick" if self.quick else "thesis"

    def command(self) -> list[str]:
        """The command line that makes this plan (recorded in sweep.json and every output)."""
        out = ["etgl", self.kind, "--env", self.env, *self.args]
        out += [*seeds_args(self.seeds), "--frames", str(self.frames)]
        if self.quick:
            out.append("--quick")
        for item in self.sets:
            out += ["--set", item]
        return out

    def folder_name(self) -> str:
        if self.kind == "ablate":
            return f"ablate-{self.study or 'variants'}-{self.env}"
        return f"{self.kind}-{self.env}"

    def owned_keys(self) -> dict[str, str]:
        return SET_OWNED

    def arms(self) -> list[Arm]:
        return [Arm(m, (m.name,), {"method": m.name}) for m in self.methods]

    def flags(self, seed: int) -> dict[str, Any]:
        return {"env": {"name": self.env}, "seed": seed, "schedule": {"frames": self.frames}}

    def settings(self, arm: Arm, config: RunConfig, fixed: set[str]) -> dict[str, Any]:
        """With ``--quick``, the schedule rescaled to the plan's frames (``quick_settings``)."""
        from etgl_cli.experiments.quick import quick_settings

        return quick_settings(config, self.frames, fixed) if self.quick else {}

    def trial_labels(self, arm: Arm, seed: int) -> dict[str, Any]:
        extra = {"study": self.study} if self.study else {}
        return {**arm.labels, "seed": seed, "protocol": self.protocol} | extra

    def check(self, config: RunConfig) -> None:
        pass

    def misfit_hint(self) -> str:
        return "" if self.quick else "give --quick (warm-up and evaluation scaled to --frames), "

    def print_plan(
        self, console: Console, trials: list[TrialSpec], out: Path, dry_run: bool
    ) -> None:
        print_plan(console, self, trials, out)

    def finish(
        self, out: Path, console: Console, trials: list[TrialSpec], result: SweepResult
    ) -> None:
        if result.finished and not result.interrupted:  # stopped: exit now (etgl report later)
            write_outputs(out, console, self.kind)


def parse_sets(
    sets: list[str], command: str, owned: dict[str, str] | None = None
) -> dict[str, Any]:
    """``--set`` items as data, refusing the keys the command sets from its own flags
    (``owned``: key -> flag; default compare's and ablate's)."""
    from etgl_cli import config as cfg

    owned = SET_OWNED if owned is None else owned
    data = cfg.parse_set(sets)
    for key in cfg.flatten(data):
        if key in owned:
            raise UserError(
                f"--set {key}=... cannot be used with etgl {command}: the command sets it "
                f"itself from {owned[key]}; use that instead."
            )
    # ``--set explorer=ez-greedy`` names a strategy: as a table, the protocol's settings
    # merge into it instead of replacing it.
    return {
        k: {"name": v} if k in cfg.SECTIONS and isinstance(v, str) else v for k, v in data.items()
    }


def trial_config(plan: TrialPlan, arm: Arm, seed: int, set_data: dict[str, Any]) -> RunConfig:
    """One trial's config: the arm's method (over its preset), ``--set``, then the plan's
    flags; then what the plan's protocol changes in it (``plan.settings``: ``--quick``'s
    rescaled schedule, coverage's budget), ``--set`` keeping the last word."""
    from etgl_cli import config as cfg

    flags = plan.flags(seed)
    config = cfg.resolve(file_data=arm.method.data, set_data=set_data, flag_data=flags)
    changes = plan.settings(arm, config, set(cfg.flatten(set_data)))
    if not changes:
        return config
    return cfg.resolve(
        file_data=arm.method.data, set_data=cfg.merge(set_data, changes), flag_data=flags
    )


def method_trial_id(method: Method, seed: int) -> str:
    from etgl_cli.experiments.sweep import trial_id

    return trial_id(method.name, f"s{seed}")


@contextmanager
def _about(method: Method, env: str) -> Iterator[None]:
    """A ``UserError`` raised inside names the method and the env it was planned on."""
    try:
        yield
    except UserError as err:
        raise UserError(f"Method '{method.name}' on {env}: {err}") from None


def build_trials(plan: TrialPlan) -> list[TrialSpec]:
    """Every trial of the plan, every config resolved, and each method's components built
    once first (at its first arm), so a mistake (or a capability the env lacks) stops the
    command before anything runs."""
    from etgl_cli import config as cfg
    from etgl_cli.build import build_components
    from etgl_cli.experiments.sweep import trial_id
    from etgl_cli.experiments.sweep_trials import TrialSpec

    set_data = parse_sets(plan.sets, plan.kind, plan.owned_keys())
    arms = plan.arms()
    seen: dict[str, str] = {}
    for arm in arms:
        ident = trial_id(*arm.id_parts, "s0")
        if ident in seen:
            raise UserError(
                f"Methods '{seen[ident]}' and '{arm.method.name}' give their trials the same "
                f"folder name ({ident}); rename one of them."
            )
        seen[ident] = arm.method.name
    first: dict[str, tuple[Method, RunConfig]] = {}
    for arm in arms:
        if arm.method.name not in first:
            with _about(arm.method, plan.env):
                first[arm.method.name] = (arm.method, trial_config(plan, arm, 0, set_data))
    plan.check(next(iter(first.values()))[1])
    for method, config in first.values():
        with _about(method, plan.env):
            comps = build_components(config)
            comps.env.close()
            comps.eval_env.close()
            cfg.refuse_misfit_schedule(config.schedule, "Each trial", plan.misfit_hint())
    return [
        TrialSpec(
            id=trial_id(*arm.id_parts, f"s{seed}"),
            config=trial_config(plan, arm, seed, set_data),
            labels=plan.trial_labels(arm, seed),
        )
        for arm in arms
        for seed in range(plan.seeds)
    ]


# --------------------------------------------------------------------------- printing


def strategies_text(config: RunConfig) -> str:
    """``ddpg / et-greedy:env / gdrb / longest / C=10`` (algorithm, explorer, buffer, returns,
    updates)."""
    from etgl_cli.experiments.runs import strategy_label

    sections = ("algo", "explorer", "buffer", "returns")
    parts = [strategy_label(section, getattr(config, section)) for section in sections]
    if config.relabel.get("name", "none") != "none":
        parts.append(f"+{config.relabel['name']}")
    schedule = config.schedule
    updates = (
        f"1/{schedule.update_every} frames"
        if schedule.update_every
        else f"C={schedule.updates_per_episode}"
    )
    return " / ".join(parts) + f" / {updates}"


def plan_lines(plan: ExperimentPlan, trials: list[TrialSpec]) -> list[str]:
    from etgl_cli.experiments.quick import protocol_text

    first = trials[0].config
    lines = [
        f"protocol: {protocol_text(plan.protocol, plan.frames)}",
        f"frames: {plan.frames:,} per trial; seeds: {plan.seeds} (0..{plan.seeds - 1}); "
        f"warm-up {first.schedule.warmup:,}; evaluation every {first.schedule.eval_every:,} "
        f"frames, {plural(first.schedule.eval_episodes, 'episode')}",
        f"command: {shlex.join(plan.command())}",
    ]
    return lines


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def print_plan(console: Console, plan: ExperimentPlan, trials: list[TrialSpec], out: Path) -> None:
    from rich.table import Table
    from rich.text import Text

    title = f"etgl {plan.kind}"
    if plan.study:
        title += f" --study {plan.study}"
    title += (
        f" on {plan.env}: {_count(len(plan.methods), 'method')} x {_count(plan.seeds, 'seed')}"
        f" = {_count(len(trials), 'trial')}"
    )
    if plan.quick:
        title += " (quick protocol)"
    table = Table(title=title, caption="\n".join(plan_lines(plan, trials)), caption_justify="left")
    for column in (
        "method",
        "base",
        "settings over the base",
        "algorithm / explorer / buffer / returns / C",
    ):
        table.add_column(column, overflow="fold")
    configs = {t.labels["method"]: t.config for t in trials if t.labels["seed"] == 0}
    for method in plan.methods:
        table.add_row(
            Text(method.name, style="bold"),
            Text(method.base),
            Text(method.changes()),
            Text(strategies_text(configs[method.name])),
        )
    console.print(table)
    console.print(f"sweep folder: {out}", highlight=False, markup=False, soft_wrap=True)


# --------------------------------------------------------------------------- cost


@dataclass
class MethodCost:
    method: str
    trials_left: int
    frames: int
    fps: float
    source: str  # how fps was measured: "trials" (finished ones), "probe" or "-"


@dataclass
class CostEstimate:
    methods: list[MethodCost]
    workers: int
    population: int = 1  # --population: a method's trials this many to a process

    @property
    def cpu_s(self) -> float:
        return sum(m.trials_left * m.frames / m.fps for m in self.methods if m.fps > 0)

    @property
    def trials_left(self) -> int:
        return sum(m.trials_left for m in self.methods)

    @property
    def wall_s(self) -> float:
        # Whole processes (a trial, or a population of up to K) run one per worker: never
        # faster than the longest one. A population's own CPU gain is not counted.
        k = self.population
        units = sum(-(-m.trials_left // k) for m in self.methods)
        longest = max(
            (min(k, m.trials_left) * m.frames / m.fps for m in self.methods if m.trials_left),
            default=0.0,
        )
        return max(self.cpu_s / max(1, min(self.workers, units)), longest)


def probe_fps(config: RunConfig) -> float:
    """Frames/s of ``config`` over a ``PROBE_FRAMES`` run in a temporary folder (updates from
    ``PROBE_WARMUP``, epsilon as at the start: for epsilon_t-greedy, the most trees)."""
    import tempfile

    from etgl_cli.trial import Trial

    schedule = config.schedule.model_copy(
        update={
            "frames": PROBE_FRAMES,
            "warmup": min(config.schedule.warmup, PROBE_WARMUP),
            "eval_every": PROBE_FRAMES,
            "eval_episodes": 1,
            "checkpoint_every": 10 * PROBE_FRAMES,
        }
    )
    probe = config.model_copy(update={"schedule": schedule, "tensorboard": False})
    with tempfile.TemporaryDirectory(prefix="etgl-probe-") as tmp:
        result = Trial.start(probe, Path(tmp) / "probe").run()
    return float(result.fps)


def estimate_cost(
    plan: TrialPlan,
    trials: list[TrialSpec],
    out: Path,
    options: SweepOptions,
    console: Console | None = None,
) -> CostEstimate:
    """Trials left x frames / frames/s per method: frames/s from this plan's finished trials
    in ``out`` where there are some, else from a ``PROBE_FRAMES`` probe run."""
    import json

    from etgl_cli.experiments.sweep_trials import trial_dir
    from etgl_cli.runfolder.status import read_status

    by_method: dict[str, list[TrialSpec]] = {}
    for trial in trials:
        by_method.setdefault(str(trial.labels[plan.method_label]), []).append(trial)
    costs = []
    for method, mine in by_method.items():
        rates, left = [], 0
        for spec in mine:
            folder = trial_dir(out, spec.id)
            status = read_status(folder) or {}
            summary_path = folder / "summary.json"
            if status.get("status") == "finished" and summary_path.is_file():
                summary = json.loads(summary_path.read_text())
                if summary.get("fps"):
                    rates.append(float(summary["fps"]))
                continue
            left += 1
        if rates:
            fps = sum(rates) / len(rates)
            source = plural(len(rates), "trial")
        elif left:
            if console is not None:
                console.print(
                    f"probing {method}: {PROBE_FRAMES:,} frames ...",
                    highlight=False,
                    markup=False,
                )
            fps = probe_fps(mine[0].config)
            source = "probe"
        else:
            fps, source = 0.0, "-"
        costs.append(MethodCost(method, left, plan.frames, fps, source))
    return CostEstimate(costs, planned_workers(options), options.population)


def planned_workers(options: SweepOptions) -> int:
    """How many trials the sweep runs at once (Ray's: 1 per task, the cluster decides)."""
    if options.workers is not None:
        return options.workers
    return (os.cpu_count() or 1) if options.executor == "local" else 1


def _hours(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def print_cost(console: Console, estimate: CostEstimate, options: SweepOptions) -> None:
    from rich.table import Table

    table = Table(title="estimated cost (--dry-run: nothing was run or written)")
    table.add_column("method", overflow="fold")
    for column in ("trials left", "frames each", "frames/s", "CPU time", "from"):
        table.add_column(column, justify="left" if column == "from" else "right")
    for m in estimate.methods:
        cpu = m.trials_left * m.frames / m.fps if m.fps > 0 else 0.0
        table.add_row(
            m.method,
            str(m.trials_left),
            f"{m.frames:,}",
            f"{m.fps:,.0f}" if m.fps else "-",
            _hours(cpu),
            m.source,
        )
    console.print(table)
    plural = "s" if estimate.workers != 1 else ""
    where = (
        f"{estimate.workers} worker{plural}"
        if options.executor == "local"
        else "Ray (wall time: CPU time / the cluster's free CPUs)"
    )
    if estimate.population > 1:
        where += (
            f", each method's seeds {estimate.population} to a process (--population; its "
            "stacked updates' CPU saving, 1.0-1.6x measured, not counted)"
        )
    sources = {m.source.split()[-1] for m in estimate.methods}
    how = []
    if "trials" in sources:
        how.append("'N trials': the mean frames/s of this plan's finished trials in the folder")
    if "probe" in sources:
        how.append(
            f"'probe': a {PROBE_FRAMES:,}-frame run of the method's first trial config, updates "
            f"from frame {PROBE_WARMUP:,}, epsilon as at the start (epsilon_t-greedy's trees "
            "cost most there, so ETGL methods cost less later in training)"
        )
    console.print(
        f"total: {_count(estimate.trials_left, 'trial')}, {_hours(estimate.cpu_s)} of CPU time; "
        "about "
        f"{_hours(estimate.wall_s)} of wall time on {where}, one core each (more on a busy "
        f"machine). frames/s from {'; '.join(how) or 'nothing (no trial left)'}.",
        highlight=False,
        markup=False,
        soft_wrap=True,
    )


# --------------------------------------------------------------------------- running


def run_experiment(
    plan: TrialPlan,
    out: Path | None,
    options: SweepOptions,
    console: Console | None = None,
    *,
    dry_run: bool = False,
) -> Path:
    """Plan, print, run (``run_sweep``), then have the plan write its outputs into the sweep
    folder (``plan.finish``: compare's report and figures, coverage's tables); exit 1 if a
    trial failed, 130 or 143 if interrupted (SIGINT, SIGTERM). ``dry_run``: plan, print the
    estimated cost, and return without writing anything. ``out`` defaults to
    ``runs/<folder name>-<plan hash>``: the same command always lands in the same folder, so
    rerunning it finishes what is missing."""
    from rich.console import Console

    from etgl_cli.experiments.sweep import default_sweep_dir, run_sweep
    from etgl_cli.experiments.sweep_progress import report_outcome

    console = console or Console()
    trials = build_trials(plan)  # every check happens here: nothing is written before it
    out = out if out is not None else default_sweep_dir(plan.folder_name(), trials)
    plan.print_plan(console, trials, out, dry_run)
    if dry_run:
        print_cost(console, estimate_cost(plan, trials, out, options, console), options)
        return out
    result = run_sweep(plan.kind, trials, out, options, console, command=plan.command())
    plan.finish(out, console, trials, result)
    code = report_outcome(result, console)
    if code:
        raise typer.Exit(code)
    return out


def write_outputs(out: Path, console: Console, kind: str = "report") -> None:
    """The report (tables) and figures of a sweep folder, written into it; a line as each
    step starts (``kind``: the sweep's, for those lines)."""
    from etgl_cli.experiments.plot import write_figures
    from etgl_cli.experiments.report import build_report, collect_runs, print_report
    from etgl_cli.experiments.stats import BOOTSTRAP_REPS
    from etgl_cli.experiments.sweep_progress import say_step

    say_step(console, kind, "reading the trials' run folders")
    runs = collect_runs([out])
    say_step(
        console,
        kind,
        f"the report: IQM and 95% CIs over {plural(len(runs), 'run')} "
        f"({BOOTSTRAP_REPS:,} bootstrap resamples per statistic)",
    )
    report = build_report(runs, command_dirs=[out])
    written = report.write(out)
    print_report(console, report)
    say_step(console, kind, "drawing the figures (curves, where episodes ended)")
    figures = write_figures(runs, out, command_dirs=[out])
    names = ", ".join(p.name for p in [*written, *figures])
    console.print(f"{names} written to {out}", highlight=False, markup=False, soft_wrap=True)


def resolve_counts(quick: bool, seeds: int | None, frames: int | None) -> tuple[int, int]:
    """Seeds and frames: the flags, else the quick protocol's or the thesis's."""
    from etgl_cli.experiments.quick import QUICK_FRAMES, QUICK_SEEDS, THESIS_FRAMES, THESIS_SEEDS

    if seeds is None:
        seeds = QUICK_SEEDS if quick else THESIS_SEEDS
    if frames is None:
        frames = QUICK_FRAMES if quick else THESIS_FRAMES
    return seeds, frames
