"""``etgl evaluate DIR...``: the trained agent of a run, over many episodes.

N episodes (default 100) of the deterministic policy restored from a run's checkpoint (the
newest that verifies, never taking the writer's lock: a finished, interrupted or still-running
run), on a fresh evaluation env seeded with ``--seed``. It prints and saves the success rate
with its 95% Wilson interval, the mean return and length, one row per episode, and where the
episodes ended over the maze layout (envs that draw one). A sweep folder evaluates each of its
runs, one table for all; a folder of several runs (neither a run nor a sweep folder) only with
``--all``, and more than one run is announced (runs x episodes) before the work. Outputs go to
``<run>/evaluations/<name>/`` (``--out``: elsewhere); every output path is checked before the
first episode.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from etgl_cli.errors import UserError
from etgl_cli.experiments.agent_evaluation import (
    MAX_EPISODES,
    MAX_VIDEO_EPISODES,
    Evaluation,
    evaluate_agent,
    evaluation_name,
    write_evaluation,
)
from etgl_cli.options import count_option
from etgl_cli.signals import StopSignal, signal_name
from etgl_cli.video import VIEWS, check_video_path, record_video
from etgl_cli.wording import plural

if TYPE_CHECKING:
    from etgl_cli.api import Agent

# --------------------------------------------------------------------------- the command

EvalDirsArg = Annotated[
    list[Path],
    typer.Argument(help="Run folders or sweep folders (every run of a sweep).", show_default=False),
]


EpisodesOpt = Annotated[
    int,
    count_option(
        "--episodes",
        minimum=1,
        maximum=MAX_EPISODES,
        help="Evaluation episodes per run. Ctrl-C stops after the episode under way and "
        "writes the episodes that finished.",
    ),
]
EvalSeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the evaluation env.")]
ActorOpt = Annotated[
    str | None,
    typer.Option(
        "--actor",
        help="online or target (the Polyak-averaged actor); default: the one the run "
        "evaluated with (schedule.eval_actor).",
    ),
]
CheckpointOpt = Annotated[
    str,
    typer.Option(
        "--checkpoint",
        help="last (the newest checkpoint) or best (the agent of the best evaluation so far, "
        "best.pt).",
    ),
]
EvalOutOpt = Annotated[
    Path | None,
    typer.Option("--out", help="Where to write (default: each run's evaluations/ folder)."),
]
VideoOpt = Annotated[
    Path | None,
    typer.Option(
        "--video",
        help="Also record the first episodes of each run into this .mp4 or .gif (one run: the "
        "file; several: one file per run beside it).",
    ),
]
AllOpt = Annotated[
    bool,
    typer.Option(
        "--all",
        help="Evaluate every run found inside a folder of runs (a folder that is neither a "
        "run nor a sweep folder); without it such a folder is refused when it holds several.",
    ),
]
VideoEpisodesOpt = Annotated[
    int,
    count_option(
        "--video-episodes", "Episodes in the video.", minimum=1, maximum=MAX_VIDEO_EPISODES
    ),
]
VideoViewOpt = Annotated[
    str,
    typer.Option(
        "--video-view",
        help="env: the env's own renderer (MuJoCo's, offscreen through EGL or OSMesa); "
        "layout: drawn over its layout with matplotlib (no GL); auto: env where it can.",
    ),
]


def _check_options(actor: str | None, checkpoint: str, video: Path | None, view: str) -> None:
    from etgl_cli.output_paths import check_output_file

    if actor is not None and actor not in ("online", "target"):
        raise UserError(f"--actor '{actor}' is not an actor; use online or target.")
    if checkpoint not in ("last", "best"):
        raise UserError(f"--checkpoint '{checkpoint}' is not one; use last or best.")
    if video is not None:
        check_video_path(video)
        check_output_file(video, "--video", f"give a file name, such as '{video / 'agent.gif'}'")
        if view not in VIEWS:
            raise UserError(f"--video-view '{view}' is not a view; use env, layout or auto.")


def _check_outputs(runs: list[Any], out: Path | None) -> None:
    """Where the evaluations go can be written: --out, else each run's evaluations/."""
    from etgl_cli.output_paths import check_output_folder

    if out is not None:
        check_output_folder(out, "--out")
        return
    for run in runs:
        check_output_folder(run.run_dir / "evaluations", "The run's evaluation folder")


