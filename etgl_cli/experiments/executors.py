"""Executors of a sweep: where its trials run, one trial (or one population of trials,
``--population K``) per task (``sweep.py`` plans them).

- ``InProcessExecutor`` (``workers=1``, here): one after another in this process's main
  thread, so each trial's own SIGINT/SIGTERM handlers work.
- ``LocalPoolExecutor`` (``workers=N``, ``local_pool.py``): a fresh process per trial, at most
  N at once, forked from a ``forkserver`` that imported torch once; each death is the dead
  trial's alone.
- ``RayExecutor`` (``ray_executor.py``): one Ray task per trial (``num_cpus=1``) on a local Ray
  instance, or with an address on an existing cluster; Ray is imported only there.

Signals (``executor_signals.py``): the sweep's handler only counts SIGINT/SIGTERM and passes
them on, one per trial per signal: the first makes each running trial checkpoint at its next
episode boundary, a second stops them at once (keeping their last checkpoints), a third
(local) is SIGKILL; no new trial starts.

Every executor calls ``jobs.run_unit``: ``run_trial_job`` (the trial's ``run_or_resume``) or,
for a population, ``run_population_job``; plain data in and out, so nothing unpicklable
crosses a process or a node.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any, Protocol

from etgl_cli.experiments.executor_signals import signal_handlers
from etgl_cli.experiments.jobs import Reporter, Unit, run_unit, stopped_early
from etgl_cli.experiments.local_pool import LocalPoolExecutor
from etgl_cli.experiments.ray_executor import RayExecutor


class TrialExecutor(Protocol):
    def describe(self) -> str:
        """Where the trials run, for the sweep's first line."""
        ...

    def run(self, jobs: list[Unit], progress: Reporter) -> int | None:
        """Run ``jobs`` (trials or populations), reporting each trial to ``progress``; the
        signal that stopped them (its number: the sweep exits 128 + it), None when none did."""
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

    def run(self, jobs: list[Unit], progress: Reporter) -> int | None:
        return None

    def close(self) -> None:
        pass


class InProcessExecutor:
    """``workers=1``: trials one after another in this process (its main thread, so each
    trial's own SIGINT/SIGTERM handlers work)."""

    def describe(self) -> str:
        return "this process (1 worker)"

    def run(self, jobs: list[Unit], progress: Reporter) -> int | None:
        received: list[int] = []  # a SIGTERM between trials (a trial catches its own)

        def stop(signum: int, frame: Any) -> None:
            received.append(signum)
            raise KeyboardInterrupt

        with signal_handlers(stop, (signal.SIGTERM,)):
            for unit in jobs:
                try:
                    for job in unit.trials:
                        progress.started(job.id)
                    outcomes = run_unit(unit)
                except KeyboardInterrupt:
                    outcomes = {j.id: stopped_early(j.run_dir) for j in unit.trials}
                for job in unit.trials:
                    progress.finished(job.id, outcomes[job.id])
                if any(o["status"] in ("interrupted", "pending") for o in outcomes.values()):
                    caught = [o["signal"] for o in outcomes.values() if o.get("signal")]
                    return (caught or received or [signal.SIGINT])[0]  # Ctrl-C: SIGINT
        return None

    def close(self) -> None:
        pass
