"""The loop's output as a stream of records sent to sinks (design.md section 7).

Sinks never change numbers: CSV files, the rich progress display and TensorBoard all read the
same rows. ``CsvSink`` knows how many rows it wrote, so a checkpoint can record it.
"""

from __future__ import annotations

import csv
import os
import sys
import time
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from etgl_cli.errors import UserError

EPISODE_COLUMNS = ["episode", "frames", "return", "length", "success", "final_x", "final_y"]
METRIC_COLUMNS = [
    "frames",
    "episodes",
    "eval_success",
    "eval_return",
    "critic_loss",
    "actor_loss",
    "updates",
    "tree_steps",
    "fps",
    "wall_s",
]
TIMING_COLUMNS = ("fps", "wall_s")


class Sink(Protocol):
    def on_episode(self, row: dict[str, Any]) -> None: ...

    def on_eval(self, row: dict[str, Any]) -> None: ...

    def close(self) -> None: ...


class CsvSink:
    """``episodes.csv`` (one row per training episode) and ``metrics.csv`` (per evaluation).

    ``resume_rows`` (the counts a checkpoint recorded) cuts both files back to those rows and
    appends after them, so a resumed run continues exactly where its checkpoint was taken.
    """

    def __init__(
        self,
        run_dir: Path,
        episode_columns: list[str],
        metric_columns: list[str],
        resume_rows: dict[str, int] | None = None,
    ) -> None:
        from etgl_cli.runfolder.files import truncate_csv

        if resume_rows is not None:
            for name in ("episodes.csv", "metrics.csv"):
                truncate_csv(run_dir / name, resume_rows[name])
        mode = "a" if resume_rows is not None else "w"
        self._episodes_file = (run_dir / "episodes.csv").open(mode, newline="")
        self._metrics_file = (run_dir / "metrics.csv").open(mode, newline="")
        self._episodes = csv.DictWriter(self._episodes_file, episode_columns)
        self._metrics = csv.DictWriter(self._metrics_file, metric_columns)
        if resume_rows is None:
            self._episodes.writeheader()
            self._metrics.writeheader()
            self.flush()
        self.rows = dict(resume_rows or {"episodes.csv": 0, "metrics.csv": 0})

    def on_episode(self, row: dict[str, Any]) -> None:
        self._episodes.writerow(row)
        self.rows["episodes.csv"] += 1

    def on_eval(self, row: dict[str, Any]) -> None:
        self._metrics.writerow(row)
        self.rows["metrics.csv"] += 1
        self.flush()

    def flush(self, durable: bool = False) -> None:
        """Hand both files to the OS (``durable``: and to the disk, before a checkpoint)."""
        for f in (self._episodes_file, self._metrics_file):
            f.flush()
            if durable:
                os.fsync(f.fileno())

    def close(self) -> None:
        self._episodes_file.close()
        self._metrics_file.close()


@runtime_checkable
class ShowsExplorer(Protocol):
    """A sink that shows the explorer's own columns (the trial hands it the explorer)."""

    def show_explorer(self, explorer: Any) -> None: ...


PLAIN_EVERY_S = 30.0
"""Output that is not a terminal (a log file, a pipe) gets a plain progress line after each
evaluation and at least this often, instead of the live line (which a log never shows)."""


def stdout_console() -> Any:
    """A rich console on stdout whose closed pipe (``etgl train ... | head``) raises
    ``OutputClosed`` for the run to stop on, instead of rich's ``SystemExit(1)`` mid-run;
    stdout goes to /dev/null from then on, so later writes and the exit's flush pass."""
    from rich.console import Console

    from etgl_cli.signals import OutputClosed

    class StdoutConsole(Console):
        def on_broken_pipe(self) -> None:
            self.quiet = True
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
            raise OutputClosed

    return StdoutConsole()


