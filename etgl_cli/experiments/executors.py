"""Executors of a sweep: where its trials run, one trial (or one population of trials,
``--population K``) per task (``sweep.py`` plans them).

- ``InProcessExecutor`` (``workers=1``): one after another in this process's main thread, so
  each trial's own SIGINT/SIGTERM handlers work.
- ``LocalPoolExecutor`` (``workers=N``): a fresh process per trial, at most N at once, forked
  from a ``forkserver`` that imported torch once (not ``fork``: torch and threads), with one
  torch/OpenMP/MKL thread each. A trial that raises reports ``failed`` with its error; a
  process that dies (killed, out of memory) is ``failed`` too, and neither touches the others.
  (A ``ProcessPoolExecutor`` would not do: one dead worker breaks the whole pool, fails every
  running trial and terminates their workers; and a worker reused across trials carries one
  trial's process state into the next.)
- ``RayExecutor``: one Ray task per trial (``num_cpus=1``) on a local Ray instance, or with an
  address on an existing cluster (``ray start --head`` / ``ray start --address=...``); Ray is
  imported only here.

Signals: the sweep's handler only counts SIGINT/SIGTERM and passes them on, one per trial per
signal: the first makes each running trial checkpoint at its next episode boundary, a second
stops them at once (keeping their last checkpoints), a third (local) is SIGKILL; no new trial
starts. Local trial processes run in their own sessions, so a terminal's Ctrl-C reaches only
the sweep, and each one stops by itself (SIGTERM, so it checkpoints) when the sweep process
dies, however it dies.

Every executor calls ``run_unit``: ``run_trial_job`` (the trial's ``run_or_resume``) or, for a
population, ``run_population_job``; plain data in and out, so nothing unpicklable crosses a
process or a node.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Protocol

from etgl_cli.errors import UserError

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
# Modules the forkserver imports once, so a trial process starts in milliseconds, not seconds
# (torch._dynamo is not among them: etgl builds no torch.optim optimiser, which would import it).
PRELOAD = [
    "torch",
    "gymnasium",
    "etgl_cli.config",
    "etgl_cli.build",
    "etgl_cli.trial_open",
    "etgl_cli.experiments.executors",
]
POLL_S = 1.0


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


# --------------------------------------------------------------------------- one trial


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
        return {j.id: _stopped_early(j.run_dir) for j in members}
    except (UserError, TrialFailed) as err:
        return {j.id: {"status": "failed", "error": str(err)} for j in members}
    except Exception as err:
        lines = traceback.format_exception(type(err), err, err.__traceback__)
        error = f"{type(err).__name__}: {err}\n\n{''.join(lines)}"
        return {j.id: {"status": "failed", "error": error} for j in members}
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
        return {"status": "interrupted", "error": str(err)}
    except KeyboardInterrupt:  # a signal before the trial's own handlers were installed
        return _stopped_early(run_dir)
    except (UserError, TrialFailed) as err:
        return {"status": "failed", "error": str(err)}
    except Exception as err:
        lines = traceback.format_exception(type(err), err, err.__traceback__)
        return {"status": "failed", "error": f"{type(err).__name__}: {err}\n\n{''.join(lines)}"}


def _stopped_early(run_dir: str) -> dict[str, Any]:
    """A trial stopped before it ran (or before its handlers were set): pending if it never
    wrote its run folder, else interrupted (it resumes from whatever checkpoint it has)."""
    from etgl_cli.runfolder.status import read_status

    started = read_status(Path(run_dir)) is not None
    return {"status": "interrupted" if started else "pending", "error": "interrupted"}


def _trial_process_main(unit: Unit, result: Connection, sweep_alive: Connection) -> None:
    """Body of a local trial process (forked from the forkserver)."""
    # Its own session: a terminal's Ctrl-C (or hang-up) reaches only the sweep, which forwards
    # one SIGINT per trial; and with the kernel's autogroup scheduling (on by default) each
    # trial gets a session's fair share of the CPU, as N separate jobs would. In the sweep's
    # session, N trials would share one share: 0.85x instead of 1.89x for 2 workers on this
    # loaded 2-core machine.
    os.setsid()
    for var in THREAD_VARS:
        os.environ[var] = "1"
    import torch

    torch.set_num_threads(1)  # the trial sets config.torch_threads again
    threading.Thread(target=_stop_when_sweep_dies, args=(sweep_alive,), daemon=True).start()
    outcomes = run_unit(unit)
    with contextlib.suppress(OSError):
        result.send(outcomes)


def _stop_when_sweep_dies(sweep_alive: Connection) -> None:
    """The sweep never writes to this pipe: it ends only when the sweep process is gone. Then
    SIGTERM makes the trial checkpoint at its next episode boundary and stop."""
    with contextlib.suppress(EOFError, OSError):
        sweep_alive.recv()
    os.kill(os.getpid(), signal.SIGTERM)


# --------------------------------------------------------------------------- executors


class TrialExecutor(Protocol):
    def describe(self) -> str:
        """Where the trials run, for the sweep's first line."""
        ...

    def run(self, jobs: list[Unit], progress: Reporter) -> bool:
        """Run ``jobs`` (trials or populations), reporting each trial to ``progress``; True
        when stopped by a signal."""
        ...

    def close(self) -> None:
        """Release what the executor started (a local Ray instance)."""
        ...


