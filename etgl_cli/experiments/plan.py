"""The experiment machinery every sweep command shares: the plan of method x seed trials
(its methods and studies are ``methods.py``'s), its printed form, and ``run_experiment``,
which runs it (or with ``--dry-run`` prints its cost, ``cost.py``'s) and writes the report and
figures.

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

import shlex
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import typer

from etgl_cli.errors import UserError
from etgl_cli.experiments.cost import estimate_cost, print_cost
from etgl_cli.experiments.methods import METHOD_OWNED, Method
from etgl_cli.options import seeds_args
from etgl_cli.wording import WholeLine, plural, print_whole, table_notes

if TYPE_CHECKING:
    from collections.abc import Iterator

    from rich.console import Console

    from etgl_cli.config import RunConfig
    from etgl_cli.experiments.sweep import SweepOptions
    from etgl_cli.experiments.sweep_trials import SweepResult, TrialSpec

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
        from etgl_cli.experiments.quick import QUICK_FIX

        return "" if self.quick else QUICK_FIX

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
        WholeLine(f"command: {shlex.join(plan.command())}"),
    ]
    return lines


def print_plan(console: Console, plan: ExperimentPlan, trials: list[TrialSpec], out: Path) -> None:
    from rich.table import Table
    from rich.text import Text

    title = f"etgl {plan.kind}"
    if plan.study:
        title += f" --study {plan.study}"
    title += (
        f" on {plan.env}: {plural(len(plan.methods), 'method')} x {plural(plan.seeds, 'seed')}"
        f" = {plural(len(trials), 'trial')}"
    )
    if plan.quick:
        title += " (quick protocol)"
    caption, commands = table_notes(plan_lines(plan, trials))
    table = Table(title=title, caption=caption, caption_justify="left")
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
    print_whole(console, commands)
    console.print(f"sweep folder: {out}", highlight=False, markup=False, soft_wrap=True)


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
        estimate = estimate_cost(trials, plan.method_label, plan.frames, out, options, console)
        print_cost(console, estimate, options)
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
    from etgl_cli.experiments.report import print_report, write_report
    from etgl_cli.experiments.report_stats import build_report
    from etgl_cli.experiments.runs import collect_runs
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
    written = write_report(report, out)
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
