"""The ``etgl`` commands' flags as typer option types, each declared once, and ``--seeds``'s
one meaning.

Here: every flag of ``train``, ``strategies`` and ``envs``, the flags every sweep command
(``coverage``, ``compare``, ``ablate``) shares, and those ``compare`` and ``ablate`` share.
A flag only one experiment command has is declared beside that command. A command lists the
ones it takes in its signature, with its own defaults::

    def compare(
        ...,
        seeds: SeedsOpt = None,
        n_seeds: NSeedsOpt = None,
        workers: WorkersOpt = None,
        executor: ExecutorOpt = None,
        ...
    ) -> None:
        count = sweep_seed_count(seeds, n_seeds)  # None: the command's default
        options = sweep_options(workers, executor, ray_address, no_live, population, device)

``--seeds`` names seeds everywhere: a range ``0..9`` (both ends included), a list ``0,3,5``,
or one number ``7`` (the one seed 7). A sweep command refuses one number, which once meant a
count there (``--seeds 3``: seeds 0..2): a count is ``--n-seeds N`` (seeds 0..N-1).

Only typer (and ``errors``) is imported here, so registering the commands keeps ``etgl --help``
fast.
"""

from __future__ import annotations

import functools
import re
from decimal import Decimal, InvalidOperation
from enum import Enum
from pathlib import Path
from typing import Annotated, Any

import typer

from etgl_cli.errors import UserError

# --------------------------------------------------------------------------- counts

COUNT_FORMS = "1000000, 1_000_000, 1e6 or 1M (k: a thousand, M: a million; 1.5M, 300k)"
# Digits (underscores between them), an optional fraction, exponent (two digits at most:
# no 1e999999 to expand) and k/M suffix; the value must come out whole.
_COUNT = re.compile(r"([0-9]+(?:_[0-9]+)*(?:\.[0-9]+)?)(?:[eE]\+?([0-9]{1,2}))?([kKmM]?)")
_SUFFIX = {"": 1, "k": 1_000, "m": 1_000_000}


def read_count(text: str) -> int | None:
    """``1000000``, ``1_000_000``, ``1e6``, ``1M``, ``1.5M``, ``300k`` -> the whole number
    they write; None for anything else (a fraction, a sign, other letters)."""
    match = _COUNT.fullmatch(text.strip())
    if match is None:
        return None
    number, exponent, suffix = match.groups()
    if exponent and suffix:  # 1e3k: one way of scaling at a time
        return None
    try:
        value = Decimal(number.replace("_", "")).scaleb(int(exponent or 0))
    except InvalidOperation:
        return None
    value *= _SUFFIX[suffix.lower()]
    return int(value) if value == value.to_integral_value() else None


def parse_count(text: str | int, flag: str, minimum: int = 0, maximum: int | None = None) -> int:
    """A count flag's value (``read_count``'s forms), from ``minimum`` to ``maximum``; any
    other value is a UserError naming ``flag`` and the forms."""
    if isinstance(text, int):  # the command's own default, converted again by click
        return text
    from etgl_cli.errors import cut_for_message

    value = read_count(text)
    if value is None and text.strip().startswith("-") and read_count(text.strip()[1:]) is not None:
        value = -1  # a negative whole number: out of range, not malformed
    if value is None:
        raise UserError(
            f"{flag} '{cut_for_message(text)}' is not a whole number; write it as {COUNT_FORMS}."
        )
    if value < minimum or (maximum is not None and value > maximum):
        bounds = f"from {minimum:,} to {maximum:,}" if maximum is not None else f">= {minimum:,}"
        raise UserError(f"{flag} {text}: it takes a whole number {bounds}.")
    return value


def count_option(flag: str, help: str, minimum: int = 0, maximum: int | None = None) -> Any:
    """A typer option for a count, read by ``parse_count`` (each count flag takes the same
    forms, and a bad value is one paragraph naming the flag)."""
    parser = functools.partial(parse_count, flag=flag, minimum=minimum, maximum=maximum)
    return typer.Option(flag, parser=parser, metavar="N", help=help)


# --------------------------------------------------------------------------- --seeds

SEEDS_FORMS = "a range such as 0..9, both ends included, or a list such as 0,3,5"


