"""``etgl ablate``: what each ETGL component is worth (thesis Figs 5.5-5.6, section 5.4).

Every variant is a config difference from a base preset (``compare.Method``), printed as the
plan before anything runs. A component switched in by name takes that strategy's
per-environment values from the base preset (Tables 5.2-5.3: epsilon_t-greedy gets N = 20 /
40 and its decay; GDRB its capacities), and everything else stays the base's (DDPG + one
component keeps DDPG's 20 updates per episode; ETGL keeps its 10, 20 on Point-push).

Studies (``--study``):

- ``components`` (Fig 5.5, and beyond it, leave-one-out): DDPG alone; DDPG plus one component
  at a time: epsilon_t-greedy with the perfect model, with the replay-buffer model B_M, GDRB,
  longest n-step returns; the full method (ETGL-DDPG with the perfect model, ``etgl-model``);
  and the full method with each component left out (epsilon_t-greedy -> Gaussian noise, GDRB
  -> FIFO of 1e6, longest n-step -> one-step TD), which says what each part is worth inside
  the whole, as single additions cannot.
- ``returns`` (Fig 5.6): longest n-step vs avg-8 (MMDDPG's mean of the 1..8-step targets)
  inside ETGL-DDPG with the perfect model.
- ``retention``: GDRB's D_beta retention inside ETGL-DDPG: FIFO (the presets' default, the
  recent window the authors' code keeps), reservoir (Table 5.2's reading) and random
  eviction (the authors' code), each at the preset's D_beta capacity.

``--variants FILE`` adds a user's own variants (the format of ``compare.load_variants``); with
``--variants`` and no ``--study``, the plan is the file's variants alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Annotated

import typer

from etgl_cli.errors import UserError, did_you_mean
from etgl_cli.experiments.compare import (
    EnvOpt,
    ExperimentPlan,
    ExpFramesOpt,
    ExpOutOpt,
    ExpSeedsOpt,
    Method,
    QuickOpt,
    VariantsOpt,
    load_variants,
    resolve_counts,
    run_experiment,
)
from etgl_cli.experiments.options import (
    DryRunOpt,
    ExecutorOpt,
    NoLiveOpt,
    RayAddressOpt,
    SetOpt,
    WorkersOpt,
)

SOURCE = "etgl ablate"


def _variant(name: str, description: str, **data: object) -> Method:
    return Method(name, dict(data), description, SOURCE)


DDPG = _variant("ddpg", "DDPG alone (Table 5.3)", preset="ddpg")
FULL = _variant(
    "etgl-model",
    "ETGL-DDPG, perfect model: epsilon_t-greedy + GDRB + longest n-step (Table 5.2)",
    preset="etgl-model",
)
COMPONENTS = [
    DDPG,
    _variant(
        "ddpg+et-greedy:env",
        "DDPG + epsilon_t-greedy (perfect model)",
        preset="ddpg",
        explorer={"name": "et-greedy", "model": "env"},
    ),
    _variant(
        "ddpg+et-greedy:buffer",
        "DDPG + epsilon_t-greedy (replay-buffer model B_M)",
        preset="ddpg",
        explorer={"name": "et-greedy", "model": "buffer"},
    ),
    _variant("ddpg+gdrb", "DDPG + GDRB", preset="ddpg", buffer={"name": "gdrb"}),
    _variant(
        "ddpg+longest", "DDPG + longest n-step returns", preset="ddpg", returns={"name": "longest"}
    ),
    FULL,
    _variant(
        "etgl-without-et-greedy",
        "ETGL-DDPG with Gaussian action noise instead of epsilon_t-greedy",
        preset="etgl-model",
        explorer={"name": "gaussian"},
    ),
    _variant(
        "etgl-without-gdrb",
        "ETGL-DDPG with a FIFO buffer instead of GDRB",
        preset="etgl-model",
        buffer={"name": "fifo"},
    ),
    _variant(
        "etgl-without-longest",
        "ETGL-DDPG with one-step TD targets instead of longest n-step",
        preset="etgl-model",
        returns={"name": "one-step"},
    ),
]
RETURNS = [
    FULL,
    _variant(
        "etgl-avg-8",
        "ETGL-DDPG with avg-8 (mean of the 1..8-step targets, MMDDPG) instead of longest",
        preset="etgl-model",
        returns={"name": "avg-n", "n": 8},
    ),
]
RETENTION = [
    FULL,
    _variant(
        "etgl-beta-reservoir",
        "ETGL-DDPG, GDRB's D_beta a reservoir (Table 5.2's reading) instead of FIFO",
        preset="etgl-model",
        buffer={"beta_retention": "reservoir"},
    ),
    _variant(
        "etgl-beta-random",
        "ETGL-DDPG, GDRB's D_beta evicting random episodes (the authors' code)",
        preset="etgl-model",
        buffer={"beta_retention": "random"},
    ),
]


@dataclass(frozen=True)
class Study:
    name: str
    figure: str
    methods: list[Method]


STUDIES: dict[str, Study] = {
    study.name: study
    for study in (
        Study("components", "Fig 5.5 and leave-one-out", COMPONENTS),
        Study("returns", "Fig 5.6: longest n-step vs avg-8", RETURNS),
        Study("retention", "GDRB D_beta retention: reservoir, FIFO, random", RETENTION),
    )
}


@cache
def ablation_variants() -> dict[str, Method]:
    """Every built-in variant of every study, by name (``etgl compare --methods`` takes them)."""
    found: dict[str, Method] = {}
    for study in STUDIES.values():
        for method in study.methods:
            found.setdefault(method.name, method)
    return found


def parse_study(text: str) -> Study:
    if text not in STUDIES:
        known = ", ".join(f"{s.name} ({s.figure})" for s in STUDIES.values())
        raise UserError(
            f"--study '{text}' is not a study of etgl ablate.{did_you_mean(text, STUDIES)} "
            f"Studies: {known}; or --variants FILE for your own."
        )
    return STUDIES[text]


def study_methods(study: Study | None, file_methods: dict[str, Method]) -> list[Method]:
    """The study's variants, then the file's (``load_variants`` refuses built-in names)."""
    return [*(study.methods if study is not None else []), *file_methods.values()]


StudyOpt = Annotated[
    str | None,
    typer.Option(
        "--study",
        help="components (Fig 5.5 + leave-one-out; the default), returns (Fig 5.6: longest vs "
        "avg-8) or retention (GDRB D_beta: reservoir, fifo, random).",
    ),
]


def ablate(
    env: EnvOpt = "wallmaze",
    study: StudyOpt = None,
    variants: VariantsOpt = None,
    seeds: ExpSeedsOpt = None,
    frames: ExpFramesOpt = None,
    quick: QuickOpt = False,
    dry_run: DryRunOpt = False,
    workers: WorkersOpt = None,
    executor: ExecutorOpt = None,
    ray_address: RayAddressOpt = None,
    no_live: NoLiveOpt = False,
    out: ExpOutOpt = None,
    set_: SetOpt = None,
) -> None:
    """Ablations of ETGL-DDPG's components (thesis Figs 5.5-5.6) over a sweep of trials."""
    from etgl_cli.experiments.options import sweep_options

    options = sweep_options(workers, executor, ray_address, no_live)
    chosen = parse_study(study) if study is not None else None
    if chosen is None and variants is None:
        chosen = STUDIES["components"]
    file_methods = load_variants(variants, env) if variants is not None else {}
    methods = study_methods(chosen, file_methods)
    seeds, frames = resolve_counts(quick, seeds, frames)
    args: list[str] = []
    if chosen is not None:
        args += ["--study", chosen.name]
    if variants is not None:
        args += ["--variants", str(variants)]
    plan = ExperimentPlan(
        kind="ablate",
        env=env,
        methods=methods,
        seeds=seeds,
        frames=frames,
        quick=quick,
        sets=list(set_ or []),
        args=args,
        study=chosen.name if chosen is not None else None,
    )
    run_experiment(plan, out, options, dry_run=dry_run)
