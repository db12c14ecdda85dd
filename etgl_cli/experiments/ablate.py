"""``etgl ablate``: what each ETGL component is worth (thesis Figs 5.5-5.6, section 5.4).

A study is a named list of methods (config differences from a base preset) that a plugin
registers under the ``etgl.studies`` entry-point group; the built-in ones
(``etgl_plugins/studies/thesis.py``) reproduce the thesis's ablations. The plan is printed
before anything runs. ``--variants FILE`` adds a user's own variants (the format of
``methods.load_variants``); with ``--variants`` and no ``--study``, the plan is the file's variants
alone.
"""

from __future__ import annotations

from typing import Annotated

import typer

from etgl_cli.errors import UserError, did_you_mean
from etgl_cli.experiments.methods import Method, Study, load_variants, registered_studies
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


def parse_study(text: str) -> Study:
    studies = registered_studies()
    if text not in studies:
        known = ", ".join(f"{s.name} ({s.figure})" for s in studies.values()) or "none registered"
        raise UserError(
            f"--study '{text}' is not a registered study.{did_you_mean(text, studies)} "
            f"Studies: {known}; or --variants FILE for your own."
        )
    return studies[text]


def default_study() -> Study:
    """The study a plugin marks ``default`` (else the first registered one)."""
    studies = list(registered_studies().values())
    if not studies:
        raise UserError(
            "No study is registered (the etgl.studies entry points are empty: is etgl "
            "installed with its built-in plugins?); give --variants FILE to run your own."
        )
    return next((s for s in studies if s.default), studies[0])


def study_methods(study: Study | None, file_methods: dict[str, Method]) -> list[Method]:
    """The study's variants, then the file's (``load_variants`` refuses built-in names)."""
    return [*(study.methods if study is not None else []), *file_methods.values()]


StudyOpt = Annotated[
    str | None,
    typer.Option(
        "--study",
        help="A study a plugin registers (the built-in ones reproduce thesis Figs 5.5-5.6; "
        "without --study, the default one); an unknown name lists the installed studies.",
    ),
]


def ablate(
    env: ExperimentEnvOpt = None,
    study: StudyOpt = None,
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
    """Ablations of ETGL-DDPG's components (thesis Figs 5.5-5.6) over a sweep of trials."""
    from etgl_cli import registry
    from etgl_cli.experiments.sweep import sweep_options
    from etgl_cli.options import sweep_seed_count

    env = env or registry.default("env")
    options = sweep_options(workers, executor, ray_address, no_live, population, device)
    chosen = parse_study(study) if study is not None else None
    if chosen is None and variants is None:
        chosen = default_study()
    file_methods = load_variants(variants, env) if variants is not None else {}
    methods = study_methods(chosen, file_methods)
    count, frames = resolve_counts(quick, sweep_seed_count(seeds, n_seeds), frames)
    args: list[str] = []
    if chosen is not None:
        args += ["--study", chosen.name]
    if variants is not None:
        args += ["--variants", str(variants)]
    plan = ExperimentPlan(
        kind="ablate",
        env=env,
        methods=methods,
        seeds=count,
        frames=frames,
        quick=quick,
        sets=list(set_ or []),
        args=args,
        study=chosen.name if chosen is not None else None,
    )
    run_experiment(plan, out, options, dry_run=dry_run)