def _check_many(dirs: list[Path], runs: int, episodes: int, every: bool) -> None:
    """Evaluating the runs found inside a folder of runs is asked for (``--all``): run and
    sweep folders name what they evaluate, a parent folder does not."""
    from etgl_cli.experiments.runs import folder_kind

    parents = [d for d in dirs if folder_kind(d) is None]
    if runs > 1 and parents and not every:
        raise UserError(
            f"'{parents[0]}' is not a run or sweep folder but a folder of runs: evaluating it "
            f"evaluates each of the {runs} runs found, {episodes:,} episodes each "
            f"({runs * episodes:,} in all), and writes an evaluations/ folder into each run. "
            "Add --all to evaluate all of them, or give the run (or sweep) folders you mean."
        )


def _table(results: list[Evaluation], episodes: int | None, seed: int) -> Any:
    """``episodes`` None: an interrupted evaluation (the count each run holds)."""
    from rich.table import Table

    counts = sorted({len(r.episodes) for r in results})
    if episodes is not None:
        shown = plural(episodes, "episode")
    else:
        shown = f"{'/'.join(map(str, counts))} episodes (interrupted)"
    table = Table(title=f"etgl evaluate: {shown} per run, seed {seed}")
    for column in ("run", "checkpoint", "actor", "success [95% CI]", "return", "length"):
        table.add_column(column, justify="left" if column == "run" else "right")
    for result in results:
        s = result.summary()
        table.add_row(
            str(result.run_dir),
            f"{result.checkpoint_frames:,} frames",
            result.actor,
            f"{s['success_rate']:.2f} [{s['success_low_95']:.2f}, {s['success_high_95']:.2f}]",
            f"{s['mean_return']:.3f}",
            f"{s['mean_length']:.1f}",
        )
    return table


def _write_all(results: list[Evaluation], out: Path | None, first_dir: Path) -> list[Path]:
    """Each run's evaluation folder, and for several runs (or --out) one evaluation.csv."""
    written: list[Path] = []
    for result in results:
        base = out if out is not None else result.run_dir / "evaluations"
        if out is not None and len(results) > 1:
            base = out / result.run_dir.name
        written += write_evaluation(result, base / evaluation_name(result))
    if len(results) > 1 or out is not None:
        target = out if out is not None else first_dir
        path = target / "evaluation.csv"
        target.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(results[0].summary()))
            writer.writeheader()
            writer.writerows(r.summary() for r in results)
        written.append(path)
    return written


def evaluate_command(
    dirs: EvalDirsArg,
    episodes: EpisodesOpt = 100,
    seed: EvalSeedOpt = 0,
    actor: ActorOpt = None,
    checkpoint: CheckpointOpt = "last",
    out: EvalOutOpt = None,
    video: VideoOpt = None,
    video_episodes: VideoEpisodesOpt = 1,
    video_view: VideoViewOpt = "auto",
    every: AllOpt = False,
) -> None:
    """Evaluate trained agents: success with a 95% interval, returns, where episodes end."""
    from rich.console import Console

    from etgl_cli.experiments.runs import collect_runs

    _check_options(actor, checkpoint, video, video_view)
    runs = collect_runs(dirs)
    _check_many(dirs, len(runs), episodes, every)
    _check_outputs(runs, out)
    agents = _load_agents([r.run_dir for r in runs], actor, checkpoint)  # before any output
    console, signals = Console(), StopSignal()
    total = f" ({len(runs) * episodes:,} episodes)" if len(runs) > 1 else ""
    Console(stderr=True).print(
        f"evaluating {plural(len(runs), 'run')} x {plural(episodes, 'episode')}"
        f"{total}, seed {seed} (Ctrl-C stops and keeps the episodes that finished)",
        highlight=False,
    )
    with signals.catching():  # a signal stops the episodes; what finished is written
        evaluations = _evaluate_all(agents, episodes, seed, signals)
        results = [e for e in evaluations if e.episodes]
        written = _write_all(results, out, Path(dirs[0])) if results else []
        if results:
            console.print(_table(results, episodes if signals.received is None else None, seed))
        if signals.received is not None:
            _say_interrupted(signals.received, results, len(agents) - len(results), written)
    videos = _record_videos(results, video, video_episodes, seed, actor, checkpoint, video_view)
    folders = sorted({str(p.parent) for p in written})
    for line in [f"written: {', '.join(folders)}", *(f"video: {v}" for v in videos)]:
        console.print(line, highlight=False, markup=False, soft_wrap=True)