def parse_seeds(text: str) -> list[int]:
    """``0..9`` (inclusive), ``0,3,5`` or ``7`` -> the seeds."""
    try:
        if ".." in text:
            low, high = (int(part) for part in text.split("..", 1))
            if low > high >= 0:
                raise UserError(
                    f"--seeds '{text}': a range goes up, and {text.strip()} goes down; write "
                    f"{high}..{low}."
                )
            seeds = list(range(low, high + 1))
        else:
            seeds = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0:
        raise UserError(
            f"--seeds '{text}' is not a list of seeds; write {SEEDS_FORMS} (seeds are whole "
            "numbers >= 0)."
        )
    return seeds


def sweep_seed_count(seeds: str | None, n_seeds: int | None) -> int | None:
    """A sweep's ``--seeds`` / ``--n-seeds`` as the count N its plan runs (seeds 0..N-1);
    None when neither is given (the command's default)."""
    if seeds is None:
        return n_seeds
    if n_seeds is not None:
        raise UserError(f"--seeds {seeds} and --n-seeds {n_seeds}: give one of them.")
    if seeds.strip().isdigit():  # once a count here: never read it as a seed in silence
        n = int(seeds)
        what = f"{n} seeds (0..{n - 1})" if n > 1 else "seed 0 alone"
        raise UserError(
            f"--seeds {seeds}: --seeds names seeds (a sweep's run 0..N-1), and one number here "
            f"once meant a count, so it is refused. For {what} write --seeds 0..{max(n - 1, 0)} "
            f"or --n-seeds {max(n, 1)}."
        )
    chosen = parse_seeds(seeds)
    if chosen != list(range(len(chosen))):
        raise UserError(
            f"--seeds {seeds}: a sweep runs the seeds 0..N-1 (its trials are named s0, s1, "
            "...); give --seeds 0..N-1 or --n-seeds N."
        )
    return len(chosen)


def seeds_text(seeds: list[int]) -> str:
    """Seeds as ``--seeds`` writes them: ``0..9`` for a run of consecutive ones, else ``0,3,5``."""
    if len(seeds) > 1 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ",".join(map(str, seeds))


def seeds_args(count: int) -> list[str]:
    """The flags that name a sweep's seeds 0..count-1 in a recorded command line."""
    return ["--seeds", f"0..{count - 1}"]


# --------------------------------------------------------------------------- etgl train

EnvOpt = Annotated[
    str | None,
    typer.Option("--env", help="Environment name, or FAMILY:ID of a family (see `etgl envs`)."),
]
ExploreOpt = Annotated[
    str | None, typer.Option("--explore", help="Explorer (see `etgl strategies`).")
]
BufferOpt = Annotated[str | None, typer.Option("--buffer", help="Replay buffer.")]
AlgoOpt = Annotated[
    str | None,
    typer.Option("--algo", help="Base algorithm: ddpg, td3, sac (see `etgl strategies`)."),
]
ReturnsOpt = Annotated[str | None, typer.Option("--returns", help="Return estimator.")]
PresetOpt = Annotated[
    str | None,
    typer.Option(
        "--preset",
        help="Preset of defaults (see `etgl strategies presets`; default: the plugins' default).",
    ),
]
RunFramesOpt = Annotated[
    int | None,
    count_option(
        "--frames",
        minimum=1,
        help="Training frames: the run stops at the first episode boundary at or past them "
        "(with --seeds, each member where its single run would).",
    ),
]
RunQuickOpt = Annotated[
    bool,
    typer.Option(
        "--quick",
        help="Rescale what the preset ties to the thesis's 6M frames to --frames (default "
        "300k), as compare and ablate --quick do: epsilon decay, warm-up, buffer capacities, "
        "an evaluation every frames / 30. --set keys keep their values.",
    ),
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Run seed.")]
RunOutOpt = Annotated[
    str | None,
    typer.Option("--out", help="Run folder (default runs/<env>-<preset>-s<seed>-<time>)."),
]
RunSetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a setting: dotted.key=value (repeatable)."),
]
ConfigOpt = Annotated[Path | None, typer.Option("--config", help="TOML or YAML config file.")]
PrintOpt = Annotated[
    bool, typer.Option("--print-config", help="Print the resolved config (TOML) and exit.")
]
QuietOpt = Annotated[
    bool, typer.Option("--quiet", help="Print only the run folder and the final numbers.")
]
TensorBoardOpt = Annotated[
    bool, typer.Option("--tensorboard", help="Also write TensorBoard event files.")
]
PopulationSeedsOpt = Annotated[
    str | None,
    typer.Option(
        "--seeds",
        help="Train a population: these seeds of one config in one process (0..9, 0,3,5, or "
        "7 for seed 7 alone), their updates stacked; a run folder per seed (with --out DIR: "
        "DIR/s<seed>).",
    ),
]
PopulationDeviceOpt = Annotated[
    str | None,
    typer.Option(
        "--device",
        help="Where a population's stacked update runs (with --seeds, or --resume of a "
        "population folder): cpu (the default) or cuda (the GPU; acting, envs and explorers "
        "stay on the CPU).",
    ),
]
TrackOpt = Annotated[
    str | None,
    typer.Option(
        "--track",
        help="Also stream the run to trackers, comma-separated: wandb (offline unless "
        "WANDB_MODE or an API key), mlflow (a file store in the run folder unless "
        "MLFLOW_TRACKING_URI), tensorboard. The run folder stays the record.",
    ),
]
EvalEveryOpt = Annotated[
    int | None, count_option("--eval-every", "Evaluate every this many frames.", minimum=1)
]
VideoEveryOpt = Annotated[
    int | None,
    count_option(
        "--video-every",
        minimum=1,
        help="Record one greedy episode into RUN/videos/ at the first evaluation after every "
        'this many frames (schedule.video_every; --set schedule.video_format="mp4" for MP4).',
    ),
]
ResumeOpt = Annotated[
    Path | None,
    typer.Option(
        "--resume",
        help="Continue the run in this folder from its last checkpoint (with --frames N: "
        "extend it to N frames).",
    ),
]
CheckpointEveryOpt = Annotated[
    int | None,
    count_option(
        "--checkpoint-every", "Checkpoint every this many frames (default 250k).", minimum=1
    ),
]

