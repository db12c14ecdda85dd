"""A population: K seeds of one config trained in one process (``etgl train --seeds 0..9``).

Each member is a ``Trial`` of its own (its env, explorer, buffer, random streams and run
folder, the files of a single run), and runs its episodes as the single run of its seed does.
Only the update phase is shared: after every member's episode, the members' DDPG, TD3 or SAC
updates run as one stacked update (``algorithms/population.py``), round by round, each member
with its own batches, targets and Adam state; a member with fewer updates due is masked. Then
the networks and Adam states are written back, so every member acts, evaluates and checkpoints
as its single run, and a member's folder resumes alone with ``--resume``.

A signal checkpoints every member and stops them all (one handler for the whole population;
a second signal stops them at once, and every member's status is written whatever follows); a
member whose losses go non-finite stops alone (``failed``, its last checkpoint kept), the others
go on. ``train_population`` and ``resume_population_folder`` are ``etgl train --seeds`` and
``--resume`` of a population folder, from the parsed flags to the members' table.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack, closing, nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from etgl_cli import registry
from etgl_cli.algorithms.population import STACKED, stacked_population
from etgl_cli.config import SECTIONS, RunConfig
from etgl_cli.errors import UserError
from etgl_cli.options import seeds_text
from etgl_cli.population_stops import say_failed, say_if_finished, say_interrupted
from etgl_cli.records import PopulationProgress
from etgl_cli.runfolder.files import check_new_population_dir
from etgl_cli.runfolder.folder import RunFolder
from etgl_cli.signals import StopSignal
from etgl_cli.trial import Trial
from etgl_cli.trial_open import open_trial
from etgl_cli.trial_state import TrialResult
from etgl_cli.trial_stops import NonFiniteError, TrialFailed, TrialInterrupted
from etgl_cli.update_phase import check_losses, due_batches
from etgl_cli.wording import plural

if TYPE_CHECKING:
    from rich.console import Console


def member_config(config: RunConfig, seed: int) -> RunConfig:
    return RunConfig.model_validate({**config.model_dump(mode="json"), "seed": seed})


def check_population(config: RunConfig, seeds: list[int]) -> None:
    if len(set(seeds)) != len(seeds):
        raise UserError(f"--seeds {seeds}: a seed is given twice; give each seed once.")
    check_stackable(config, "--seeds trains a population", "Use --seed for one run at a time.")


DEVICES = ("cpu", "cuda")


def check_device(device: str) -> None:
    """Where a population's stacked update can run here; else one paragraph."""
    if device not in DEVICES:
        raise UserError(f"--device {device!r}: give one of {', '.join(DEVICES)}.")
    if device == "cuda" and not torch.cuda.is_available():
        build = (
            "a CPU-only build"
            if torch.version.cuda is None
            else f"built for CUDA {torch.version.cuda}"
        )
        raise UserError(
            f"--device cuda: torch {torch.__version__} ({build}) sees no CUDA GPU on this "
            "machine. Run on a machine with an NVIDIA GPU and a CUDA build of torch, or leave "
            "--device out (the update then runs on the CPU)."
        )


def check_stackable(config: RunConfig, what: str, instead: str) -> None:
    """A population needs an algorithm with a stacked update; else one paragraph."""
    algo = registry.get(SECTIONS["algo"], config.algo["name"]).obj
    if algo not in STACKED:
        stacked = ", ".join(sorted(k.__name__ for k in STACKED))
        raise UserError(
            f"{what} by stacking its members' updates, which exists for {stacked}; the "
            f"algorithm here is '{config.algo['name']}'. {instead}"
        )


