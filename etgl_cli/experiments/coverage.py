"""``etgl coverage``: environment coverage per explorer and budget N (thesis Table 5.6, Fig 5.4).

A plan of trials: every explorer x budget x seed, each an ordinary run folder under
``<out>/trials/<id>/``, planned and run through the path every sweep command shares
(``plan.py``: ``CoveragePlan`` is a ``plan.TrialPlan`` whose arms are explorer x budget), so
rerunning the same command finishes only what is missing. What it is asked for (``--budget``
and ``--explorers`` parsed, the ``CoverageRequest`` a plan extends) is ``coverage_request.py``'s;
the results, their statistic and the tables and figures are ``coverage_report.py``'s.

Explorers: the columns a plugin registers (``catalogue.py``: a preset, the explorer switched
in over it, and reference values to print beside; the built-ins are in
``etgl_plugins/studies/coverage.py`` with the thesis's Table 5.6). What the budget N and
``--pure`` set in a trial is the explorer's to declare (``protocols.SweepsBudget``,
``protocols.ExploresPurely``): the core names none of its options.

Protocols:

- thesis (default): each trial trains the agent for ``--frames`` (1M, as Table 5.6) with the
  preset's schedule, and coverage is read at the end;
- ``--pure``: exploration alone: the explorer's pure settings (the built-ins: epsilon = 1
  throughout, ``epsilon = decay = floor = 1``), no update (``updates_per_episode = 0``,
  ``warmup = frames``, the explorer acting during warm-up), so every action comes from the
  explorer; minutes instead of hours. The replay buffer's capacities shrink to
  ``PURE_BUFFER_CAPACITY`` transitions (nothing reads them; checkpoints stay small), unless
  ``--set`` gives one. It is not the thesis's protocol (the thesis's agent learns and epsilon
  decays), and the outputs say so.

Both evaluate every ``frames / 10`` (so Fig 5.4's curve has ten points; ``--set
schedule.eval_every=...`` overrides it); ``--pure`` evaluates with one episode, as the policy
is never trained and only the coverage column matters there. Evaluation never changes the
training numbers (its own env and stream).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar

import typer

from etgl_cli.errors import UserError
from etgl_cli.experiments.catalogue import ExplorerChoice
from etgl_cli.experiments.coverage_request import (
    CoverageRequest,
    default_explorers,
    parse_budgets,
    parse_explorers,
)
from etgl_cli.options import (
    DeviceOpt,
    DryRunOpt,
    ExecutorOpt,
    NoLiveOpt,
    NSeedsOpt,
    PopulationOpt,
    RayAddressOpt,
    SeedsOpt,
    SetOpt,
    WorkersOpt,
    count_option,
)
from etgl_cli.wording import plural

if TYPE_CHECKING:
    from rich.console import Console

    from etgl_cli.config import RunConfig
    from etgl_cli.experiments.methods import Method
    from etgl_cli.experiments.plan import Arm
    from etgl_cli.experiments.sweep_trials import SweepResult, TrialSpec

# --------------------------------------------------------------------------- the plan

# --pure: transitions each replay storage holds (no update reads them; one MuJoCo episode is
# 500 steps, a batch 128).
PURE_BUFFER_CAPACITY = 5_000

# Settings the command decides from its own flags; ``--set`` may not change them (with the
# explorers' own keys for the budget and --pure, as they declare them).
OWNED_KEYS = {
    "preset": "--explorers",
    "seed": "--seeds",
    "env.name": "--env",
    "explorer.name": "--explorers",
    "schedule.frames": "--frames",
}


def pure_schedule(frames: int) -> dict[str, Any]:
    """--pure's schedule: no update, the explorer acting from the first frame."""
    return {
        "warmup": frames,
        "updates_per_episode": 0,
        "update_every": None,
        "warmup_acting": "explorer",
    }


def explorer_class(config: RunConfig) -> Any:
    """The class of ``config``'s explorer (what it declares for a study: ``protocols``)."""
    from etgl_cli import registry

    return registry.get("explorers", str(config.explorer["name"])).obj