# --------------------------------------------------------------------------- strategies, envs

StrategyArg = Annotated[
    str | None,
    typer.Argument(
        help="A kind (explorers, buffers, returns, algorithms, relabellers, densities, "
        "presets, envs) or a strategy name; leave out to list everything.",
        show_default=False,
    ),
]
StrategyPresetOpt = Annotated[
    str | None,
    typer.Option(
        "--preset", help="Whose per-environment values to show (default: the plugins' default)."
    ),
]
EnvNameArg = Annotated[
    str, typer.Argument(help="Environment name, or FAMILY:ID of a family (see `etgl envs`).")
]
PngOpt = Annotated[
    Path | None,
    typer.Option("--png", help="Also draw the layout (with the free coverage cells) to FILE."),
]

# --------------------------------------------------------------------------- sweeps


class ExecutorChoice(str, Enum):
    local = "local"
    ray = "ray"


WorkersOpt = Annotated[
    int | None,
    count_option(
        "--workers",
        minimum=1,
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
SeedsOpt = Annotated[
    str | None,
    typer.Option(
        "--seeds",
        help="The seeds of every setting, a range 0..4 (both ends included) or a list 0,1,2; "
        "a sweep runs seeds 0..N-1. One number is refused (it once meant a count, now "
        "--n-seeds N).",
        show_default=False,
    ),
]
NSeedsOpt = Annotated[
    int | None,
    count_option(
        "--n-seeds",
        minimum=1,
        help="Seeds 0..N-1 of every setting, as --seeds 0..N-1 (default: coverage 3; compare "
        "and ablate the thesis's 10, --quick 3).",
    ),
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
    count_option(
        "--population",
        minimum=1,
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
DryRunOpt = Annotated[
    bool,
    typer.Option(
        "--dry-run", help="Print the plan and its estimated cost (a short probe), then exit."
    ),
]


# --------------------------------------------------------------------------- compare and ablate

ExperimentEnvOpt = Annotated[
    str | None,
    typer.Option(
        "--env",
        help="Environment, or FAMILY:ID of a family (see `etgl envs`; default: the plugins' "
        "default).",
    ),
]
VariantsOpt = Annotated[
    Path | None,
    typer.Option(
        "--variants",
        help="A TOML (or YAML) file of your own methods: one table per name, its keys config "
        'settings over a preset (preset = "NAME", then section.key = value lines).',
    ),
]
ExpFramesOpt = Annotated[
    int | None, count_option("--frames", "Frames per trial (thesis 6M; --quick 300k).", minimum=1)
]
QuickOpt = Annotated[
    bool,
    typer.Option(
        "--quick",
        help="The reduced protocol for a laptop: 300k frames, 3 seeds, epsilon decay, warm-up, "
        "buffer sizes, evaluation and coverage threshold rescaled to the frames.",
    ),
]
ExpOutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out",
        help="Sweep folder (default runs/<command>-<env>-<plan hash>); rerunning the same "
        "command finishes what is missing.",
    ),
]