def _record_videos(
    results: list[Evaluation],
    video: Path | None,
    episodes: int,
    seed: int,
    actor: str | None,
    checkpoint: str,
    view: str,
) -> list[Path]:
    """``--video``: each run's first episodes (several runs: one file each, beside it)."""
    from etgl_cli.api import load_agent

    videos = []
    for result in results if video is not None else []:
        assert video is not None
        target = video.with_name(f"{video.stem}-{result.run_dir.name}{video.suffix}")
        agent = load_agent(result.run_dir, actor, checkpoint, "evaluate")
        source = (result.run_dir, checkpoint, actor)
        path = target if len(results) > 1 else video
        videos.append(record_video(agent, path, episodes, seed, view, source))
    return videos


def _load_agents(run_dirs: list[Path], actor: str | None, checkpoint: str) -> list[Agent]:
    """Each run's agent, so a run without the checkpoint asked for is refused before
    anything is printed or evaluated."""
    from etgl_cli.api import load_agent

    agents = [load_agent(run_dir, actor, checkpoint, "evaluate") for run_dir in run_dirs]
    for agent in agents:
        warn_passed_over(agent)
    return agents


def _evaluate_all(
    agents: list[Agent], episodes: int, seed: int, signals: StopSignal
) -> list[Evaluation]:
    """Each run's evaluation, under a progress bar with an ETA (on a terminal); a signal
    stops them (the runs not reached are left out)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    progress = Progress(
        TextColumn("evaluate"),
        BarColumn(bar_width=20),
        MofNCompleteColumn(),
        TextColumn("episodes"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    )
    task = progress.add_task("evaluate", total=len(agents) * episodes)
    results: list[Evaluation] = []
    with progress:
        for agent in agents:
            results.append(
                evaluate_agent(agent, episodes, seed, signals, lambda: progress.advance(task))
            )
            if signals.received is not None:
                break
    return results


def _say_interrupted(
    signum: int, results: list[Evaluation], not_evaluated: int, written: list[Path]
) -> None:
    """What an interrupted evaluate kept, on stderr; exit 130 (SIGINT) or 143 (SIGTERM)."""
    from rich.console import Console

    held = "; ".join(
        f"'{r.run_dir}' holds {len(r.episodes):,} of {r.requested or len(r.episodes):,} episodes"
        for r in results
    )
    kept = (
        f"it wrote the episodes that finished ({held}; each interval is that of the episodes "
        f"held) to {', '.join(sorted({str(p.parent) for p in written}))}"
        if results
        else "no episode had finished, so nothing was written"
    )
    rest = f"; not evaluated: {plural(not_evaluated, 'run')}" if results and not_evaluated else ""
    Console(stderr=True).print(
        f"etgl evaluate was interrupted ({signal_name(signum)}): {kept}{rest}. Run it again "
        "for the full count.",
        highlight=False,
        markup=False,
        soft_wrap=True,
    )
    raise typer.Exit(128 + signum)


def warn_passed_over(agent: Any) -> None:
    """A damaged newer checkpoint the agent's load passed over, on stderr (as --resume)."""
    from rich.console import Console

    for problem in getattr(agent, "passed_over", []):
        Console(stderr=True).print(
            f"warning: '{agent.run_dir}': {problem}; evaluating the previous checkpoint "
            f"({agent.checkpoint}, {agent.checkpoint_frames:,} frames) instead.",
            highlight=False,
            markup=False,
            soft_wrap=True,
        )
