"""What a running sweep prints: a line per finished trial, the live view (``rich.live.Live``,
on a terminal: trials done / running / failed / left, each running trial's frames and last eval
success, polled from its ``run.json`` about once a second, and an ETA), and at its end the
failures or the line that resumes it."""

from __future__ import annotations

import contextlib
import shlex
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from etgl_cli.experiments.sweep_trials import (
    ERRORS_DIR,
    SweepResult,
    TrialOutcome,
    TrialSpec,
    outcome_from_folder,
    trial_dir,
)
from etgl_cli.wording import duration_text, etgl_program, plural

if TYPE_CHECKING:
    from rich.console import Console, RenderableType

POLL_S = 1.0  # how often the live view reads the running trials' run.json


# --------------------------------------------------------------------------- progress


class SweepProgress:
    """Every trial's outcome so far, one line per finished trial, and the live view."""

    def __init__(
        self, kind: str, out: Path, trials: list[TrialSpec], console: Console, live: bool
    ) -> None:
        self.kind, self.out, self.console = kind, out, console
        self.live = live and console.is_terminal
        self.trials = {spec.id: spec for spec in trials}
        self.outcomes: dict[str, TrialOutcome] = {}
        self.running: set[str] = set()
        self.start_frames: dict[str, int] = {}
        for spec in trials:
            outcome = outcome_from_folder(out, spec)
            if outcome.status == "finished":
                outcome.reused = True
                self.outcomes[spec.id] = outcome
            else:
                self.start_frames[spec.id] = outcome.checkpoint_frames
                self.outcomes[spec.id] = TrialOutcome(
                    spec.id, spec.labels, "pending", trial_dir(out, spec.id)
                )
        self.reused = sum(o.reused for o in self.outcomes.values())
        self.clock = time.perf_counter()
        # (when, frames done) at the first progress a poll saw: the ETA's rate counts from
        # there, so the workers' start-up (imports, envs) before any frame does not slow it
        self._first_progress: tuple[float, float] | None = None
        self._statuses: dict[str, dict[str, Any]] = {}
        self._polled = 0.0
        self._lock = threading.Lock()

    # events from the executors
    def started(self, ident: str) -> None:
        with self._lock:
            self.running.add(ident)
            self.outcomes[ident].status = "running"

    def finished(self, ident: str, job: dict[str, Any]) -> None:
        from etgl_cli.runfolder.files import atomic_write

        with self._lock:
            self.running.discard(ident)
            outcome = self.outcomes[ident]
            outcome.status = job["status"]
            outcome.summary = job.get("summary")
            outcome.error = job.get("error")
        error_file = self.out / ERRORS_DIR / f"{ident}.txt"
        if outcome.status == "failed":
            error_file.parent.mkdir(exist_ok=True)
            atomic_write(error_file, (outcome.error or "failed") + "\n")
        elif outcome.status == "finished":
            error_file.unlink(missing_ok=True)
        if outcome.status in ("finished", "failed"):
            self.console.print(self._line(outcome), markup=False, highlight=False, soft_wrap=True)

    def _line(self, outcome: TrialOutcome) -> str:
        done = sum(o.status in ("finished", "failed") for o in self.outcomes.values())
        head = f"[{done}/{len(self.outcomes)}] {outcome.status:<8} {outcome.id}"
        if outcome.status == "failed":
            return f"{head}: {outcome.error_line} ({outcome.run_dir})"
        summary = outcome.summary or {}
        parts = [f"{summary.get('frames', 0):,} frames"]
        for key, label in (("final_success", "success"), ("final_coverage", "coverage")):
            if isinstance(summary.get(key), int | float):
                parts.append(f"{label} {summary[key]:.3f}")
        if isinstance(summary.get("wall_s"), int | float):
            parts.append(duration_text(summary["wall_s"]))
        return f"{head}: {', '.join(parts)}"

    def announce(self, todo: int, where: str) -> None:
        kept = f", {self.reused} finished before" if self.reused else ""
        self.console.print(
            f"sweep {self.kind}: {plural(len(self.outcomes), 'trial')} ({todo} to run{kept}) "
            f"on {where} -> {self.out}",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )

    def farewell(self, result: SweepResult) -> None:
        counts = {s: 0 for s in ("finished", "failed", "interrupted", "pending")}
        for outcome in result.outcomes:
            counts[outcome.status] = counts.get(outcome.status, 0) + 1
        text = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
        self.console.print(
            f"sweep {self.kind}: {text} in {duration_text(result.wall_s)}", highlight=False
        )

    # the live view
    @contextlib.contextmanager
    def showing(self) -> Iterator[None]:
        if not self.live:
            yield
            return
        from rich.live import Live

        with Live(
            console=self.console,
            get_renderable=self.render,
            refresh_per_second=1,
            transient=True,
        ):
            yield

    def _poll(self) -> dict[str, dict[str, Any]]:
        now = time.perf_counter()
        if now - self._polled >= 0.9 * POLL_S:
            with self._lock:
                running = sorted(self.running)
            self._statuses = {i: _status_of(trial_dir(self.out, i)) for i in running}
            self._polled = now
        return self._statuses

    def eta_s(self) -> float | None:
        """Frames left over the frames/s this sweep has made (all its trials together) since
        the first progress it saw; None until progress has been seen twice."""
        statuses = self._poll()
        done = left = 0.0
        for ident, outcome in self.outcomes.items():
            total = self.trials[ident].config.schedule.frames
            if outcome.reused or outcome.status == "failed":
                continue
            if outcome.status == "finished":
                now = total
            else:
                now = int(statuses.get(ident, {}).get("frames") or 0)
                now = max(now, self.start_frames.get(ident, 0))
            done += now - self.start_frames.get(ident, 0)
            left += total - now
        clock = time.perf_counter()
        if done > 0 and self._first_progress is None:
            self._first_progress = (clock, done)
        if self._first_progress is None:
            return None
        since, done_then = self._first_progress
        rate = (done - done_then) / (clock - since) if clock > since else 0.0
        return left / rate if rate > 0 else None

    def render(self) -> RenderableType:
        """The header line and a row per running trial (the same set the header counts)."""
        from rich.console import Group
        from rich.table import Table
        from rich.text import Text

        statuses = self._poll()
        with self._lock:  # one snapshot: the counts and the rows agree
            states = {i: o.status for i, o in self.outcomes.items()}
        counts = Counter(states.values())
        eta = self.eta_s()
        # Text, not markup: a console.print(markup=False) while live renders this view too
        header = Text.assemble(
            (f"sweep {self.kind}", "bold"),
            f": {counts['finished']} done, {counts['running']} running, {counts['failed']} "
            f"failed, {counts['pending']} left  "
            f"elapsed {duration_text(time.perf_counter() - self.clock)}  "
            f"ETA {duration_text(eta) if eta is not None else '-'}",
        )
        table = Table(box=None, pad_edge=False, show_edge=False)
        for column in ("trial", "frames", "of", "eval success"):
            table.add_column(column, justify="left" if column == "trial" else "right")
        running = [i for i, state in states.items() if state == "running"]
        for ident in running:
            status = statuses.get(ident, {})
            success = status.get("eval_success")
            table.add_row(
                Text(ident),
                f"{int(status.get('frames') or 0):,}" if status else "starting",
                f"{self.trials[ident].config.schedule.frames:,}",
                "-" if success is None else f"{success:.2f}",
            )
        return Group(header, table) if running else Group(header)


