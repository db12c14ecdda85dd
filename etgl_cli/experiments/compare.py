"""``etgl compare``: methods side by side on one environment (thesis Figs 5.2-5.3), and the
machinery ``etgl ablate`` shares.

A method is a config: a preset (``etgl-model``, ``ddpg-her``, ``sac``...), a built-in ablation
variant (``ddpg+gdrb``, ``etgl-without-longest``...: ``etgl ablate``), or an entry of a
variants file (``--variants FILE``: TOML, YAML or JSON, one table per method, its keys config
settings over a base preset)::

    ["etgl-n40"]                      # a method: settings over a preset
    preset = "etgl-model"             # the base (default etgl-model)
    description = "ETGL, N = 40"      # optional, shown in the plan
    explorer.budget = 40              # any config setting (dotted keys or tables)

    ["ddpg+her+longest"]
    preset = "ddpg-her"
    returns = { name = "longest" }

The plan is every method x seed (``0..seeds-1``), each an ordinary run folder of a sweep
(``sweep.run_sweep``: rerunning the same command finishes only what is missing). Settings come,
later winning, from the method's preset (its per-environment values of Tables 5.1-5.3), the
method's own settings, ``--set`` (every trial) and the command's flags (``--env``, seed,
``--frames``); ``--quick`` rescales the schedule first (``quick.py``). The plan is printed
before anything runs; ``--dry-run`` prints it with its estimated cost and exits. When the
trials finish, the report (``report.py``: IQM, CIs, probability of improvement) and the
figures (``plot.py``) are written into the sweep folder.

Protocols: the thesis's by default (the presets' 6M frames, 10 seeds, an evaluation every 1e5
frames); ``--quick`` the reduced one of ``quick.py``; ``--frames`` alone keeps the thesis's
settings at fewer frames (and every output says so).
"""

from __future__ import annotations

from typing import Annotated

import typer

from etgl_cli.experiments.methods import load_variants, parse_methods
from etgl_cli.experiments.plan import ExperimentPlan, resolve_counts, run_experiment
from etgl_cli.options import (
    DeviceOpt,
    DryRunOpt,
    ExecutorOpt,
    ExperimentEnvOpt,
    ExpFramesOpt,
    ExpOutOpt,
    NoLiveOpt,
    NSeedsOpt,
    PopulationOpt,
    QuickOpt,
    RayAddressOpt,
    SeedsOpt,
    SetOpt,
    VariantsOpt,
    WorkersOpt,
)

# Figs 5.2-5.3's methods: ETGL-DDPG (perfect model, replay-buffer model), DDPG, DDPG + HER,
# DDPG + intrinsic motivation, DDPG + epsilon_z-greedy, SAC.

MethodsOpt = Annotated[
    str | None,
    typer.Option(
        "--methods",
        help="Comma-separated methods: presets (see `etgl strategies presets`), ablation "
        "variants (see `etgl ablate --dry-run`) or --variants entries (default: "
        "the methods the installed plugins name, thesis Figs 5.2-5.3's for the built-ins; with "
        "--variants, the file's methods).",
    ),
]


def compare(
    env: ExperimentEnvOpt = None,
    methods: MethodsOpt = None,
    variants: VariantsOpt = None,
    seeds: SeedsOpt = None,
    n_seeds: NSeedsOpt = None,
    frames: ExpFramesOpt = None,
    quick: QuickOpt = False,
    dry_run: DryRunOpt = False,
    workers: WorkersOpt = None,
    executor: ExecutorOpt = None,
    ray_address: RayAddressOpt = None,
    no_live: NoLiveOpt = False,
    population: PopulationOpt = 1,
    device: DeviceOpt = "cpu",
    out: ExpOutOpt = None,
    set_: SetOpt = None,
) -> None:
    """Methods side by side (thesis Figs 5.2-5.3): success and coverage curves, IQM table."""
    from etgl_cli import registry
    from etgl_cli.experiments.sweep import sweep_options
    from etgl_cli.options import sweep_seed_count

    env = env or registry.default("env")
    options = sweep_options(workers, executor, ray_address, no_live, population, device)
    file_methods = load_variants(variants, env) if variants is not None else {}
    if methods is None:  # a variants file is run for its own methods, not the thesis's
        methods = ",".join(file_methods) if file_methods else registry.default("compare_methods")
    chosen = parse_methods(methods, file_methods)
    count, frames = resolve_counts(quick, sweep_seed_count(seeds, n_seeds), frames)
    args = ["--methods", ",".join(m.name for m in chosen)]
    if variants is not None:
        args += ["--variants", str(variants)]
    plan = ExperimentPlan(
        kind="compare",
        env=env,
        methods=chosen,
        seeds=count,
        frames=frames,
        quick=quick,
        sets=list(set_ or []),
        args=args,
    )
    run_experiment(plan, out, options, dry_run=dry_run)