class LiveLine:
    """A rich live line where the console is a terminal; elsewhere (a log file, a pipe) the
    same as plain lines, after each evaluation and at least every ``PLAIN_EVERY_S``. Its
    subclasses give the columns and the plain line's parts (``plain_parts``). On a console
    too narrow for every column the line keeps the highest-ranked that fit, whole: the frame
    count first (``FRAMES_RANK``), the bar last (``BAR_RANK``), the subclass's columns and
    the time left (``ETA_RANK``) by their ranks between (``fitted_progress``)."""

    name = "train"  # the plain line's first word
    FRAMES_RANK, ETA_RANK, BAR_RANK = 10, 7, 0

    def __init__(
        self, texts: list[tuple[str, int]], total_frames: int | None, console: Any, **fields: Any
    ) -> None:
        """``texts``: the columns between the bar's count and the time left, each a rich
        ``TextColumn`` template of the task's ``fields`` and its rank (between ``BAR_RANK``
        and ``FRAMES_RANK``)."""
        from rich.progress import BarColumn, TextColumn

        from etgl_cli.fitted_progress import EtaColumn, FittedProgress, FramesColumn

        self.progress = FittedProgress(
            [
                (BarColumn(bar_width=12), self.BAR_RANK),
                (FramesColumn(), self.FRAMES_RANK),
                *((TextColumn(text), rank) for text, rank in texts),
                (EtaColumn(), self.ETA_RANK),
            ],
            console=console or stdout_console(),
            transient=False,
        )
        self.task = self.progress.add_task(self.name, total=total_frames, fps=0.0, **fields)
        self.start = time.perf_counter()
        self.started = False
        self.first = 0
        self.plain = not self.progress.console.is_terminal
        self.printed_at = 0.0  # time.perf_counter() of the last plain line
        self.printed_frames: float | None = None  # the frames it said

    def set_total(self, total_frames: int) -> None:
        self.progress.update(self.task, total=total_frames)

    def show(self, frames: int, evaluated: bool = False, **fields: Any) -> None:
        """``frames`` done and the columns' ``fields``; a plain line if one is due."""
        if not self.started:  # start with the first frame, not while the run is being built
            # A resumed run starts mid-way: speed and ETA count from here.
            self.progress.reset(self.task, completed=frames)
            if not self.plain:
                self.progress.start()
            self.start, self.started, self.first = time.perf_counter(), True, frames
            self.printed_at = self.start
        elapsed = max(time.perf_counter() - self.start, 1e-9)
        fps = (frames - self.first) / elapsed
        self.progress.update(self.task, completed=frames, fps=fps, **fields)
        if self.plain and (evaluated or time.perf_counter() - self.printed_at >= PLAIN_EVERY_S):
            self._print_plain()

    def plain_parts(self, fields: dict[str, Any], speed: str) -> list[str]:
        """The plain line's parts between its frames and its ETA (``speed``: ``1,234
        frames/s``)."""
        return [speed]

    def _print_plain(self) -> None:
        """``<name> 300,000/6,000,000 frames (5.0%), <plain_parts>, ETA 1h17m``."""
        from etgl_cli.wording import duration_text

        task = self.progress.tasks[0]
        frames, total, fields = int(task.completed), task.total, task.fields
        done = f"{frames:,}/{int(total):,} frames ({frames / total:.1%})" if total else ""
        speed = f"{fields['fps']:,.0f} frames/s"
        parts = [done or f"{frames:,} frames", *self.plain_parts(fields, speed)]
        if total and fields["fps"] > 0:
            parts.append(f"ETA {duration_text(max(total - frames, 0) / fields['fps'])}")
        self.progress.console.print(
            f"{self.name} " + ", ".join(parts), markup=False, highlight=False, soft_wrap=True
        )
        self.printed_at = time.perf_counter()
        self.printed_frames = frames

    def close(self) -> None:
        if self.started and not self.plain:
            self.progress.stop()
        elif self.started and self.progress.tasks[0].completed != self.printed_frames:
            self._print_plain()  # the last line says where the run ended, not 99%


