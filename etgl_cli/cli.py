"""The ``etgl`` command line: thin typer commands that build a config and call a trial.

User mistakes raise ``UserError``; ``main`` turns them into exit 2 and one paragraph on stderr.
Any other exception is a bug and keeps its traceback. Heavy modules (torch, MuJoCo, the
strategies) are imported inside the commands, so ``etgl --help`` stays fast.
"""

from __future__ import annotations

import functools
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from typer.core import TyperGroup

from etgl_cli import registry
from etgl_cli.errors import UserError
from etgl_cli.experiments.ablate import ablate as ablate_command
from etgl_cli.experiments.compare import compare as compare_command
from etgl_cli.experiments.coverage import coverage as coverage_command
from etgl_cli.experiments.evaluate import evaluate_command
from etgl_cli.experiments.export import export_command
from etgl_cli.experiments.plot import plot as plot_command
from etgl_cli.experiments.report import report as report_command
from etgl_cli.options import (
    AlgoOpt,
    BufferOpt,
    CheckpointEveryOpt,
    ConfigOpt,
    EnvNameArg,
    EnvOpt,
    EvalEveryOpt,
    ExploreOpt,
    PngOpt,
    PopulationDeviceOpt,
    PopulationSeedsOpt,
    PresetOpt,
    PrintOpt,
    QuietOpt,
    ResumeOpt,
    ReturnsOpt,
    RunFramesOpt,
    RunOutOpt,
    RunQuickOpt,
    RunSetOpt,
    SeedOpt,
    StrategyArg,
    StrategyPresetOpt,
    TensorBoardOpt,
    TrackOpt,
    VideoEveryOpt,
)
from etgl_cli.records import stdout_console
from etgl_cli.train_config import quick_offered, train_config
from etgl_cli.train_refusals import (
    refuse_beside_resume,
    refuse_seed_beside_seeds,
    refuse_single_device,
    refuse_track_beside_population,
)

# A closed stdout (etgl train ... | head) stops a run as a signal does (records.stdout_console).
console = stdout_console()
err_console = Console(stderr=True)


def print_user_error(err: UserError) -> None:
    """``error:`` and the message, one paragraph on stderr."""
    from rich.text import Text

    # The message is user text (names, values, "[env]", "pip install -e '.[x]'"):
    # printed as a Text it is never read as rich markup; only the prefix is styled.
    message = Text.assemble(("error:", "bold red"), " ", str(err))
    err_console.print(message, highlight=False, soft_wrap=True)


class UserErrorsGroup(TyperGroup):
    """The ``etgl`` group: a UserError raised while a command's flags are read (a count flag's
    parser, ``options.parse_count``) is the same one paragraph and exit 2 as one raised
    inside the command."""

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except UserError as err:
            print_user_error(err)
            raise typer.Exit(2) from None