class Population:
    """K trials of one config (seeds differ) with their DDPG updates stacked."""

    def __init__(self, trials: list[Trial], device: str = "cpu") -> None:
        self.trials = trials
        signals = StopSignal()  # one for all: a signal stops every member, whichever took it
        for trial in trials:
            trial.folder.signals = signals
        self.signals = signals
        self.stacked = stacked_population([t.comps.algo for t in trials], device)
        self.on_cpu = self.stacked.device.type == "cpu"
        self.failed: dict[Path, str] = {}
        self.results: list[TrialResult] = []  # the finished members' so far

    @classmethod
    def start(
        cls,
        config: RunConfig,
        seeds: list[int],
        run_dirs: list[Path],
        sinks: list[list[Any]] | None = None,
        *,
        unique: bool = False,
        device: str = "cpu",
    ) -> Population:
        """The members' trials (``run_dirs``: one each; ``unique``: a taken name gets a
        suffix), every check made before the first folder is written; ``device``: where the
        stacked update runs (acting, envs and explorers stay on the CPU)."""
        check_population(config, seeds)
        check_device(device)
        for run_dir in run_dirs if not unique else []:
            RunFolder.check_new(run_dir)
        trials: list[Trial] = []
        try:
            for k, (seed, run_dir) in enumerate(zip(seeds, run_dirs, strict=True)):
                extra = sinks[k] if sinks else []
                trials.append(
                    Trial.start(member_config(config, seed), run_dir, extra, unique=unique)
                )
            return cls(trials, device)
        except BaseException:  # member k failed to start: members 0..k-1 leave nothing behind
            for trial in trials:
                trial.folder.discard()
            raise

    def run(self, progress: PopulationProgress | None = None) -> list[TrialResult]:
        """Every member to its ``schedule.frames``; the finished members' results (a failed
        member's error is in ``failed``). A signal raises the first member's
        ``TrialInterrupted`` after every running member checkpointed. ``progress``: shown
        after each round of episodes (output only)."""
        names = [t.run_dir.name for t in self.trials]
        for trial in self.trials:
            trial._session_start, trial._wall_before = time.perf_counter(), trial.state.wall_s
            # run.json says whose updates this session stacked with (a single run's drops it)
            trial.folder.status.update(population=names)
        results = self.results
        # One handler for the whole population, around every member's session: whatever
        # the signals, each member's status is written as the sessions end.
        with self.signals.catching(), ExitStack() as sessions:
            for trial in self.trials:
                sessions.enter_context(trial.folder.writing(lambda t=trial: t.state.frames))
            active = [t for t in self.trials if t.state.frames < t.config.schedule.frames]
            # evaluations a signal cut short run first, as they would have
            self._after_episodes([t for t in active if t.state.frames >= t.state.next_eval])
            active = [t for t in active if t.run_dir not in self.failed]
            if progress is not None:  # its clock and its evaluation rounds start here
                self._show(progress, len(active))
            while active:
                lengths = self._each(active, Trial.run_episode)  # Algorithm 2, each
                active = self._update_phase(active, lengths)  # Algorithm 3, stacked
                self._stop_all_if_signalled(active)
                self._after_episodes(active)
                done = [t for t in active if t.state.frames >= t.config.schedule.frames]
                results.extend(self._each(done, Trial.end_run).values())
                active = [t for t in active if t.state.frames < t.config.schedule.frames]
                if progress is not None:
                    self._show(progress, len(active))
        return results

    def _show(self, progress: PopulationProgress, running: int) -> None:
        """The members' frames together, their last evaluations (a failed member's left out)."""
        going = [t for t in self.trials if t.run_dir not in self.failed]
        total = sum(t.config.schedule.frames for t in going)
        total += sum(t.state.frames for t in self.trials if t.run_dir in self.failed)
        progress.show_members(
            frames=sum(t.state.frames for t in self.trials),
            total=total,
            running=running,
            successes=[t.state.evals[-1][0] for t in going if t.state.evals],
            eval_rounds=min((len(t.state.evals) for t in going), default=0),
        )

    def outcomes(self) -> dict[Path, TrialResult | str]:
        """Member folder -> its ``TrialResult``, or the error it failed with, for every member
        that ended (a member a signal stopped is missing)."""
        ended: dict[Path, TrialResult | str] = {r.run_dir: r for r in self.results}
        ended.update(self.failed)
        return ended

    def _each(self, members: list[Trial], step: Callable[[Trial], Any]) -> dict[int, Any]:
        """``step(member)`` for every member, by ``id``. A member whose run folder cannot be
        written stops alone (``failed``, as its single run would) and leaves ``members``."""
        done = {}
        for trial in list(members):
            try:
                done[id(trial)] = step(trial)
            except OSError as err:
                self.failed[trial.run_dir] = trial.folder.write_failed(err)
                members.remove(trial)
        return done

    def _update_phase(self, active: list[Trial], lengths: dict[int, int]) -> list[Trial]:
        """Each member's due mini-batches, one stacked update per round; members whose
        losses went non-finite leave (failed), the rest are returned."""
        due = {
            id(t): due_batches(t.comps, t.state, t.config.schedule, lengths[id(t)]) for t in active
        }
        rounds = max((len(b) for b in due.values()), default=0)
        if not rounds:
            return active
        started = time.perf_counter()
        for r in range(rounds):
            if self.signals.give_up(started, r, rounds):  # as a single run's update phase
                raise active[0].folder.interrupted(active[0].state.frames, checkpointed=False)
            samples: list[Any] = [None] * len(self.trials)
            targets: list[Any] = [None] * len(self.trials)
            for k, trial in enumerate(self.trials):
                batches = due.get(id(trial), [])
                if r < len(batches):
                    samples[k] = trial.comps.relabel.relabel(batches[r])
                    targets[k] = trial.comps.returns.targets(samples[k])
            for k, stats in enumerate(self.stacked.update(targets)):
                if stats is not None:
                    self.trials[k].updated(samples[k], stats if self.on_cpu else _on_cpu(stats))
        self.stacked.write_back()
        going = []
        for trial in active:
            try:
                if due[id(trial)]:
                    check_losses(trial.state, trial.folder.kept)
                going.append(trial)
            except NonFiniteError as err:  # this member alone stops, as its single run would
                trial.folder.status.try_update("failed", error=str(err))
                self.failed[trial.run_dir] = str(err)
        return going

    def _after_episodes(self, active: list[Trial]) -> None:
        """Each member's evaluation and checkpoint that are due. A signal (in one member's
        evaluation, say) stops every member, each checkpointed where it is."""
        stops: dict[int, TrialInterrupted] = {}
        for trial in list(active):
            try:
                trial.after_episode()
            except TrialInterrupted as stop:  # it checkpointed itself
                stops[id(trial)] = stop
            except OSError as err:  # as in _each
                self.failed[trial.run_dir] = trial.folder.write_failed(err)
                active.remove(trial)
        if stops:
            self._stop_all_if_signalled([t for t in active if id(t) not in stops])
            raise next(iter(stops.values()))

    def _stop_all_if_signalled(self, active: list[Trial]) -> None:
        """A signal: every member in ``active`` checkpoints and stops."""
        if self.signals.received is None:
            return
        self._each(active, Trial.checkpoint)
        stops = [trial.folder.interrupted(trial.state.frames, True) for trial in active]
        if stops:
            raise stops[0]


