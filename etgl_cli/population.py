"""A population: K seeds of one config trained in one process (``etgl train --seeds 0..9``).

Each member is a ``Trial`` of its own (its env, explorer, buffer, random streams and run
folder, the files of a single run), and runs its episodes as the single run of its seed does.
Only the update phase is shared: after every member's episode, the members' DDPG, TD3 or SAC
updates run as one stacked update (``algorithms/population.py``), round by round, each member
with its own batches, targets and Adam state; a member with fewer updates due is masked. Then
the networks and Adam states are written back, so every member acts, evaluates and checkpoints
as its single run, and a member's folder resumes alone with ``--resume``.

A signal checkpoints every member and stops them all; a member whose losses go non-finite stops
alone (``failed``, its last checkpoint kept), the others go on.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import torch

from etgl_cli import registry
from etgl_cli.algorithms.population import STACKED, stacked_population
from etgl_cli.config import SECTIONS, RunConfig
from etgl_cli.errors import UserError
from etgl_cli.runfolder.folder import RunFolder
from etgl_cli.signals import StopSignal
from etgl_cli.trial import Trial, TrialResult
from etgl_cli.trial_stops import NonFiniteError, TrialInterrupted


def parse_seeds(text: str) -> list[int]:
    """``0..9`` (inclusive) or ``0,3,5`` -> the seeds."""
    try:
        if ".." in text:
            low, high = (int(part) for part in text.split("..", 1))
            seeds = list(range(low, high + 1))
        else:
            seeds = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0:
        raise UserError(
            f"--seeds '{text}' is not a list of seeds; write a range such as 0..9 (both ends "
            "included) or a list such as 0,3,5 (seeds are whole numbers >= 0)."
        )
    return seeds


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

    def run(self) -> list[TrialResult]:
        """Every member to its ``schedule.frames``; the finished members' results (a failed
        member's error is in ``failed``). A signal raises the first member's
        ``TrialInterrupted`` after every running member checkpointed."""
        names = [t.run_dir.name for t in self.trials]
        for trial in self.trials:
            trial._session_start, trial._wall_before = time.perf_counter(), trial.state.wall_s
            # run.json says whose updates this session stacked with (a single run's drops it)
            trial.folder.status.update(population=names)
        results = self.results
        with ExitStack() as sessions:
            for trial in self.trials:
                sessions.enter_context(trial.folder.writing(lambda t=trial: t.state.frames))
            active = [t for t in self.trials if t.state.frames < t.config.schedule.frames]
            # evaluations a signal cut short run first, as they would have
            self._after_episodes([t for t in active if t.state.frames >= t.state.next_eval])
            active = [t for t in active if t.run_dir not in self.failed]
            while active:
                lengths = self._each(active, Trial.run_episode)  # Algorithm 2, each
                active = self._update_phase(active, lengths)  # Algorithm 3, stacked
                self._stop_all_if_signalled(active)
                self._after_episodes(active)
                done = [t for t in active if t.state.frames >= t.config.schedule.frames]
                results.extend(self._each(done, Trial.end_run).values())
                active = [t for t in active if t.state.frames < t.config.schedule.frames]
        return results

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
        due = {id(t): t.due_batches(lengths[id(t)]) for t in active}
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
                    trial._check_losses()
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
    members: list[tuple[RunConfig, Path]], frames: int | None = None, device: str = "cpu"
) -> tuple[dict[Path, Any], TrialInterrupted | None]:
    """Each member's folder as ``run_or_resume`` has it, the unfinished members trained as one
    population (``frames``: a new, larger total). Returns member folder -> its ``TrialResult``
    or the error (a string) it failed with, for every member that ended, and the signal's
    ``TrialInterrupted`` if one stopped the population (every running member checkpointed;
    those are missing from the outcomes)."""
    from etgl_cli.trial import open_trial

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
        population.run()
    except TrialInterrupted as stop:
        stopped = stop
    outcomes.update({r.run_dir: r for r in population.results})
    outcomes.update(population.failed)
    return outcomes, stopped


__all__ = [
    "Population",
    "check_population",
    "parse_seeds",
    "run_or_resume_population",
]