app = typer.Typer(
    cls=UserErrorsGroup,
    name="etgl",
    help="ETGL-DDPG: epsilon_t-greedy, GDRB and longest n-step returns as pluggable "
    "strategies for goal-conditioned DDPG.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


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
            print_user_error(err)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


@app.command(epilog=examples_epilog("train"))
@reports_user_errors
def train(
    env: EnvOpt = None,
    explore: ExploreOpt = None,
    buffer: BufferOpt = None,
    returns: ReturnsOpt = None,
    algo: AlgoOpt = None,
    preset: PresetOpt = None,
    frames: RunFramesOpt = None,
    quick: RunQuickOpt = False,
    seed: SeedOpt = None,
    out: RunOutOpt = None,
    set_: RunSetOpt = None,
    config: ConfigOpt = None,
    print_config: PrintOpt = False,
    quiet: QuietOpt = False,
    tensorboard: TensorBoardOpt = False,
    track: TrackOpt = None,
    eval_every: EvalEveryOpt = None,
    video_every: VideoEveryOpt = None,
    checkpoint_every: CheckpointEveryOpt = None,
    resume: ResumeOpt = None,
    seeds: PopulationSeedsOpt = None,
    device: PopulationDeviceOpt = None,
) -> None:
    """Train one agent and write its run folder (config, metrics, episodes, checkpoint)."""
    given = dict(locals())
    from etgl_cli.records import ProgressSink

    if resume is not None:  # all but --frames, --quiet, --track (and a population's --device)
        kept = ("resume", "frames", "quiet", "device", "track")
        refuse_beside_resume(*((FLAG_NAMES[k], v) for k, v in given.items() if k not in kept))
        _resume_if_population(resume, frames, device, track, quiet)
        refuse_single_device(device)
        trial = _resume_trial(resume, frames, quiet, ProgressSink, _resume_track(track))
    else:
        if video_every is not None:  # before MuJoCo is imported: it picks its GL then
            from etgl_cli.video import prepare_gl

            prepare_gl()
            set_ = [*(set_ or []), f"schedule.video_every={video_every}"]
        run_config = train_config(
            {k: given[k] for k in BUILD_FLAGS}, set_ or [], config, track, quick=quick
        )
        note = None if config or quiet or quick else _unscaled(run_config, set_)
        with quick_offered(config is None and not quick):
            if print_config:
                _check_as_train_would(run_config, seeds, device, seed)
                typer.echo(run_config.to_toml(), nl=False)
                if note:  # on stderr, after the TOML: stdout stays a config file
                    err_console.print(note, markup=False, highlight=False, soft_wrap=True)
                return
            if seeds is not None:
                _train_population(run_config, seeds, seed, out, device, quiet, note)
            refuse_single_device(device)
            trial = _start_trial(run_config, out, quiet, ProgressSink, note)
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
    "quick": "--quick",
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


def _unscaled(run_config: Any, sets: list[str] | None) -> str | None:
    from etgl_cli.experiments.quick import unscaled_note

    return unscaled_note(run_config, sets or [])


def _check_as_train_would(
    run_config: Any, seeds: str | None, device: str | None, seed: int | None
) -> None:
    """``--print-config`` refuses what ``train`` would (an env that cannot be built, a
    strategy the env cannot serve, bad --seeds...), writing nothing."""
    from etgl_cli.trial_checks import check_config

    if seeds is not None:
        from etgl_cli.options import parse_seeds
        from etgl_cli.population import check_device, check_population

        refuse_seed_beside_seeds(seeds, seed)
        check_population(run_config, parse_seeds(seeds))
        check_device(device or "cpu")
    else:
        refuse_single_device(device)
    check_config(run_config)


def _train_population(
    run_config: Any,
    text: str,
    seed: int | None,
    out: str | None,
    device: str | None,
    quiet: bool,
    note: str | None,
) -> None:
    """``--seeds``: a population (``population.train_population``); exits with its code."""
    from etgl_cli.options import parse_seeds
    from etgl_cli.population import train_population

    refuse_seed_beside_seeds(text, seed)
    seeds, where = parse_seeds(text), device or "cpu"
    code = train_population(run_config, seeds, out, where, quiet, console, err_console, note)
    raise typer.Exit(code)


def _resume_if_population(
    folder: Path, frames: int | None, device: str | None, track: str | None, quiet: bool
) -> None:
    """``--resume`` of a population folder: its members resumed as one population (exits
    with its code); anything else is left to the single run's resume."""
    from etgl_cli.population import resume_population_folder
    from etgl_cli.runfolder.files import population_members

    members = population_members(folder)
    if members:
        refuse_track_beside_population(folder, track)
        where = device or "cpu"
        raise typer.Exit(
            resume_population_folder(folder, members, frames, where, console, err_console, quiet)
        )


def _run_and_report(trial: Any, quiet: bool) -> None:
    from etgl_cli.run_summary import print_summary
    from etgl_cli.trial_stops import TrialFailed, TrialInterrupted

    try:
        result = trial.run()
    except TrialInterrupted as stop:
        err_console.print(str(stop), markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(stop.exit_code) from None
    except TrialFailed as failure:
        err_console.print(f"error: {failure}", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(1) from None
    print_summary(result, trial.run_dir, quiet, console)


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


def _start_trial(
    run_config: Any, out: Path | None, quiet: bool, progress: Any, note: str | None = None
) -> Any:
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
    if note:  # once the run is sure to start: a refusal says only what is wrong
        err_console.print(note, markup=False, highlight=False, soft_wrap=True)
    if not quiet:
        console.print(
            f"[bold]etgl train[/] env={run_config.env['name']} "
            f"preset={run_config.preset} explore={run_config.explorer['name']} "
            f"buffer={run_config.buffer['name']} returns={run_config.returns['name']} "
            f"seed={run_config.seed} frames={run_config.schedule.frames:,} -> {trial.run_dir}",
            markup=True,
            highlight=False,
            soft_wrap=True,  # one line in a log, whatever its width (grep finds the run)
        )
    return trial


def _resume_trial(
    run_dir: Path, frames: int | None, quiet: bool, progress: Any, track: list[str] | None
) -> Any:
    """The trial ``--resume`` continues (``trial_open.open_trial``, as a sweep's and the Python
    API's), or None when there is nothing to do (said why); ``track``: its trackers from now
    on (None: its own)."""
    from etgl_cli.trial_open import open_trial
    from etgl_cli.trial_state import TrialResult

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
            soft_wrap=True,  # one line in a log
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
    from etgl_cli.env_facts import envs_table

    console.print(envs_table())


@envs_app.command("show", epilog=examples_epilog("envs show"))
@reports_user_errors
def envs_show(
    name: EnvNameArg,
    png: PngOpt = None,
) -> None:
    """Show one environment's facts; with --png, draw its layout to a PNG file."""
    from etgl_cli.env_facts import show_env

    show_env(name, png, console)


def main() -> None:
    """Console entry point."""
    from etgl_cli.numerics import RestartWithPortableNumerics, restart_command
    from etgl_cli.signals import OutputClosed, ignore_after_stop

    ignore_after_stop()  # this process ends after a stop: a further Ctrl-C cannot cut it short
    try:
        app()
    except RestartWithPortableNumerics:
        # Nothing has been written yet: the same command again, in a process that starts
        # with the pins in its environment (the libraries read them only when they load).
        argv, env = restart_command()
        sys.stdout.flush()
        sys.stderr.flush()
        os.execve(argv[0], argv, env)
    except UserError as err:  # raised outside a command
        print_user_error(err)
        sys.exit(2)
    except OutputClosed:  # stdout closed outside a run's session: nothing left to say
        sys.exit(128 + signal.SIGPIPE)


if __name__ == "__main__":
    main()
