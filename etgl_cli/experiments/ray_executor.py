"""The Ray executor: one Ray task per trial (or population; ``num_cpus=1``) on a local Ray
instance, or with an address on an existing cluster (``ray start --head`` / ``ray start
--address=...``). Ray is imported only when a ``RayExecutor`` is made, so etgl runs where Ray
is not installed. What Ray prints while it starts and stops goes to the sweep folder's
``ray.log``, not the terminal. A signal cancels the running tasks (Ray raises KeyboardInterrupt
in them, so each checkpoints); a second forces the workers out.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from etgl_cli.errors import UserError
from etgl_cli.experiments.executor_signals import POLL_S, StopRequests, signal_handlers
from etgl_cli.experiments.jobs import Reporter, Unit, run_unit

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

    def run(self, jobs: list[Unit], progress: Reporter) -> int | None:
        ray = self.ray
        remote = ray.remote(num_cpus=1, max_retries=0)(run_unit)
        queue = list(jobs)
        refs: dict[Any, Unit] = {}
        stops = StopRequests()
        cancelled = 0
        with signal_handlers(stops, (signal.SIGINT, signal.SIGTERM)):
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
        return stops.first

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