def make_executor(
    workers: int | None, executor: str, ray_address: str | None, log: Path | None = None
) -> TrialExecutor:
    """``workers`` None: one per core (local) or the cluster's CPUs (Ray). ``log``: where Ray's
    own output goes (kept off the terminal), written once its folder exists."""
    if executor == "ray":
        return RayExecutor(workers, ray_address, log)
    count = workers or os.cpu_count() or 1
    return InProcessExecutor() if count == 1 else LocalPoolExecutor(count)


class NothingToRun:
    def describe(self) -> str:
        return "no executor (nothing to run)"

    def run(self, jobs: list[Unit], progress: Reporter) -> bool:
        return False

    def close(self) -> None:
        pass


class InProcessExecutor:
    """``workers=1``: trials one after another in this process (its main thread, so each
    trial's own SIGINT/SIGTERM handlers work)."""

    def describe(self) -> str:
        return "this process (1 worker)"

    def run(self, jobs: list[Unit], progress: Reporter) -> bool:
        with _signal_handlers(_raise_keyboard_interrupt, (signal.SIGTERM,)):
            for unit in jobs:
                try:
                    for job in unit.trials:
                        progress.started(job.id)
                    outcomes = run_unit(unit)
                except KeyboardInterrupt:
                    outcomes = {j.id: _stopped_early(j.run_dir) for j in unit.trials}
                for job in unit.trials:
                    progress.finished(job.id, outcomes[job.id])
                if any(o["status"] in ("interrupted", "pending") for o in outcomes.values()):
                    return True  # stopped by a signal
        return False

    def close(self) -> None:
        pass


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def _signal_handlers(
    handler: Callable[[int, Any], None], signals: tuple[signal.Signals, ...]
) -> Iterator[None]:
    """Install ``handler`` for ``signals`` (main thread only; elsewhere leave them)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, handler) for sig in signals}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


class _StopRequests:
    """SIGINT/SIGTERM handler of a sweep whose trials run elsewhere: counts the signals and
    calls ``on_signal`` (which only sends signals on), never raises, so the sweep's own
    bookkeeping is never cut in half."""

    def __init__(self, on_signal: Callable[[], None] | None = None) -> None:
        self.count = 0
        self.announced = 0
        self.on_signal = on_signal

    def __call__(self, signum: int, frame: Any) -> None:
        self.count += 1
        if self.on_signal is not None:
            self.on_signal()

    def first_news(self) -> bool:
        """True once, after the first signal (for the one 'stopping' line)."""
        fresh = self.count > 0 and self.announced == 0
        self.announced = self.count
        return fresh


@dataclass
class _TrialProcess:
    job: Unit
    process: Any
    result: Connection
    outcome: dict[str, dict[str, Any]] | None = None  # trial id -> outcome
    signals_sent: int = 0


class LocalPoolExecutor:
    """A fresh process per trial, at most ``workers`` at once, forked from a forkserver that
    imported torch once (single-threaded); each death is the dead trial's alone."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.running: dict[str, _TrialProcess] = {}
        self.stops = _StopRequests(self._forward)
        self._forwarding = False

    def describe(self) -> str:
        return f"{self.workers} local worker processes"

    def run(self, jobs: list[Unit], progress: Reporter) -> bool:
        ctx = process_context()
        alive_read, alive_write = ctx.Pipe(duplex=False)
        queue = list(jobs)
        running, stops = self.running, self.stops
        try:
            with _signal_handlers(stops, (signal.SIGINT, signal.SIGTERM)):
                while (queue and not stops.count) or running:
                    while queue and not stops.count and len(running) < self.workers:
                        job = queue.pop(0)
                        for member in job.trials:
                            progress.started(member.id)
                        running[job.id] = start_trial_process(ctx, job, alive_read)
                    self._forward()  # a trial started as a signal arrived gets it too
                    handles = [t.result for t in running.values()]
                    handles += [t.process.sentinel for t in running.values()]
                    wait(handles, timeout=POLL_S)
                    for ident, trial in list(running.items()):
                        if self._collect(trial):
                            del running[ident]
                            for member in trial.job.trials:
                                progress.finished(member.id, (trial.outcome or {})[member.id])
                    if stops.first_news() and running:
                        progress.console.print(
                            f"stopping: {len(running)} running trial(s) checkpoint at their "
                            "next episode boundary; Ctrl-C again stops them at once (keeping "
                            "their last checkpoints).",
                            highlight=False,
                        )
        finally:
            for trial in running.values():  # only on a bug in this loop: leave none behind
                with contextlib.suppress(OSError):
                    trial.process.kill()
            alive_write.close()
            alive_read.close()
        return stops.count > 0

    @staticmethod
    def _collect(trial: _TrialProcess) -> bool:
        """Read the trial's outcome if it sent one; True once its process has ended."""
        if trial.outcome is None and trial.result.poll():
            with contextlib.suppress(EOFError, OSError):
                trial.outcome = trial.result.recv()
        if trial.process.is_alive() or _outlives_its_forkserver(trial):
            return False
        trial.process.join()
        if trial.outcome is None and trial.result.poll():
            with contextlib.suppress(EOFError, OSError):
                trial.outcome = trial.result.recv()
        if trial.outcome is None:
            code = trial.process.exitcode
            how = (
                f"killed by {signal.Signals(-code).name}"
                if code is not None and code < 0
                else f"exit code {code}"
            )
            died = {
                "status": "failed",
                "error": f"The trial's process died ({how}) before it reported a result; rerun "
                "the sweep to resume the trial from its last checkpoint.",
            }
            trial.outcome = {member.id: died for member in trial.job.trials}
        trial.result.close()
        return True

    def close(self) -> None:
        pass  # every trial process has ended by the time run() returns

    def _forward(self) -> None:
        """Each trial gets as many signals as the sweep did, at once (also from the signal
        handler): the first SIGINT checkpoints at the next episode boundary, a second stops
        at once keeping the last checkpoint, a third is SIGKILL."""
        if self._forwarding:  # the handler fired while the loop was here: the loop goes on
            return
        self._forwarding = True
        try:
            for trial in list(self.running.values()):
                while trial.signals_sent < min(self.stops.count, 3) and trial.process.pid:
                    trial.signals_sent += 1
                    sig = signal.SIGKILL if trial.signals_sent >= 3 else signal.SIGINT
                    with contextlib.suppress(ProcessLookupError, OSError):
                        os.kill(trial.process.pid, sig)
        finally:
            self._forwarding = False