class ProgressSink(LiveLine):
    """A single run's line: frames, frames/s, episodes, the explorer's own columns (the stats
    it declares, ``protocols.ShowsProgress``: epsilon_t/z-greedy's ``eps``), last eval
    success, ETA (plain: ``train 300,000/6,000,000 frames (5.0%), 1,234 frames/s, 120
    episodes, eps 0.500, eval success 0.40, ETA 1h17m``)."""

    def __init__(self, total_frames: int | None, console: Any = None) -> None:
        """``total_frames`` None: not known yet (``set_total`` gives it before the run)."""
        texts = [
            ("fr {task.fields[fps]:>6,.0f}/s", 5),
            ("ep {task.fields[episodes]}", 4),
            ("{task.fields[explorer]}", 3),
            ("eval {task.fields[success]}", 9),
        ]
        super().__init__(texts, total_frames, console, episodes=0, explorer="", success="-")
        self.columns: dict[str, str] = {}  # the explorer's stats shown: key -> label
        self.explorer_parts: list[str] = []  # the explorer's stats, as last shown

    def show_explorer(self, explorer: Any) -> None:
        from etgl_cli.protocols import ShowsProgress

        shown = explorer.progress_columns if isinstance(explorer, ShowsProgress) else {}
        self.columns = dict(shown)
        self.progress.update(self.task, explorer=self._explorer_text({}))

    def _explorer_parts(self, row: dict[str, Any]) -> list[str]:
        """``eps 0.123`` for each shown stat (``-`` before the first episode)."""
        shown = ((label, row.get(key)) for key, label in self.columns.items())
        return [f"{label} {'-' if value is None else f'{value:.3f}'}" for label, value in shown]

    def _explorer_text(self, row: dict[str, Any]) -> str:
        self.explorer_parts = self._explorer_parts(row)
        return " ".join(self.explorer_parts)

    def on_episode(self, row: dict[str, Any]) -> None:
        explorer = self._explorer_text(row)
        self.show(row["frames"], episodes=row["episode"], explorer=explorer)

    def on_eval(self, row: dict[str, Any]) -> None:
        self.progress.update(self.task, success=f"{row['eval_success']:.2f}")
        if self.plain:
            self._print_plain()

    def plain_parts(self, fields: dict[str, Any], speed: str) -> list[str]:
        from etgl_cli.wording import plural

        parts = [speed, plural(fields["episodes"], "episode"), *self.explorer_parts]
        return [*parts, f"eval success {fields['success']}"]


class PopulationProgress(LiveLine):
    """A population's line (``etgl train --seeds``): its members' frames together, how many
    are still running, frames/s, the members' last eval success (mean, min, max), ETA (plain:
    ``population 33,005/600,000 frames (5.5%), 10 members (10 running), 1,234 frames/s, eval
    success mean 0.35 (min 0.00, max 0.80), ETA 7m``). The population calls ``show_members``
    after each round of episodes."""

    name = "population"

    def __init__(self, members: int, console: Any = None) -> None:
        texts = [
            ("{task.fields[members]}", 6),
            ("fr {task.fields[fps]:>6,.0f}/s", 5),
            ("eval {task.fields[success]}", 9),
        ]
        super().__init__(texts, None, console, members="", success="-")
        self.members = members
        self.eval_rounds = 0  # the evaluations every member has had, as last shown

    def show_members(
        self, frames: int, total: int, running: int, successes: list[float], eval_rounds: int
    ) -> None:
        """``frames`` of ``total`` (the members' together), ``running`` members still
        training, each member's last eval success (those that have one); ``eval_rounds``:
        how many evaluations every member has had (a plain line when it grows)."""
        from etgl_cli.wording import plural

        self.set_total(total)
        members = f"{plural(self.members, 'member')} ({running:,} running)"
        success = "-"
        if successes:
            mean = sum(successes) / len(successes)
            success = f"mean {mean:.2f} (min {min(successes):.2f}, max {max(successes):.2f})"
        if not self.started:  # a resumed population's evaluations so far are no new round
            self.eval_rounds = eval_rounds
        evaluated, self.eval_rounds = eval_rounds > self.eval_rounds, eval_rounds
        self.show(frames, evaluated, members=members, success=success)

    def plain_parts(self, fields: dict[str, Any], speed: str) -> list[str]:
        return [fields["members"], speed, f"eval success {fields['success']}"]


class TensorBoardSink:
    """TensorBoard event files under ``<run>/tensorboard`` (optional extra ``tensorboard``)."""

    def __init__(self, run_dir: Path, resume_frames: int | None = None) -> None:
        """``resume_frames``: the checkpoint a resumed run goes on from. Events a killed run
        wrote after it are purged (TensorBoard drops steps >= ``purge_step``), as the CSV
        files drop their rows, so no curve shows a stretch twice."""
        self.check_available()
        from torch.utils.tensorboard import SummaryWriter

        purge = None if resume_frames is None else resume_frames + 1
        self.writer = SummaryWriter(str(run_dir / "tensorboard"), purge_step=purge)

    @staticmethod
    def check_available() -> None:
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise UserError(
                "--tensorboard needs the tensorboard package: pip install -e '.[tensorboard]' "
                "(or pip install tensorboard), or leave the flag off."
            ) from None

    def on_episode(self, row: dict[str, Any]) -> None:
        self.writer.add_scalar("train/episode_return", row["return"], row["frames"])
        self.writer.add_scalar("train/success", row["success"], row["frames"])

    def on_eval(self, row: dict[str, Any]) -> None:
        for key, value in row.items():
            if key != "frames" and isinstance(value, int | float):
                self.writer.add_scalar(f"eval/{key}", value, row["frames"])

    def close(self) -> None:
        self.writer.close()