def budget_settings(config: RunConfig, budget: int) -> dict[str, Any]:
    """The explorer's settings for budget N (``SweepsBudget``); one without any: UserError."""
    from etgl_cli.protocols import SweepsBudget

    explorer = explorer_class(config)
    if not isinstance(explorer, SweepsBudget):
        raise UserError(
            f"Explorer '{config.explorer['name']}' declares no budget N (a budget_settings "
            "class method, etgl_cli.protocols.SweepsBudget), so etgl coverage cannot sweep "
            "it; give an explorer that declares one, or declare it in the plugin."
        )
    return dict(explorer.budget_settings(budget))


def pure_settings(config: RunConfig) -> dict[str, Any]:
    """The explorer's settings that make it explore at every decision (``ExploresPurely``)."""
    from etgl_cli.protocols import ExploresPurely

    explorer = explorer_class(config)
    return dict(explorer.pure_settings()) if isinstance(explorer, ExploresPurely) else {}


def choice_method(choice: ExplorerChoice) -> Method:
    """A catalogue's column as a plan's method: its preset, its explorer switched in."""
    from etgl_cli.experiments.methods import Method

    data: dict[str, Any] = {"preset": choice.preset}
    if choice.explorer is not None:
        data["explorer"] = {"name": choice.explorer}
    return Method(choice.label, data, choice.description, "etgl coverage")


