"""The local pool executor (``workers=N``): a fresh process per trial (or population), at most
N at once, forked from a ``forkserver`` that imported torch once (not ``fork``: torch and
threads), with one torch/OpenMP/MKL thread each. A trial that raises reports ``failed`` with
its error; a process that dies (killed, out of memory) is ``failed`` too, and neither touches
the others. (A ``ProcessPoolExecutor`` would not do: one dead worker breaks the whole pool,
fails every running trial and terminates their workers; and a worker reused across trials
carries one trial's process state into the next.)

Each trial process runs in its own session, so a terminal's Ctrl-C reaches only the sweep,
which forwards its signals (``executor_signals.py``); and each stops by itself (SIGTERM, so it
checkpoints) when the sweep process dies, however it dies. A signal to the sweep's whole
process group kills the forkserver too, and the sweep then waits for the trials it forked
(``_outlives_its_forkserver``).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from etgl_cli.experiments.executor_signals import POLL_S, StopRequests, signal_handlers
from etgl_cli.experiments.jobs import Reporter, Unit, run_unit

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
# Modules the forkserver imports once, so a trial process starts in milliseconds, not seconds
# (torch._dynamo is not among them: etgl builds no torch.optim optimiser, which would import it).
PRELOAD = [
    "torch",
    "gymnasium",
    "etgl_cli.config",
    "etgl_cli.build",
    "etgl_cli.trial_open",
    "etgl_cli.experiments.local_pool",
]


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
        self.stops = StopRequests(self._forward)
        self._forwarding = False

    def describe(self) -> str:
        return f"{self.workers} local worker processes"

    def run(self, jobs: list[Unit], progress: Reporter) -> int | None:
        ctx = process_context()
        alive_read, alive_write = ctx.Pipe(duplex=False)
        queue = list(jobs)
        running, stops = self.running, self.stops
        try:
            with signal_handlers(stops, (signal.SIGINT, signal.SIGTERM)):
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
        return stops.first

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
