"""The local pool executor (``workers=N``): a fresh process per trial (or population), at most
N at once, forked from a ``forkserver`` that imported torch once (not ``fork``: torch and
threads), with one torch/OpenMP/MKL thread each. A trial that raises reports ``failed`` with
its error; a process that dies (killed, out of memory) is ``failed`` too, and neither touches
the others. (A ``ProcessPoolExecutor`` would not do: one dead worker breaks the whole pool,
fails every running trial and terminates their workers; and a worker reused across trials
carries one trial's process state into the next.)

Each trial process runs in its own session, so a terminal's Ctrl-C reaches only the sweep,
which forwards its signals (``executor_signals.py``); and each stops by itself (SIGTERM, so it
checkpoints) when the sweep process dies, however it dies.

A trial has ended when its result pipe reads end-of-file: its process holds the only write
end, so that is the kernel saying the process is gone. Not multiprocessing's ``is_alive()``:
the forkserver reports its children's exits, and a signal to the sweep's whole process group
(``timeout``, a batch scheduler) kills it, after which every trial it forked reads as ended
(exit code 255) while it is still checkpointing. A trial that ended without sending its
outcome (killed, out of memory) is what its run.json says it is, if its process wrote that;
else ``failed``.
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
from pathlib import Path
from typing import Any

from etgl_cli.experiments.executor_signals import POLL_S, StopRequests, signal_handlers
from etgl_cli.experiments.jobs import Job, Reporter, Unit, run_unit
from etgl_cli.runfolder.status import inspect_run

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
EXIT_CODE_WAIT_S = 5.0
"""How long the sweep waits, after a trial's result pipe closed, for the forkserver to report
its exit code (at once, if the forkserver is alive): only the message of a death needs it."""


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
                    wait([t.result for t in running.values()], timeout=POLL_S)
                    # Said before the trials are collected: a tiny trial may checkpoint and
                    # end within this one wait, and it was running when the signal came.
                    if stops.first_news() and running:
                        progress.console.print(
                            f"stopping: {len(running)} running trial(s) checkpoint at their "
                            "next episode boundary; Ctrl-C again stops them at once (keeping "
                            "their last checkpoints).",
                            highlight=False,
                        )
                    for ident, trial in list(running.items()):
                        if self._collect(trial):
                            del running[ident]
                            for member in trial.job.trials:
                                progress.finished(member.id, (trial.outcome or {})[member.id])
        finally:
            for trial in running.values():  # only on a bug in this loop: leave none behind
                with contextlib.suppress(OSError):
                    trial.process.kill()
            alive_write.close()
            alive_read.close()
        return stops.first

    @staticmethod
    def _collect(trial: _TrialProcess) -> bool:
        """Read what the trial sent; True once its result pipe reads end-of-file (its process
        has ended), with its outcome: the one it sent, else its run folder's."""
        try:
            while trial.result.poll():
                trial.outcome = trial.result.recv()
            return False
        except (EOFError, OSError):  # OSError: the pipe broke, which also means it is gone
            trial.result.close()
        trial.process.join(timeout=EXIT_CODE_WAIT_S)
        if trial.outcome is None:
            how = _how_it_ended(trial.process.exitcode)
            pid = trial.process.pid
            trial.outcome = {m.id: _unreported_outcome(m, pid, how) for m in trial.job.trials}
        return True

    def close(self) -> None:
        pass  # every trial process has ended by the time run() returns

    def _forward(self) -> None:
        """Each trial gets as many signals as the sweep counted, at once (also from the signal
        handler): the first SIGINT checkpoints at the next episode boundary, a second stops
        at once keeping the last checkpoint, a third is SIGKILL (a trial counts every SIGINT:
        ``signals.Repeats`` folds only SIGTERMs)."""
        if self._forwarding:  # the handler fired while the loop was here: the loop goes on
            return
        self._forwarding = True
        try:
            for trial in list(self.running.values()):
                while trial.signals_sent < min(self.stops.count, 3) and trial.process.pid:
                    sig = signal.SIGKILL if trial.signals_sent >= 2 else signal.SIGINT
                    trial.signals_sent += 1
                    with contextlib.suppress(ProcessLookupError, OSError):
                        os.kill(trial.process.pid, sig)
        finally:
            self._forwarding = False


def _how_it_ended(code: int | None) -> str:
    """A trial process's exit code in words (the forkserver reports it; 255: it could not)."""
    if code is None:
        return f"no exit code within {EXIT_CODE_WAIT_S:g} s"
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    if code == 255:  # what multiprocessing reads when the forkserver is gone
        return "exit code unknown: the forkserver that reports it is gone too"
    return f"exit code {code}"


def _unreported_outcome(member: Job, pid: int | None, how: str) -> dict[str, Any]:
    """The outcome of a trial whose process ended without sending one: the end its run.json
    records, if that process wrote it (finished, interrupted or failed before it died); else
    it died while running (or before it began), ``failed``."""
    folder = inspect_run(Path(member.run_dir))
    if folder.status.get("pid") == pid:
        if folder.finished:
            return {"status": "finished", "summary": folder.summary}
        if folder.recorded == "interrupted":
            return {"status": "interrupted", "error": "interrupted"}
        if folder.recorded == "failed":
            return {"status": "failed", "error": str(folder.status.get("error") or "failed")}
    return {
        "status": "failed",
        "error": f"The trial's process died ({how}) before it reported a result; rerun the "
        "sweep to resume the trial from its last checkpoint.",
    }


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