@dataclass(frozen=True)
class CoveragePlan(CoverageRequest):
    """A ``CoverageRequest`` as a ``plan.TrialPlan`` whose arms are explorer x budget N."""

    kind: ClassVar[str] = "coverage"
    method_label: ClassVar[str] = "explorer"

    def folder_name(self) -> str:
        return f"coverage-{self.env}"

    def owned_keys(self) -> dict[str, str]:
        from etgl_cli import config as cfg

        owned = dict(OWNED_KEYS)
        for choice in self.explorers:
            data = choice_method(choice).data
            config = cfg.resolve(file_data=data, flag_data={"env": {"name": self.env}})
            owned |= {f"explorer.{k}": "--budget" for k in budget_settings(config, 1)}
            if self.pure:
                owned |= {f"explorer.{k}": "--pure" for k in pure_settings(config)}
        if self.pure:
            owned |= {f"schedule.{k}": "--pure" for k in pure_schedule(self.frames)}
        return owned

    def arms(self) -> list[Arm]:
        """Explorer x budget, each budget as wide as the largest (``et-greedy-env_N05``)."""
        from etgl_cli.experiments.plan import Arm

        width = len(str(max(self.budgets)))
        return [
            Arm(method, (c.label, f"N{b:0{width}d}"), {"explorer": c.label, "budget": b}, b)
            for c, method in ((c, choice_method(c)) for c in self.explorers)
            for b in self.budgets
        ]

    def flags(self, seed: int) -> dict[str, Any]:
        flags: dict[str, Any] = {"env": {"name": self.env}, "seed": seed}
        flags["schedule"] = {"frames": self.frames}
        if self.scale_threshold:
            flags["coverage"] = {"scale_threshold": True}
        return flags

    def settings(self, arm: Arm, config: RunConfig, fixed: set[str]) -> dict[str, Any]:
        """The budget N, evaluation every frames / 10; with ``--pure``, the explorer's pure
        settings, no update, one evaluation episode and small replay capacities (nothing
        reads the buffer: a few episodes, not 5e5 transitions; a 1M-frame checkpoint of
        72 MB -> about 1 MB). ``--set`` keeps what it gives."""
        explorer = budget_settings(config, int(arm.point))
        schedule: dict[str, Any] = {}
        if "schedule.eval_every" not in fixed:
            schedule["eval_every"] = max(1, self.frames // 10)
        out: dict[str, Any] = {"explorer": explorer, "schedule": schedule}
        if not self.pure:
            return out
        explorer.update(pure_settings(config))
        schedule.update(pure_schedule(self.frames))
        if "schedule.eval_episodes" not in fixed:
            schedule["eval_episodes"] = 1
        small = {
            key: PURE_BUFFER_CAPACITY
            for key, value in config.buffer.items()
            if (key == "capacity" or key.endswith("_capacity"))
            and isinstance(value, int)
            and f"buffer.{key}" not in fixed
        }
        if small:
            out["buffer"] = small
        return out

    def trial_labels(self, arm: Arm, seed: int) -> dict[str, Any]:
        return {**arm.labels, "seed": seed}

    def check(self, config: RunConfig) -> None:
        env, _ = check_env(config)
        env.close()

    def misfit_hint(self) -> str:
        return "" if self.pure else "give --pure (exploration alone, no update), "

    def print_plan(
        self, console: Console, trials: list[TrialSpec], out: Path, dry_run: bool
    ) -> None:
        """The plan's size and folder (before a dry run's cost; a run's tables say it after)."""
        if not dry_run:
            return
        console.print(
            f"coverage plan: {plural(len(trials), 'trial')} "
            f"({plural(len(self.explorers), 'explorer')} x {plural(len(self.budgets), 'budget')} "
            f"x {plural(self.seeds, 'seed')}), {self.frames:,} frames each"
            f"{', --pure' if self.pure else ''}; sweep folder {out}",
            highlight=False,
            markup=False,
            soft_wrap=True,
        )

    def finish(
        self, out: Path, console: Console, trials: list[TrialSpec], result: SweepResult
    ) -> None:
        write_coverage(self, out, console, trials, result)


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


# --------------------------------------------------------------------------- the command


CoverageEnvOpt = Annotated[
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
    int, count_option("--frames", "Training frames per trial (Table 5.6: 1M).", minimum=1)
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
    env: CoverageEnvOpt = None,
    budget: BudgetOpt = "5..50",
    explorers: ExplorersOpt = None,
    frames: CovFramesOpt = 1_000_000,
    seeds: SeedsOpt = None,
    n_seeds: NSeedsOpt = None,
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
    from etgl_cli.experiments.plan import run_experiment
    from etgl_cli.experiments.sweep import sweep_options
    from etgl_cli.options import sweep_seed_count

    env = env or registry.default("env")
    count = sweep_seed_count(seeds, n_seeds) or 3  # seeds 0..2 unless told otherwise

    options = sweep_options(workers, executor, ray_address, no_live, population, device)
    chosen = parse_explorers(explorers if explorers is not None else default_explorers())
    plan = CoveragePlan(
        env=env,
        budgets=parse_budgets(budget, len(chosen) * count, frames),
        explorers=chosen,
        frames=frames,
        seeds=count,
        pure=pure,
        scale_threshold=scale_threshold,
        sets=list(set_ or []),
    )
    run_experiment(plan, out, options, dry_run=dry_run)


def write_coverage(
    plan: CoveragePlan, out: Path, console: Console, trials: list[TrialSpec], result: SweepResult
) -> None:
    """Read the finished trials' coverage, then write and print the tables and figures."""
    from etgl_cli.experiments.coverage_figures import write_reports
    from etgl_cli.experiments.coverage_report import (
        ReportContext,
        collect,
        print_table,
        summarise,
        threshold_text,
    )
    from etgl_cli.experiments.sweep_progress import say_step

    configs = {t.id: t.config for t in trials}
    env, spec = check_env(trials[0].config)
    try:
        threshold, text = threshold_text(plan, trials[0].config)
        say_step(
            console,
            "coverage",
            f"reading the visit counts of {plural(len(result.finished), 'trial')}",
        )
        results, unfinished = collect(plan, spec, configs, result.outcomes)
        if not results:
            return
        trial_wall = sum(float((o.summary or {}).get("wall_s", 0.0)) for o in result.finished)
        ctx = ReportContext(plan, spec, threshold, text, result.wall_s, trial_wall)
        say_step(console, "coverage", "the tables (bootstrap CIs) and the figures")
        cells = summarise(results)
        write_reports(out, ctx, env, results, cells, unfinished, _preset_budget(plan, trials))
        print_table(console, ctx, cells)
        console.print(
            f"coverage.csv, coverage.md, coverage.png, coverage_curves.png and "
            f"coverage_visits.png written to {out}",
            highlight=False,
        )
    finally:
        env.close()


def _preset_budget(plan: CoveragePlan, trials: list[TrialSpec]) -> int | None:
    """The planned budget N that the first trial's preset sets on the env by default (for
    the heat-map's budget), or None."""
    from etgl_cli import config as cfg
    from etgl_cli.protocols import SweepsBudget

    first = trials[0].config
    default = cfg.resolve(file_data={"preset": first.preset}, flag_data={"env": first.env})
    explorer = explorer_class(default)
    if not isinstance(explorer, SweepsBudget):
        return None
    for budget in plan.budgets:
        wanted = explorer.budget_settings(budget)
        if all(default.explorer.get(key) == value for key, value in wanted.items()):
            return budget
    return None