def _on_cpu(stats: dict[str, Any]) -> dict[str, Any]:
    """A member's update statistics from the GPU: the buffer's feedback and the loss sums
    are numpy and floats on the CPU."""
    return {k: v.cpu() if isinstance(v, torch.Tensor) else v for k, v in stats.items()}


def run_or_resume_population(
    members: list[tuple[RunConfig, Path]],
    frames: int | None = None,
    device: str = "cpu",
    progress: PopulationProgress | None = None,
) -> tuple[dict[Path, Any], TrialInterrupted | None]:
    """Each member's folder as ``run_or_resume`` has it, the unfinished members trained as one
    population (``frames``: a new, larger total; ``progress``: shown as it trains). Returns
    member folder -> its ``TrialResult`` or the error (a string) it failed with, for every
    member that ended, and the signal's ``TrialInterrupted`` if one stopped the population
    (every running member checkpointed; those are missing from the outcomes)."""
    check_device(device)
    outcomes: dict[Path, Any] = {}
    trials: list[Trial] = []
    try:
        for config, run_dir in members:
            opened = open_trial(config, run_dir, frames=frames)
            if isinstance(opened, Trial):
                trials.append(opened)
            else:
                outcomes[run_dir] = opened
    except BaseException:
        for trial in trials:
            trial.folder.release()
        raise
    if not trials:
        return outcomes, None
    population = Population(trials, device)
    stopped = None
    try:
        with closing(progress) if progress is not None else nullcontext():
            population.run(progress)
    except TrialInterrupted as stop:
        stopped = stop
    outcomes.update(population.outcomes())
    return outcomes, stopped


# --------------------------------------------------------------------------- etgl train --seeds
# The command's steps (``cli.train`` parses the flags): start or resume, run, say how it ended.


def member_run_dirs(config: RunConfig, seeds: list[int], out: str | None) -> list[Path]:
    """Each member's run folder: ``OUT/s<seed>``, else the name its single run would get."""
    from etgl_cli.runfolder.run_config import default_run_dir

    if out:
        return [Path(out) / f"s{seed}" for seed in seeds]
    return [default_run_dir(config.model_copy(update={"seed": seed})) for seed in seeds]


