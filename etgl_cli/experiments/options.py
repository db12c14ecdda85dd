"""The flags every experiment command shares, as typer option types, and ``sweep_options``.

A command lists the ones it takes in its signature, with its own defaults::

    def coverage(
        ...,
        seeds: SeedsOpt = 3,
        frames: FramesOpt = 1_000_000,
        sets: SetOpt = None,
        out: OutOpt = None,
        workers: WorkersOpt = None,
        executor: ExecutorOpt = None,
        ray_address: RayAddressOpt = None,
        no_live: NoLiveOpt = False,
    ) -> None:
        options = sweep_options(workers, executor, ray_address, no_live)
        ...
        result = run_sweep("coverage", trials, out, options, console)
        code = report_outcome(result, console)

Only typer is imported here, so registering a command keeps ``etgl --help`` fast.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from etgl_cli.experiments.sweep import SweepOptions, check_device_option


class ExecutorChoice(str, Enum):
    local = "local"
    ray = "ray"


WorkersOpt = Annotated[
    int | None,
    typer.Option(
        "--workers",
        min=1,
        help="Trials run at once (default: one per core); 1 runs them one by one in this "
        "process. With --executor ray: at most this many at once.",
    ),
]
ExecutorOpt = Annotated[
    ExecutorChoice | None,
    typer.Option(
        "--executor",
        help="local: a process per trial on this machine; ray: one Ray task per trial "
        "(the 'ray' extra: pip install -e '.\\[ray]'). Default local, or ray with --ray-address.",
    ),
]
RayAddressOpt = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        help="Join this Ray cluster (from `ray start --head`; e.g. 10.0.0.5:6379 or auto) "
        "instead of starting a local instance; the sweep folder must be on storage every "
        "node sees.",
    ),
]
OutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out",
        help="Sweep folder; rerunning the same command on it does only what is missing.",
    ),
]
SeedsOpt = Annotated[int, typer.Option("--seeds", min=1, help="Seeds per setting: 0..N-1.")]
FramesOpt = Annotated[
    int | None, typer.Option("--frames", min=1, help="Training frames per trial.")
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a setting of every trial: dotted.key=value (repeatable)."),
]
NoLiveOpt = Annotated[
    bool,
    typer.Option(
        "--no-live",
        help="One line per finished trial instead of the live view (for logs and CI).",
    ),
]


PopulationOpt = Annotated[
    int,
    typer.Option(
        "--population",
        min=1,
        help="Train each method's seeds this many to a process as one population (K seeds, "
        "one stacked update: etgl train --seeds); 1, the default, runs a process per trial.",
    ),
]


DeviceOpt = Annotated[
    str,
    typer.Option(
        "--device",
        help="Where each population's stacked update runs (with --population K > 1, local "
        "executor): cpu, the default, or cuda (the GPU; acting and envs stay on the CPU).",
    ),
]


def sweep_options(
    workers: int | None = None,
    executor: ExecutorChoice | str | None = None,
    ray_address: str | None = None,
    no_live: bool = False,
    population: int = 1,
    device: str = "cpu",
) -> SweepOptions:
    """The flags as ``SweepOptions``: ``--ray-address`` alone implies ``--executor ray``."""
    name = executor.value if isinstance(executor, ExecutorChoice) else executor
    if name is None:
        name = "ray" if ray_address else "local"
    options = SweepOptions(
        workers=workers,
        executor=name,  # type: ignore[arg-type]  # run_sweep refuses anything else
        ray_address=ray_address,
        live=not no_live,
        population=population,
        device=device,
    )
    if device != "cpu":  # (a dry run's plan too)
        check_device_option(options)
    return options


DryRunOpt = Annotated[
    bool,
    typer.Option(
        "--dry-run", help="Print the plan and its estimated cost (a short probe), then exit."
    ),
]
