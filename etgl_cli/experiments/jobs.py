"""What a sweep's executors run: a job (one trial, or a population of trials run as one,
``--population K``) as plain data, and ``run_unit``, the one call every executor makes for a job
wherever it runs (this process, a local trial process, a Ray task). Plain data in and out, so
nothing unpicklable crosses a process or a node; a trial's own failure is an outcome, never an
exception."""

from __future__ import annotations

import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from etgl_cli.errors import UserError


@dataclass
class Job:
    """One trial as an executor sees it: plain data only."""

    id: str
    config: dict[str, Any]  # RunConfig.model_dump(mode="json")
    run_dir: str  # absolute: a Ray worker (or another node) need not share this cwd

    @property
    def trials(self) -> list[Job]:
        return [self]


@dataclass
class PopulationJob:
    """Trials of one config but the seed, run as one population in one process (one task)."""

    members: list[Job]
    device: str = "cpu"  # where its stacked update runs

    @property
    def id(self) -> str:
        return self.members[0].id

    @property
    def trials(self) -> list[Job]:
        return self.members


Unit = Job | PopulationJob


class Reporter(Protocol):
    """What an executor tells the sweep (``sweep_progress.SweepProgress``)."""

    console: Any

    def started(self, ident: str) -> None: ...

    def finished(self, ident: str, job: dict[str, Any]) -> None: ...


def run_unit(unit: Unit) -> dict[str, dict[str, Any]]:
    """``run_trial_job`` of a trial, or of every member of a population: trial id -> outcome."""
    if isinstance(unit, Job):
        return {unit.id: run_trial_job(unit.config, unit.run_dir)}
    return run_population_job(unit.members, unit.device)


def run_population_job(members: list[Job], device: str = "cpu") -> dict[str, dict[str, Any]]:
    """The members as one population; each member's outcome as ``run_trial_job`` gives it (a
    signal: the members still running are ``interrupted``, each checkpointed)."""
    from etgl_cli.config import RunConfig
    from etgl_cli.population import run_or_resume_population
    from etgl_cli.trial_state import TrialResult
    from etgl_cli.trial_stops import TrialFailed

    try:
        pairs = [(RunConfig.model_validate(j.config), Path(j.run_dir)) for j in members]
        outcomes, stopped = run_or_resume_population(pairs, device=device)
    except KeyboardInterrupt:
        return {j.id: stopped_early(j.run_dir) for j in members}
    except (UserError, TrialFailed) as err:
        return {j.id: {"status": "failed", "error": str(err)} for j in members}
    except Exception as err:
        return {j.id: {"status": "failed", "error": _with_traceback(err)} for j in members}
    done: dict[str, dict[str, Any]] = {}
    for job in members:
        outcome = outcomes.get(Path(job.run_dir))
        if isinstance(outcome, TrialResult):
            done[job.id] = {"status": "finished", "summary": outcome.as_dict()}
        elif isinstance(outcome, str):
            done[job.id] = {"status": "failed", "error": outcome}
        else:
            error = f"interrupted with its population: {stopped}" if stopped else "interrupted"
            done[job.id] = {"status": "interrupted", "error": error}
            if stopped:
                done[job.id]["signal"] = stopped.signum
    return done


def run_trial_job(config: dict[str, Any], run_dir: str) -> dict[str, Any]:
    """Run (or resume, or read back) one trial wherever this is called: in this process, a
    local trial process or a Ray task. Plain data in and out, so nothing unpicklable crosses.

    Returns ``{"status": "finished", "summary": {...}}``, or ``"failed"`` / ``"interrupted"``
    with ``"error"``; it never raises for a trial's own failure.
    """
    from etgl_cli import trial_open
    from etgl_cli.config import RunConfig
    from etgl_cli.trial_stops import TrialFailed, TrialInterrupted

    try:
        result = trial_open.run_or_resume(RunConfig.model_validate(config), Path(run_dir))
        return {"status": "finished", "summary": result.as_dict()}
    except TrialInterrupted as err:
        return {"status": "interrupted", "error": str(err), "signal": err.signum}
    except KeyboardInterrupt:  # a signal before the trial's own handlers were installed
        return stopped_early(run_dir)
    except (UserError, TrialFailed) as err:
        return {"status": "failed", "error": str(err)}
    except Exception as err:
        return {"status": "failed", "error": _with_traceback(err)}


def _with_traceback(err: Exception) -> str:
    """An unexpected error's outcome text: its line, then its traceback (for errors/ID.txt)."""
    lines = traceback.format_exception(type(err), err, err.__traceback__)
    return f"{type(err).__name__}: {err}\n\n{''.join(lines)}"


def stopped_early(run_dir: str) -> dict[str, Any]:
    """A trial stopped before it ran (or before its handlers were set): pending if it never
    wrote its run folder, else interrupted (it resumes from whatever checkpoint it has)."""
    from etgl_cli.runfolder.status import read_status

    started = read_status(Path(run_dir)) is not None
    return {"status": "interrupted" if started else "pending", "error": "interrupted"}