def say_step(console: Console, kind: str, what: str) -> None:
    """One line as a sweep's report phase starts a step (reading runs, bootstrapping,
    drawing), so the seconds after the last trial are never silent."""
    console.print(f"sweep {kind}: {what} ...", markup=False, highlight=False, soft_wrap=True)


def _status_of(run_dir: Path) -> dict[str, Any]:
    from etgl_cli.runfolder.status import read_status

    return read_status(run_dir) or {}


# --------------------------------------------------------------------------- reporting


RERUN_FAILED = (
    "Rerunning the same command keeps the finished trials and resumes each failed one from its "
    "last good checkpoint (one without a checkpoint starts over), so a failure its config "
    "causes (a non-finite loss) comes back; a trial whose error says to remove its folder "
    "starts over once that folder is removed."
)
"""What rerunning a sweep does to its failed trials (``trial_open.open_trial``), for its footer."""


def print_failures(result: SweepResult, console: Console) -> None:
    """The failed trials as a table: id, the error's first line, the trial's folder."""
    from rich.table import Table
    from rich.text import Text

    if not result.failed:
        return
    table = Table(title=f"failed trials ({len(result.failed)} of {len(result.outcomes)})")
    table.add_column("trial", style="bold", no_wrap=True)
    table.add_column("error")
    table.add_column("folder", overflow="fold")
    for outcome in result.failed:
        table.add_row(outcome.id, Text(outcome.error_line), Text(str(outcome.run_dir)))
    console.print(table)
    console.print(
        f"Full errors: {result.out / ERRORS_DIR}/<trial>.txt. {RERUN_FAILED}",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )


def resume_hint(result: SweepResult) -> str:
    """The one line an interrupted sweep ends with: how to resume it."""
    command = [etgl_program(), *result.command[1:]]  # recorded as etgl, run as the user can
    if not any(arg == "--out" or arg.startswith("--out=") for arg in command):
        command += ["--out", str(result.out)]
    stopped = sum(o.status in ("interrupted", "running") for o in result.outcomes)
    waiting = sum(o.status == "pending" for o in result.outcomes)
    return (
        f"Interrupted: {plural(stopped, 'trial')} stopped (checkpointed), {waiting} not started; "
        f"rerun the same command to resume: {shlex.join(command)}"
    )


def report_outcome(result: SweepResult, console: Console) -> int:
    """Print what went wrong (the resume line, the failure table); return the exit code:
    128 + the signal interrupted (130, 143), 1 a trial failed, 0 all finished."""
    if result.interrupted:
        console.print(resume_hint(result), markup=False, highlight=False, soft_wrap=True)
    elif result.failed:
        print_failures(result, console)
    return result.exit_code
