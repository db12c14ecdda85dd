"""The folder one trial writes, as one object: ``RunFolder`` is everything a trial writes except
the loop itself: the one-writer lock, ``run.json``, the sinks, checkpoints, the summary, and
the faults and signals turned into a status (docs/concepts.md, "Run folders")."""

from __future__ import annotations

import json
import signal
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np

from etgl_cli import numerics
from etgl_cli.config import RunConfig, dump_for_file
from etgl_cli.errors import UserError
from etgl_cli.records import CsvSink, Sink, TensorBoardSink
from etgl_cli.runfolder.checkpoints import BEST, CHECKPOINT, load_checkpoint, write_checkpoint
from etgl_cli.runfolder.files import (
    atomic_write,
    atomic_write_with,
    check_new_run_dir,
    clear_run_files,
    create_run_dir,
    remove_stale_temporaries,
)
from etgl_cli.runfolder.lock import RunLock
from etgl_cli.runfolder.run_config import check_unchanged, with_frames
from etgl_cli.runfolder.status import RunStatus, read_status
from etgl_cli.signals import OUTPUT_CLOSED, OutputClosed, StopSignal, signal_name
from etgl_cli.trial_stops import NonFiniteError, TrialFailed, TrialInterrupted


class RunFolder:
    """The folder one trial writes, held under its lock from ``create``/``reopen`` to the end
    of ``writing()``; the trial hands it rows, checkpoint states and its result."""

    def __init__(self, path: Path, lock: RunLock, status: RunStatus) -> None:
        self.path, self.lock, self.status = path, lock, status
        self.csv: CsvSink | None = None
        self.sinks: list[Sink] = []
        self.checkpoint_frames: int | None = None  # the last good checkpoint's frames
        self.passed_over: list[str] = []  # damaged checkpoints a reopen skipped (said why)
        self.signals = StopSignal()  # a population's members share one

    @property
    def stop_signal(self) -> int | None:
        """SIGINT/SIGTERM received in ``writing()``, not yet acted on."""
        return self.signals.received

    @stop_signal.setter
    def stop_signal(self, signum: int | None) -> None:
        self.signals.received = signum

    @staticmethod
    def check_new(path: Path) -> None:
        """Refuse a folder that already holds a run (before anything is built or written)."""
        check_new_run_dir(path)

    @classmethod
    def create(
        cls, config: RunConfig, path: Path, *, unique: bool, lock: RunLock | None = None
    ) -> RunFolder:
        """A new run folder with its config.toml and run.json (``unique``: a fresh name next to
        ``path`` if it is taken; ``lock``: already held, for a restart in place)."""
        path = create_run_dir(path, unique=unique)
        lock = lock or RunLock(path).acquire()
        try:
            atomic_write(path / "config.toml", dump_for_file(config))
            status = RunStatus(path, config.schedule.frames)
            status.data["machine"] = numerics.machine()
            status.update("running")
            return cls(path, lock, status)
        except BaseException:
            lock.release()
            raise

    @classmethod
    def reopen(
        cls,
        path: Path,
        config: RunConfig,
        frames: int | None,
        track: Sequence[str] | None = None,
    ) -> tuple[RunFolder, RunConfig, dict[str, Any]]:
        """Lock a folder to continue it from its last good checkpoint: returns the folder, the
        config (with ``frames`` as its new total, ``track`` as its trackers) and the
        checkpoint's state. run.json says ``running`` only once ``begin`` is called (after
        the components are restored)."""
        lock = RunLock(path).acquire()
        try:
            remove_stale_temporaries(path)
            loaded = load_checkpoint(path)
            saved = loaded.state
            check_unchanged(path, config, saved.get("config"))
            done = int(saved["loop"]["frames"])
            if frames is not None:
                if frames <= done:
                    raise UserError(
                        f"--frames {frames:,} is not above the {done:,} frames the "
                        f"checkpoint in '{path}' already has; give a larger total."
                    )
                config = with_frames(config, frames)
            if track is not None:
                config = config.model_copy(update={"track": list(track)})
            if frames is not None or track is not None:
                atomic_write(path / "config.toml", dump_for_file(config))
            previous = read_status(path) or {}
            status = RunStatus(path, config.schedule.frames, started=previous.get("started"))
            status.data["resumed"] = previous.get("resumed", 0) + 1
            status.data["machine"] = numerics.machine()  # this session's: it may be another
            status.data["resumed_from"] = loaded.name
            if loaded.passed_over:
                status.data["passed_over"] = loaded.passed_over
            folder = cls(path, lock, status)
            folder.passed_over = loaded.passed_over
            folder.checkpoint_frames = done
            return folder, config, saved
        except BaseException:
            lock.release()
            raise

    def begin(self, frames: int) -> None:
        self.status.update("running", frames=frames)

    def release(self) -> None:
        """Give the folder up without running (a trial built but never run)."""
        self.lock.release()

    def discard(self) -> None:
        """Nothing ran: leave no half-made run behind (its files gone, the folder given up)."""
        with suppress(OSError):
            for sink in self.sinks:
                sink.close()
            clear_run_files(self.path)
        self.release()

    # ----------------------------------------------------------------- what the trial writes

    def open_sinks(
        self,
        episode_columns: Sequence[str],
        metric_columns: Sequence[str],
        resume_rows: dict[str, int] | None,
        extra: Sequence[Sink],
        tensorboard: bool,
        track: Sequence[str] = (),
        config: dict[str, Any] | None = None,
    ) -> None:
        """episodes.csv and metrics.csv (cut back to ``resume_rows`` on a resume), then the
        caller's sinks, then TensorBoard's and the trackers' (given ``config``) if asked for.
        They close in that order, so the trackers read the CSVs whole."""
        self.csv = CsvSink(self.path, episode_columns, metric_columns, resume_rows=resume_rows)
        self.sinks = [self.csv, *extra]
        if tensorboard:
            self.sinks.append(TensorBoardSink(self.path, self.checkpoint_frames))
        if track:
            from etgl_cli.tracking import tracker_sinks

            # A reopened folder goes on from its checkpoint: the trackers say so where their
            # saved runs cannot be continued.
            self.sinks += tracker_sinks(
                list(track), self.path, config or {}, resumed_at=self.checkpoint_frames
            )

    def episode(self, row: dict[str, Any]) -> None:
        self._to_sinks(lambda sink: sink.on_episode(row))

    def evaluation(self, row: dict[str, Any]) -> None:
        self._to_sinks(lambda sink: sink.on_eval(row))
        self.status.update(frames=row["frames"], eval_success=row["eval_success"])

    def _to_sinks(self, write: Callable[[Sink], None]) -> None:
        """Every sink gets the row; one whose output closed (``etgl train ... | head``) asks
        the run to stop as a signal would: it checkpoints at the next episode boundary."""
        for sink in self.sinks:
            try:
                write(sink)
            except OutputClosed:
                self.signals.request(signal.SIGPIPE)

    def flush_rows(self) -> dict[str, int]:
        """The CSVs on disk now (a checkpoint records how many rows they hold)."""
        assert self.csv is not None
        self.csv.flush(durable=True)
        return dict(self.csv.rows)

    def save_checkpoint(self, state: dict[str, Any], frames: int, visits: Any = None) -> None:
        """``state`` as the new checkpoint (the previous one kept), ``visits`` (a coverage
        count grid) as visits.npy; call ``flush_rows`` first."""
        if visits is not None:
            atomic_write_with(self.path / "visits.npy", lambda f: np.save(f, visits))
        write_checkpoint(self.path, state)
        self.checkpoint_frames = frames
        self.status.update(frames=frames, checkpoint_frames=frames)

    def save_best(self, state: dict[str, Any], frames: int, success: float) -> None:
        """best.pt: the agent (networks and optimisers) of the best evaluation so far."""
        import io

        import torch

        buffer = io.BytesIO()
        torch.save(state, buffer)
        atomic_write(self.path / BEST, buffer.getvalue())
        self.status.update(best_frames=frames, best_success=success)

    def finish(self, summary: dict[str, Any], frames: int) -> None:
        atomic_write(self.path / "summary.json", json.dumps(summary, indent=2))
        self.status.update("finished", frames=frames)

    def pause(self, frames: int) -> None:
        self.status.update("interrupted", frames=frames)

    def kept(self) -> str:
        """What survives a failure, for its message."""
        if self.checkpoint_frames is None:
            return "No checkpoint had been written yet."
        return (
            f"The last good checkpoint ({self.checkpoint_frames:,} frames) is kept in "
            f"'{self.path / CHECKPOINT}'."
        )

    # ----------------------------------------------------------------- faults and signals

    @contextmanager
    def writing(self, frames: Callable[[], int]) -> Iterator[RunFolder]:
        """The trial's session: SIGINT/SIGTERM set ``stop_signal`` (the loop checkpoints at the
        next episode boundary; a second one stops at once); a fault becomes ``failed`` in
        run.json with one message; the sinks close and the lock goes, whatever happens."""
        try:
            with self.signals.catching():
                yield self
        except TrialInterrupted as stop:
            if self.status.data.get("status") == "running":  # a population's other member
                self.stop_signal = self.stop_signal or stop.signum
                self.interrupted(frames(), checkpointed=False)
            raise
        except KeyboardInterrupt:  # a second signal: stop at once, keep the last checkpoint
            raise self.interrupted(frames(), checkpointed=False) from None
        except NonFiniteError as err:
            self.status.try_update("failed", error=str(err))
            raise TrialFailed(str(err)) from None
        except OSError as err:
            raise TrialFailed(self.write_failed(err)) from None
        except BaseException as err:
            self.status.try_update("failed", error=f"{type(err).__name__}: {err}")
            raise
        finally:
            for sink in self.sinks:
                with suppress(OSError):
                    sink.close()
            self.lock.release()

    def write_failed(self, err: OSError) -> str:
        """A write into the folder failed: ``failed`` in run.json, and the one message."""
        message = (
            f"Writing to the run folder '{self.path}' failed: {err.strerror or err} "
            f"({getattr(err, 'filename', None) or 'a run file'}). {self.kept()}"
        )
        self.status.try_update("failed", error=message)
        return message

    def interrupted(self, frames: int, checkpointed: bool) -> TrialInterrupted:
        """Mark the run interrupted; the exception the trial raises for it (``checkpointed``
        False: it resumes from its last checkpoint, if it has one)."""
        signum = self.stop_signal or signal.SIGINT
        why = {"reason": OUTPUT_CLOSED} if signum == signal.SIGPIPE else {}
        self.status.try_update("interrupted", signal=signal_name(signum), **why)
        return TrialInterrupted(signum, self.path, frames, checkpointed, self.checkpoint_frames)