def _outlives_its_forkserver(trial: _TrialProcess) -> bool:
    """A signal to the sweep's whole process group (``timeout``, a batch scheduler) kills the
    forkserver, and multiprocessing then reads every trial it forked as ended with exit code
    255, although the trial (in its own session) is still checkpointing: it is running while
    its pid is and it has not closed its end of the result pipe."""
    if trial.process.exitcode != 255 or trial.outcome is not None or trial.result.poll():
        return False
    try:
        os.kill(trial.process.pid, 0)
    except (ProcessLookupError, PermissionError, TypeError):
        return False
    return True


def start_trial_process(ctx: Any, job: Unit, sweep_alive: Connection) -> _TrialProcess:
    """One trial (or population) in a new process from ``ctx``; ``sweep_alive``: the read end
    of a pipe only the sweep writes to (its end closing means the sweep is gone)."""
    reader, writer = ctx.Pipe(duplex=False)
    process = ctx.Process(
        target=_trial_process_main,
        args=(job, writer, sweep_alive),
        name=f"etgl-trial-{job.id}",
        daemon=False,
    )
    process.start()
    writer.close()  # the trial holds the only write end: EOF means it is gone
    return _TrialProcess(job, process, reader)


def process_context() -> Any:
    """forkserver (torch imported once, before any thread) where the OS has it, else spawn."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    from multiprocessing import forkserver

    # The server imports torch: its OpenMP/MKL read their thread counts from the environment
    # at that moment, and every trial process inherits them.
    with _environment({var: "1" for var in THREAD_VARS}):
        forkserver.ensure_running()
    return ctx


@contextlib.contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    """Set environment variables not already set by the user, for the block only."""
    added = {k: v for k, v in values.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for key in added:
            os.environ.pop(key, None)


RAY_CONNECT_TIMEOUT_S = float(os.environ.get("ETGL_RAY_CONNECT_TIMEOUT", "10"))


def check_reachable(address: str, timeout: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """A TCP connection to ``host:port`` (or ``ray://host:port``), or ``UserError`` naming
    it; other forms (``auto``, ``local``) are Ray's to resolve."""
    import socket

    target = address.removeprefix("ray://")
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout):
            pass
    except OSError as err:
        why = (
            f"no answer within {timeout:g} s; set ETGL_RAY_CONNECT_TIMEOUT to wait longer"
            if isinstance(err, TimeoutError)
            else err.strerror or str(err)
        )
        raise UserError(
            f"Nothing answers at the Ray address {address} ({why}). Start a cluster there "
            "with `ray start --head --port PORT`, give the address `ray start` printed, or "
            "leave --ray-address off for a local Ray instance."
        ) from None


