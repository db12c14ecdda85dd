"""The ``etgl`` command line: thin typer commands that build a config and call a trial.

User mistakes raise ``UserError``; ``main`` turns them into exit 2 and one paragraph on stderr.
Any other exception is a bug and keeps its traceback. Heavy modules (torch, MuJoCo, the
strategies) are imported inside the commands, so ``etgl --help`` stays fast.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.table import Table

from etgl_cli import registry
from etgl_cli.errors import UserError
from etgl_cli.experiments.ablate import ablate as ablate_command
from etgl_cli.experiments.compare import compare as compare_command
from etgl_cli.experiments.coverage import coverage as coverage_command
from etgl_cli.experiments.evaluate import evaluate_command
from etgl_cli.experiments.export import export_command
from etgl_cli.experiments.plot import plot as plot_command
from etgl_cli.experiments.report import report as report_command

app = typer.Typer(
    name="etgl",
    help="ETGL-DDPG: epsilon_t-greedy, GDRB and longest n-step returns as pluggable "
    "strategies for goal-conditioned DDPG.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()
err_console = Console(stderr=True)


def examples_epilog(command: str) -> str | None:
    """The end of ``etgl COMMAND --help``: command lines to copy, as the installed plugins
    declare them (they name their own envs and strategies; tests run them)."""
    lines = registry.examples(command)
    if not lines:
        return None
    return "[bold]Examples[/]\n\n" + "\n\n".join(f"  {line}" for line in lines)


def _print_version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            typer.echo(f"etgl {version('etgl')}")
        except PackageNotFoundError:  # run from a source tree that was never installed
            from etgl_cli import __version__

            typer.echo(f"etgl {__version__}")
        raise typer.Exit()


@app.callback(epilog=examples_epilog(""))
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", is_eager=True, callback=_print_version, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Options of ``etgl`` itself (the app's help text is the ``Typer(help=...)`` above)."""


F = TypeVar("F", bound=Callable[..., Any])