def train_population(
    config: RunConfig,
    seeds: list[int],
    out: str | None,
    device: str,
    quiet: bool,
    console: Console,
    err_console: Console,
    note: str | None = None,
) -> int:
    """``etgl train --seeds``: the members' run folders, one population run, a table of the
    members (``out``: their shared folder); the exit code. ``note``: printed once it starts."""
    dirs = member_run_dirs(config, seeds, out)
    if out:
        check_new_population_dir(Path(out), dirs)
    population = Population.start(config, seeds, dirs, unique=out is None, device=device)
    if note:
        err_console.print(note, markup=False, highlight=False, soft_wrap=True)
    if not quiet:
        console.print(
            f"[bold]etgl train[/] a population of {plural(len(seeds), 'seed')} "
            f"({seeds_text(seeds)}) of env={config.env['name']} "
            f"preset={config.preset} frames={config.schedule.frames:,} -> "
            f"{', '.join(str(t.run_dir) for t in population.trials)}",
            highlight=False,
            soft_wrap=True,  # one line in a log, as a single run's header
        )
    progress = None if quiet else PopulationProgress(len(seeds), console=console)
    try:
        with closing(progress) if progress is not None else nullcontext():
            population.run(progress)  # the live line ends before the table or the message
    except TrialInterrupted as stop:
        return say_interrupted(stop, Path(out) if out else None, err_console, dirs)
    except TrialFailed as failure:  # a fault outside any one member's step
        return say_failed(failure, err_console)
    run_dirs = [t.run_dir for t in population.trials]
    return report_population(run_dirs, population.outcomes(), out, console, err_console)


def resume_population_folder(
    folder: Path,
    members: list[Path],
    frames: int | None,
    device: str,
    console: Console,
    err_console: Console,
    quiet: bool = False,
) -> int:
    """``--resume DIR`` of a population folder: its unfinished members as one population;
    the exit code."""
    from etgl_cli.config import population_key
    from etgl_cli.runfolder.run_config import load_run_config

    configs = [load_run_config(d) for d in members]
    if len({population_key(c) for c in configs}) != 1:
        raise UserError(
            f"--resume '{folder}': its run folders ({', '.join(d.name for d in members)}) hold "
            "runs of different configs, not one population; resume each with --resume FOLDER."
        )
    if say_if_finished(folder, members, frames, console):
        return 0
    console.print(
        f"[bold]etgl train --resume[/] {folder}: a population of {plural(len(members), 'member')} "
        f"({', '.join(d.name for d in members)})",
        highlight=False,
        soft_wrap=True,
    )
    try:
        pairs = list(zip(configs, members, strict=True))
        progress = None if quiet else PopulationProgress(len(members), console=console)
        outcomes, stopped = run_or_resume_population(pairs, frames, device, progress)
    except TrialFailed as failure:
        return say_failed(failure, err_console)
    if stopped is not None:
        return say_interrupted(stopped, folder, err_console, members)
    return report_population(members, outcomes, folder, console, err_console)


MEMBER_COLUMNS = ("seed", "final eval success", "best", "frames", "run folder")


def report_population(
    run_dirs: list[Path],
    outcomes: dict[Path, Any],
    folder: Path | str | None,
    console: Console,
    err_console: Console,
) -> int:
    """The members' table (a failed member: its error below it), also ``folder``/population.csv
    where the members share a folder, and their curves; the exit code (1: a member failed)."""
    import csv
    import io

    from rich.table import Table

    from etgl_cli.plots import plot_success_curve
    from etgl_cli.runfolder.files import atomic_write

    table = Table(title=f"etgl train: a population of {plural(len(run_dirs), 'seed')}")
    for column in MEMBER_COLUMNS:
        table.add_column(column, justify="left" if column == "run folder" else "right")
    rows = []
    for run_dir in run_dirs:
        plot_success_curve(run_dir)
        rows.append(_member_row(run_dir, outcomes.get(run_dir)))
    for row in rows:
        table.add_row(*row[:3], f"{int(row[3]):,}" if row[3] != "-" else "-", row[4])
    console.print(table)
    if folder is not None:
        text = io.StringIO()
        csv.writer(text).writerows([MEMBER_COLUMNS, *rows])
        atomic_write(Path(folder) / "population.csv", text.getvalue())
    failed = {d: e for d, e in outcomes.items() if isinstance(e, str)}
    for run_dir, error in failed.items():
        err_console.print(f"error: {run_dir}: {error}", markup=False, highlight=False)
    return 1 if failed else 0


def _member_row(run_dir: Path, result: TrialResult | str | None) -> tuple[str, ...]:
    """One member's row of population.csv (its seed from its own config)."""
    from etgl_cli.runfolder.run_config import load_run_config

    seed = str(load_run_config(run_dir).seed)
    if result is None or isinstance(result, str):
        return (seed, "failed", "-", "-", str(run_dir))
    frames = str(result.frames)
    return (seed, f"{result.final_success:.3f}", f"{result.best_success:.3f}", frames, str(run_dir))


__all__ = [
    "Population",
    "check_population",
    "resume_population_folder",
    "run_or_resume_population",
    "train_population",
]