@contextlib.contextmanager
def native_output_into(sink: Any) -> Iterator[None]:
    """File descriptors 1 and 2 into ``sink`` for the block: Ray's C++ core writes its log
    lines there directly, past Python's ``sys.stdout``/``sys.stderr``."""
    import sys

    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        yield
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


class RayExecutor:
    """One Ray task per trial (``num_cpus=1``); a local Ray instance unless ``address``.
    What Ray prints while it starts and stops goes to ``log`` (the sweep folder's ray.log)."""

    def __init__(self, workers: int | None, address: str | None, log: Path | None = None) -> None:
        import tempfile

        if address:
            check_reachable(address)  # ray.init waits minutes for an address nobody answers
        import ray

        self.ray = ray
        self.address = address
        self.log = log
        self.noise = tempfile.TemporaryFile()  # noqa: SIM115 (held until close)
        self.started_here = not ray.is_initialized()
        if self.started_here:
            with native_output_into(self.noise):
                self._init(workers, address)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.limit = max(1, min(workers, cpus) if workers else cpus)

    def _init(self, workers: int | None, address: str | None) -> None:
        import logging

        from etgl_cli import numerics

        quiet: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,  # trials print nothing; Ray's worker noise stays in its logs
            "logging_level": logging.WARNING,
        }
        if numerics.active() == "portable":  # a cluster's workers start with the pins too
            quiet["runtime_env"] = {"env_vars": dict(numerics.PORTABLE_ENV)}
        try:
            if address:
                self.ray.init(address=address, **quiet)
            else:
                self.ray.init(num_cpus=workers or os.cpu_count() or 1, **quiet)
        except (ConnectionError, ValueError, RuntimeError) as err:
            where = f"the Ray cluster at {address}" if address else "a local Ray instance"
            raise UserError(
                f"Cannot start or join {where}: {str(err).splitlines()[0] if str(err) else err}. "
                "Start a cluster with `ray start --head` (and `ray start --address=HEAD:6379` "
                "on the other nodes), or leave --ray-address off for a local instance."
            ) from None

    def describe(self) -> str:
        where = f"the Ray cluster at {self.address}" if self.address else "a local Ray instance"
        return f"{where} ({self.limit} at once)"

    def run(self, jobs: list[Unit], progress: Reporter) -> bool:
        ray = self.ray
        remote = ray.remote(num_cpus=1, max_retries=0)(run_unit)
        queue = list(jobs)
        refs: dict[Any, Unit] = {}
        stops = _StopRequests()
        cancelled = 0
        with _signal_handlers(stops, (signal.SIGINT, signal.SIGTERM)):
            while (queue and not stops.count) or refs:
                while queue and not stops.count and len(refs) < self.limit:
                    job = queue.pop(0)
                    refs[remote.remote(job)] = job
                    for member in job.trials:
                        progress.started(member.id)
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=POLL_S)
                for ref in ready:
                    job = refs.pop(ref)
                    outcomes = self._result(ref, job)
                    for member in job.trials:
                        progress.finished(member.id, outcomes[member.id])
                if stops.count > cancelled:
                    # Ray raises KeyboardInterrupt in the task through its SIGINT handler, so
                    # a running trial checkpoints; a second signal forces the workers out.
                    cancelled = stops.count
                    for ref in refs:
                        ray.cancel(ref, force=cancelled >= 2)
                if stops.first_news() and refs:
                    progress.console.print(
                        f"stopping: {len(refs)} running trial(s) checkpoint at their next "
                        "episode boundary; Ctrl-C again stops them at once.",
                        highlight=False,
                    )
        return stops.count > 0

    def _result(self, ref: Any, unit: Unit) -> dict[str, dict[str, Any]]:
        from ray.exceptions import RayError, TaskCancelledError

        try:
            return self.ray.get(ref)
        except TaskCancelledError:
            from etgl_cli.runfolder.status import read_status

            return {
                job.id: {
                    "status": "interrupted" if read_status(Path(job.run_dir)) else "pending",
                    "error": "cancelled",
                }
                for job in unit.trials
            }
        except RayError as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            failed = {
                "status": "failed",
                "error": f"The Ray task running the trial failed ({type(err).__name__}: "
                f"{first}); rerun the sweep to resume the trial from its last checkpoint.",
            }
            return {job.id: failed for job in unit.trials}

    def close(self) -> None:
        if self.started_here and self.ray.is_initialized():
            with native_output_into(self.noise):
                self.ray.shutdown()
        self.noise.seek(0)
        noise = self.noise.read()
        self.noise.close()
        if noise and self.log is not None and self.log.parent.is_dir():
            with self.log.open("ab") as f:  # a rerun of the sweep appends its own
                f.write(noise)