def reports_user_errors(func: F) -> F:
    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except UserError as err:
            from rich.text import Text

            # The message is user text (names, values, "[env]", "pip install -e '.[x]'"):
            # printed as a Text it is never read as rich markup; only the prefix is styled.
            message = Text.assemble(("error:", "bold red"), " ", str(err))
            err_console.print(message, highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


# Shared flags of every run command.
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
FramesOpt = Annotated[
    int | None,
    typer.Option(
        "--frames",
        help="Training frames: the run stops at the first episode boundary at or past them "
        "(with --seeds, each member where its single run would).",
    ),
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Run seed.")]
OutOpt = Annotated[
    str | None,
    typer.Option("--out", help="Run folder (default runs/<env>-<preset>-s<seed>-<time>)."),
]
SetOpt = Annotated[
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
SeedsOpt = Annotated[
    str | None,
    typer.Option(
        "--seeds",
        help="Train a population: these seeds of one config in one process (0..9 or 0,3,5), "
        "their DDPG updates stacked; a run folder per seed (with --out DIR: DIR/s<seed>).",
    ),
]
DeviceOpt = Annotated[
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
    int | None, typer.Option("--eval-every", help="Evaluate every this many frames.")
]
VideoEveryOpt = Annotated[
    int | None,
    typer.Option(
        "--video-every",
        min=1,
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
CheckpointOpt = Annotated[
    int | None,
    typer.Option("--checkpoint-every", help="Checkpoint every this many frames (default 250k)."),
]


@app.command(epilog=examples_epilog("train"))
@reports_user_errors
def train(
    env: EnvOpt = None,
    explore: ExploreOpt = None,
    buffer: BufferOpt = None,
    returns: ReturnsOpt = None,
    algo: AlgoOpt = None,
    preset: PresetOpt = None,
    frames: FramesOpt = None,
    seed: SeedOpt = None,
    out: OutOpt = None,
    set_: SetOpt = None,
    config: ConfigOpt = None,
    print_config: PrintOpt = False,
    quiet: QuietOpt = False,
    tensorboard: TensorBoardOpt = False,
    track: TrackOpt = None,
    eval_every: EvalEveryOpt = None,
    video_every: VideoEveryOpt = None,
    checkpoint_every: CheckpointOpt = None,
    resume: ResumeOpt = None,
    seeds: SeedsOpt = None,
    device: DeviceOpt = None,
) -> None:
    """Train one agent and write its run folder (config, metrics, episodes, checkpoint)."""
    given = dict(locals())
    from etgl_cli.config import build_config
    from etgl_cli.records import ProgressSink

    if resume is not None:  # all but --frames, --quiet, --track (and a population's --device)
        kept = ("resume", "frames", "quiet", "device", "track")
        _refuse_beside_resume(*((FLAG_NAMES[k], v) for k, v in given.items() if k not in kept))
        members = _population_members(resume)
        if members:
            _refuse_track_beside_population(resume, track)
            _resume_population(resume, members, frames, device or "cpu")
            return
        _refuse_single_device(device)
        trial = _resume_trial(resume, frames, quiet, ProgressSink, _resume_track(track))
    else:
        if video_every is not None:  # before MuJoCo is imported: it picks its GL then
            from etgl_cli.video import prepare_gl

            prepare_gl()
            set_ = [*(set_ or []), f"schedule.video_every={video_every}"]
        run_config = build_config(
            **{k: given[k] for k in BUILD_FLAGS}, sets=set_, config_file=config, track=track
        )
        if print_config:
            _check_as_train_would(run_config, seeds, device, seed)
            typer.echo(run_config.to_toml(), nl=False)
            return
        if seeds is not None:
            _train_population(run_config, seeds, given, quiet)
            return
        _refuse_single_device(device)
        trial = _start_trial(run_config, out, quiet, ProgressSink)
    if trial is not None:
        _run_and_report(trial, quiet)


# train's parameters as their flags (for --resume's refusals) and those build_config takes.
FLAG_NAMES = {
    "seeds": "--seeds",
    "device": "--device",
    "set_": "--set",
    "print_config": "--print-config",
    "video_every": "--video-every",
    "eval_every": "--eval-every",
    "checkpoint_every": "--checkpoint-every",
}
FLAG_NAMES.update(
    {k: f"--{k}" for k in ("env", "explore", "buffer", "returns", "algo", "preset", "seed")}
)
FLAG_NAMES.update({k: f"--{k}" for k in ("out", "config", "tensorboard", "track")})
BUILD_FLAGS = (
    "env",
    "explore",
    "buffer",
    "returns",
    "algo",
    "preset",
    "frames",
    "seed",
    "eval_every",
    "checkpoint_every",
    "tensorboard",
)


def _check_as_train_would(
    run_config: Any, seeds: str | None, device: str | None, seed: int | None
) -> None:
    """``--print-config`` refuses what ``train`` would (an env that cannot be built, a
    strategy the env cannot serve, bad --seeds...), writing nothing."""
    from etgl_cli.trial import check_config

    if seeds is not None:
        from etgl_cli.population import check_device, check_population, parse_seeds

        _refuse_seed_beside_seeds(seeds, seed)
        check_population(run_config, parse_seeds(seeds))
        check_device(device or "cpu")
    else:
        _refuse_single_device(device)
    check_config(run_config)


def _train_population(run_config: Any, text: str, given: dict[str, Any], quiet: bool) -> None:
    """``--seeds``: the members' run folders, one population run, a table of the members."""
    from etgl_cli.population import Population, parse_seeds
    from etgl_cli.runfolder.run_config import default_run_dir
    from etgl_cli.trial_stops import TrialFailed, TrialInterrupted

    _refuse_seed_beside_seeds(text, given["seed"])
    seeds = parse_seeds(text)
    out = given["out"]
    dirs = [
        Path(out) / f"s{seed}"
        if out
        else default_run_dir(run_config.model_copy(update={"seed": seed}))
        for seed in seeds
    ]
    device = given["device"] or "cpu"
    population = Population.start(run_config, seeds, dirs, unique=out is None, device=device)
    if not quiet:
        console.print(
            f"[bold]etgl train[/] a population of {len(seeds)} seeds ({text}) of "
            f"env={run_config.env['name']} preset={run_config.preset} "
            f"frames={run_config.schedule.frames:,} -> "
            f"{', '.join(str(t.run_dir) for t in population.trials)}",
            highlight=False,
        )
    try:
        population.run()
    except TrialInterrupted as stop:
        _say_population_interrupted(stop, out)
    except TrialFailed as failure:  # a fault outside any one member's step
        err_console.print(f"error: {failure}", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(1) from None
    outcomes: dict[Path, Any] = {r.run_dir: r for r in population.results}
    outcomes.update(population.failed)
    _report_population([t.run_dir for t in population.trials], outcomes, out)


def _refuse_seed_beside_seeds(text: str, seed: int | None) -> None:
    if seed is not None:
        raise UserError(f"--seeds {text} and --seed {seed}: give one of them.")


def _say_population_interrupted(stop: Exception, out: Path | None) -> None:
    if out is None:  # the members' folders are apart: each resumes alone
        how = (
            "every member checkpointed"
            if getattr(stop, "checkpointed", True)
            else "every member stopped at once, from its last checkpoint"
        )
        message = f"{stop} ({how}; each resumes alone the same way)"
    else:
        what = str(stop).split(";")[0]
        message = f"{what}; resume the population with: etgl train --resume {out}"
    err_console.print(message, markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(getattr(stop, "exit_code", 130)) from None


def _population_members(folder: Path) -> list[Path]:
    """The member folders of a population folder (``--seeds ... --out DIR``): DIR holds no run
    itself, its ``s<seed>`` folders do. Empty for anything else."""
    from etgl_cli.runfolder.status import inspect_run

    if not folder.is_dir() or inspect_run(folder).holds_run:
        return []
    return sorted(
        (d for d in folder.iterdir() if d.is_dir() and inspect_run(d).holds_run),
        key=lambda d: (len(d.name), d.name),
    )


def _resume_population(
    folder: Path, members: list[Path], frames: int | None, device: str = "cpu"
) -> None:
    """``--resume DIR`` of a population folder: its unfinished members as one population."""
    from etgl_cli.config import population_key
    from etgl_cli.population import run_or_resume_population
    from etgl_cli.runfolder.run_config import load_run_config
    from etgl_cli.trial_stops import TrialFailed

    configs = [load_run_config(d) for d in members]
    if len({population_key(c) for c in configs}) != 1:
        raise UserError(
            f"--resume '{folder}': its run folders ({', '.join(d.name for d in members)}) hold "
            "runs of different configs, not one population; resume each with --resume FOLDER."
        )
    console.print(
        f"[bold]etgl train --resume[/] {folder}: a population of {len(members)} members "
        f"({', '.join(d.name for d in members)})",
        highlight=False,
    )
    try:
        pairs = list(zip(configs, members, strict=True))
        outcomes, stopped = run_or_resume_population(pairs, frames, device)
    except TrialFailed as failure:
        err_console.print(f"error: {failure}", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(1) from None
    if stopped is not None:
        _say_population_interrupted(stopped, folder)
    _report_population(members, outcomes, folder)


def _report_population(
    run_dirs: list[Path], outcomes: dict[Path, Any], folder: Path | None
) -> None:
    """The members' table (a failed member: its error below it), also ``folder``/population.csv
    where the members share a folder, and their curves; exit 1 if one failed."""
    import csv
    import io

    from etgl_cli.plots import plot_success_curve
    from etgl_cli.runfolder.files import atomic_write

    columns = ("seed", "final eval success", "best", "frames", "run folder")
    table = Table(title=f"etgl train: a population of {len(run_dirs)} seeds")
    for column in columns:
        table.add_column(column, justify="left" if column == "run folder" else "right")
    failed = {d: e for d, e in outcomes.items() if isinstance(e, str)}
    rows = []
    for run_dir in run_dirs:
        result = outcomes.get(run_dir)
        plot_success_curve(run_dir)
        seed = str(load_seed(run_dir))
        if result is None or isinstance(result, str):
            rows.append((seed, "failed", "-", "-", str(run_dir)))
            continue
        rows.append(
            (
                seed,
                f"{result.final_success:.3f}",
                f"{result.best_success:.3f}",
                str(result.frames),
                str(run_dir),
            )
        )
    for row in rows:
        table.add_row(*row[:3], f"{int(row[3]):,}" if row[3] != "-" else "-", row[4])
    console.print(table)
    if folder is not None:
        text = io.StringIO()
        csv.writer(text).writerows([columns, *rows])
        atomic_write(Path(folder) / "population.csv", text.getvalue())
    for run_dir, error in failed.items():
        err_console.print(f"error: {run_dir}: {error}", markup=False, highlight=False)
    if failed:
        raise typer.Exit(1)


def load_seed(run_dir: Path) -> int:
    from etgl_cli.runfolder.run_config import load_run_config

    return load_run_config(run_dir).seed


def _run_and_report(trial: Any, quiet: bool) -> None:
    from etgl_cli.trial_stops import TrialFailed, TrialInterrupted

    try:
        result = trial.run()
    except TrialInterrupted as stop:
        err_console.print(str(stop), markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(stop.exit_code) from None
    except TrialFailed as failure:
        err_console.print(f"error: {failure}", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(1) from None
    _print_summary(result, trial.run_dir, quiet)


def _refuse_single_device(device: str | None) -> None:
    if device is not None:
        raise UserError(
            f"--device {device} places a population's stacked update (--seeds); a single "
            "run's update stays on the CPU, where one small network's update is fastest. "
            "Give --seeds, or leave --device out."
        )


def _refuse_beside_resume(*flags: tuple[str, Any]) -> None:
    given = [flag for flag, value in flags if value]
    if given:
        raise UserError(
            f"--resume continues a run with the config saved in its folder, so "
            f"{', '.join(given)} cannot be combined with it; only --frames (a new, larger "
            "total), --track (the trackers from now on) and --quiet can. Start a new run to "
            "change settings."
        )


def _resume_track(text: str | None) -> list[str] | None:
    """``--resume RUN --track ...``: the wandb/MLflow trackers the rest of the run streams to
    (``--track ""``: none), checked as a new run's are; None: the run's own."""
    from etgl_cli.config import parse_track
    from etgl_cli.tracking import check_trackers

    if text is None:
        return None
    names = parse_track(text, resuming=True)
    if "tensorboard" in names:
        raise UserError(
            "--track tensorboard cannot be switched on with --resume: TensorBoard's event files "
            "follow a run from its start (tensorboard = true in its config). Name only wandb "
            "and mlflow with --resume."
        )
    check_trackers(names)
    if not names:
        console.print("--track '': the rest of the run is not tracked.", highlight=False)
    return names


def _refuse_track_beside_population(folder: Path, track: str | None) -> None:
    if track is not None:
        raise UserError(
            f"--track with --resume of the population folder '{folder}': its members resume "
            "with their own trackers; to change them, set track in each member's config.toml "
            "(track = [] for none; a resume takes that edit), or resume members one by one."
        )


def _start_trial(run_config: Any, out: Path | None, quiet: bool, progress: Any) -> Any:
    from etgl_cli.runfolder.files import check_new_run_dir
    from etgl_cli.runfolder.run_config import default_run_dir
    from etgl_cli.trial import Trial

    if out is not None and not str(out).strip():
        raise UserError(
            "--out is empty; give a folder for the run (it is created), or leave --out "
            "off for a fresh one under runs/."
        )
    # A taken default name gets a suffix when the folder is created.
    run_dir = check_new_run_dir(Path(out)) if out is not None else default_run_dir(run_config)
    sinks: list[Any] = [] if quiet else [progress(run_config.schedule.frames, console=console)]
    trial = Trial.start(run_config, run_dir, sinks, unique=out is None)
    if not quiet:
        console.print(
            f"[bold]etgl train[/] env={run_config.env['name']} "
            f"preset={run_config.preset} explore={run_config.explorer['name']} "
            f"buffer={run_config.buffer['name']} returns={run_config.returns['name']} "
            f"seed={run_config.seed} frames={run_config.schedule.frames:,} -> {trial.run_dir}",
            markup=True,
            highlight=False,
        )
    return trial


def _print_summary(result: Any, run_dir: Path, quiet: bool) -> None:
    """The result (summary.json holds the same numbers) and the success curve, drawn now."""
    from etgl_cli.plots import plot_success_curve

    curve = plot_success_curve(run_dir)  # never raises; None when it could not draw
    if quiet:
        typer.echo(str(run_dir))
        typer.echo(
            f"frames={result.frames} episodes={result.episodes} "
            f"final_success={result.final_success:.3f} best_success={result.best_success:.3f} "
            f"final_return={result.final_return:.3f} fps={result.fps:.0f}"
        )
        return
    table = Table(title="etgl train: summary", show_header=True)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, value in (
        ("frames", f"{result.frames:,}"),
        ("episodes", f"{result.episodes:,}"),
        ("final eval success", f"{result.final_success:.3f}"),
        ("best eval success", f"{result.best_success:.3f}"),
        ("final eval return", f"{result.final_return:.3f}"),
        ("updates", f"{result.updates:,}"),
        ("tree steps (extra env steps)", f"{result.tree_steps:,}"),
        ("frames/s", f"{result.fps:,.0f}"),
        ("wall time (s)", f"{result.wall_s:,.1f}"),
        ("run folder", str(run_dir)),
        ("success curve", str(curve) if curve else "-"),
    ):
        table.add_row(key, value)
    console.print(table)


def _resume_trial(
    run_dir: Path, frames: int | None, quiet: bool, progress: Any, track: list[str] | None
) -> Any:
    """The trial ``--resume`` continues (``trial.open_trial``, as a sweep's and the Python
    API's), or None when there is nothing to do (said why); ``track``: its trackers from now
    on (None: its own)."""
    from etgl_cli.trial import TrialResult, open_trial

    shown = None if quiet else progress(None, console=console)  # its total: the opened run's
    opened = open_trial(None, run_dir, [] if shown is None else [shown], frames, track)
    if isinstance(opened, TrialResult):
        done = opened.frames
        typer.echo(
            f"{run_dir} already finished at {done:,} frames; nothing to do. Give --frames N "
            f"(N > {done:,}) to extend it."
        )
        return None
    if shown is not None:
        shown.set_total(opened.config.schedule.frames)
    if opened.folder.checkpoint_frames is None:  # nothing to continue: it started over
        typer.echo(f"{run_dir} has no checkpoint yet: restarting the run from scratch.")
        return opened
    for problem in opened.passed_over:
        err_console.print(
            f"warning: {problem}; continuing from the previous checkpoint instead.",
            highlight=False,
            markup=False,
            soft_wrap=True,
        )
    if not quiet:
        console.print(
            f"[bold]etgl train --resume[/] {run_dir}: continuing from "
            f"{opened.state.frames:,} of {opened.config.schedule.frames:,} frames",
            highlight=False,
        )
    return opened


# Experiments: each command lives in etgl_cli/experiments/ (heavy imports inside it).
app.command(
    "coverage",
    epilog=examples_epilog("coverage"),
)(reports_user_errors(coverage_command))
for _name, _command in (
    ("ablate", ablate_command),
    ("compare", compare_command),
    ("report", report_command),
    ("plot", plot_command),
    ("evaluate", evaluate_command),
    ("export", export_command),
):
    app.command(_name, epilog=examples_epilog(_name))(reports_user_errors(_command))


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


@app.command(epilog=examples_epilog("strategies"))
@reports_user_errors
def strategies(target: StrategyArg = None, preset: StrategyPresetOpt = None) -> None:
    """List strategies, or show one kind or one strategy in full (options, per-env values).

    In full: every option's type, default, range and meaning, and the value the preset gives
    it on each registered environment.
    """
    from etgl_cli.describe import describe

    describe(target, preset, console)


envs_app = typer.Typer(
    help="Environments: list them, or show one.",
    invoke_without_command=True,
    epilog=examples_epilog("envs"),
)
app.add_typer(envs_app, name="envs")


@envs_app.callback()
@reports_user_errors
def envs(ctx: typer.Context) -> None:
    """List environments: name, observation/goal/action shapes, horizon, source."""
    if ctx.invoked_subcommand is not None:
        return
    from etgl_cli import registry
    from etgl_cli.build import env_horizon
    from etgl_cli.protocols import env_capabilities

    table = Table(title="environments")
    table.add_column("name", style="bold", no_wrap=True)
    for column in ("obs", "goal", "action", "horizon", "capabilities", "source"):
        table.add_column(column)
    for name in registry.names("envs"):
        entry = registry.get("envs", name)
        if registry.is_family(entry.obj):
            table.add_row(f"{name}:ID", "-", "-", "-", "-", "-", entry.obj.family)
            continue
        env = entry.obj(entry.config_model())
        space = env.observation_space
        table.add_row(
            name,
            str(space["observation"].shape[0]),
            str(space["desired_goal"].shape[0]),
            box_text(env.action_space.low, env.action_space.high),
            str(env_horizon(env)),
            " ".join(sorted(env_capabilities(env))),
            getattr(entry.obj, "source", ""),
        )
        env.close()
    console.print(table)


def box_text(low: Any, high: Any) -> str:
    """A box's bounds in a few characters: ``2 in [-1, 1]`` when every dimension shares them,
    else each run of equal ones (``[-1, 1] x [-0.25, 0.25]``, ``[-1, 1]^3 x [0, 1]``)."""
    pairs = [
        (float(lo), float(hi)) for lo, hi in zip(low.reshape(-1), high.reshape(-1), strict=True)
    ]
    if len(set(pairs)) == 1:
        return f"{len(pairs)} in [{pairs[0][0]:g}, {pairs[0][1]:g}]"
    runs: list[list[Any]] = []
    for pair in pairs:
        if runs and runs[-1][0] == pair:
            runs[-1][1] += 1
        else:
            runs.append([pair, 1])
    return " x ".join(
        f"[{lo:g}, {hi:g}]" + (f"^{count}" if count > 1 else "") for (lo, hi), count in runs
    )


PngOpt = Annotated[
    Path | None,
    typer.Option("--png", help="Also draw the layout (with the free coverage cells) to FILE."),
]


@envs_app.command("show", epilog=examples_epilog("envs show"))
@reports_user_errors
def envs_show(
    name: Annotated[
        str, typer.Argument(help="Environment name, or FAMILY:ID of a family (see `etgl envs`).")
    ],
    png: PngOpt = None,
) -> None:
    """Show one environment's facts; with --png, draw its layout to a PNG file."""
    from etgl_cli import registry

    entry = registry.get("envs", name)
    if png is not None:
        _check_png_path(png)
        if not callable(getattr(entry.obj, "plot_layout", None)):
            drawable = ", ".join(registry.envs_offering("plot_layout")) or "none"
            raise UserError(
                f"Environment '{name}' has no layout drawing (plot_layout), so --png cannot "
                f"draw it; drop --png to see its facts. Environments with one: {drawable}."
            )
    member = registry.env_family(name)
    if member is not None:
        env = entry.obj(entry.config_model(), env_id=member[1])
    else:
        env = entry.obj(entry.config_model())
    try:
        console.print(_env_facts(name, entry, env))
        if png is not None:
            _draw_layout(name, env, png)
            console.print(f"layout written to {png}")
    finally:
        env.close()


def _check_png_path(png: Path) -> None:
    if png.is_dir():
        raise UserError(f"--png {png} is a directory; give a file name, e.g. {png / 'maze.png'}.")
    if not png.parent.is_dir():
        problem = "is not a folder" if png.parent.exists() else "does not exist"
        raise UserError(
            f"--png {png}: the folder {png.parent} {problem}; create it or pick another path."
        )


def _env_facts(name: str, entry: Any, env: Any) -> Table:
    """The facts of one built environment as a two-column table."""
    import gymnasium

    from etgl_cli.build import env_horizon
    from etgl_cli.protocols import HasCoverage, env_capabilities

    base = env.unwrapped
    rows: list[tuple[str, str]] = [
        ("name", name),
        ("description", entry.description),
        ("class", f"{entry.obj.__module__}:{entry.obj.__qualname__}"),
        ("source", str(getattr(base, "source", getattr(entry.obj, "source", "")) or "-")),
    ]
    space = env.observation_space
    if isinstance(space, gymnasium.spaces.Dict):
        first = ("observation", "achieved_goal", "desired_goal")
        keys = [k for k in first if k in space.spaces] + [k for k in space.spaces if k not in first]
        layout = "\n".join(f"{key}: {tuple(space[key].shape)} {space[key].dtype}" for key in keys)
        goal = space.spaces.get("desired_goal")
        goal_text = f"{goal.shape[0]} numbers (achieved_goal vs desired_goal)" if goal else "-"
    else:
        layout, goal_text = str(space), "-"
    rows += [("observation", layout), ("goal", goal_text)]
    act = env.action_space
    if isinstance(act, gymnasium.spaces.Box):
        low, high = act.low.reshape(-1), act.high.reshape(-1)
        action_text = f"Box {tuple(act.shape)} {act.dtype}\n" + "\n".join(
            f"a[{i}] in [{lo:g}, {hi:g}]" for i, (lo, hi) in enumerate(zip(low, high, strict=True))
        )
    else:
        action_text = str(act)
    rows += [
        ("action", action_text),
        ("horizon", str(env_horizon(env))),
        ("capabilities", " ".join(sorted(env_capabilities(env))) or "-"),
    ]
    note = getattr(base, "model_access_note", None)
    if note:
        rows.append(("model access", str(note)))
    rows.append(("config (defaults)", _config_text(entry)))
    if isinstance(base, HasCoverage):
        rows.append(("coverage grid", _coverage_grid_text(base.coverage_spec())))
    table = Table(title=f"environment {name}", show_header=False, show_lines=True)
    table.add_column("fact", style="bold", no_wrap=True)
    table.add_column("value")
    for key, value in rows:
        table.add_row(key, value)
    return table


def _coverage_grid_text(spec: Any) -> str:
    """A coverage spec in a line: its cells, box, what places a step, and how many are free."""
    sizes = " x ".join(str(n) for n in spec.free.shape)
    ranges = ", ".join(
        f"{axis} [{low:g}, {high:g}]"
        for axis, low, high in zip("xyz", spec.bounds[0::2], spec.bounds[1::2], strict=False)
    )
    where = (
        f"the observation's first {spec.dims} numbers"
        if spec.point == "observation"
        else "the achieved goal"
    )
    return (
        f"{sizes} cells of {spec.cell:g} over {ranges}, a step counted at {where}; "
        f"{int(spec.free.sum())} of {spec.free.size} free"
    )


def _config_text(entry: Any) -> str:
    model = getattr(entry.obj, "Config", None)
    if model is None or not model.model_fields:
        return "-"
    lines = []
    for field_name, info in model.model_fields.items():
        default = info.get_default(call_default_factory=True)
        text = f"{field_name} = {default!r}"
        lines.append(f"{text}: {info.description}" if info.description else text)
    return "\n".join(lines)


def _draw_layout(name: str, env: Any, png: Path) -> None:
    """``layout_figure``, saved."""
    fig = layout_figure(name, env)
    try:
        fig.savefig(png, format="png")
    except OSError as err:
        raise UserError(f"--png {png} could not be written ({err}).") from None


def layout_figure(name: str, env: Any) -> Any:
    """``plot_layout`` on an Agg canvas, free coverage cells tinted underneath, with its
    coordinates and a legend (start, goal, the free cells)."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    from etgl_cli.plots import agg_figure, frame_layout
    from etgl_cli.protocols import HasCoverage

    base = env.unwrapped
    fig = agg_figure(6, 6, dpi=100)
    ax = fig.add_subplot()
    base.plot_layout(ax)
    spec = base.coverage_spec() if isinstance(base, HasCoverage) else None
    if spec is not None and spec.dims == 2:  # a 3-D grid has no flat tint to draw
        x0, _, y0, _ = spec.bounds
        cells = [
            Rectangle((x0 + i * spec.cell, y0 + j * spec.cell), spec.cell, spec.cell)
            for i, j in zip(*spec.free.nonzero(), strict=True)
        ]
        ax.add_collection(
            PatchCollection(
                cells,
                facecolor="tab:blue",
                edgecolor="tab:blue",
                alpha=0.12,
                linewidth=0.4,
                zorder=0,
                label="free coverage cells",
            ),
            autolim=False,
        )
    frame_layout(ax)
    ax.set_title(name)
    return fig


def main() -> None:
    """Console entry point."""
    from etgl_cli.numerics import RestartWithPortableNumerics, restart_command

    try:
        app()
    except RestartWithPortableNumerics:
        # Nothing has been written yet: the same command again, in a process that starts
        # with the pins in its environment (the libraries read them only when they load).
        argv, env = restart_command()
        sys.stdout.flush()
        sys.stderr.flush()
        os.execve(argv[0], argv, env)
    except UserError as err:  # raised outside a command (e.g. while parsing)
        from rich.text import Text

        message = Text.assemble(("error:", "bold red"), " ", str(err))  # no markup in err
        err_console.print(message, highlight=False, soft_wrap=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
