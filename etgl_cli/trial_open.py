"""Opening a trial: the one way a run folder becomes a trial to run, or the result it holds.

``etgl train``, ``--resume``, the sweep executors and a population's members all go through
``open_trial`` (``run_or_resume`` runs what it opens): a folder with no run starts one, a run
with no checkpoint yet starts again in place, a checkpointed run continues from its checkpoint
(``Trial.from_checkpoint``), and a finished run gives its result back unless ``frames`` extends
it. A config given for a folder must be the one it was started with."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from etgl_cli.config import RunConfig, differences_text, trial_differences
from etgl_cli.errors import UserError
from etgl_cli.records import Sink
from etgl_cli.runfolder.checkpoints import CHECKPOINT, PREVIOUS
from etgl_cli.runfolder.files import clear_run_files
from etgl_cli.runfolder.lock import RunLock, in_use
from etgl_cli.runfolder.run_config import load_run_config, with_frames
from etgl_cli.runfolder.status import RunFolderState, inspect_run
from etgl_cli.trial import Trial
from etgl_cli.trial_state import TrialResult


def run_trial(config: RunConfig, run_dir: Path, sinks: Sequence[Sink] = ()) -> TrialResult:
    """Train one fresh agent from ``config`` into ``run_dir`` (which must hold no run)."""
    return Trial.start(config, run_dir, sinks).run()


def run_or_resume(
    config: RunConfig | None,
    run_dir: Path,
    sinks: Sequence[Sink] = (),
    frames: int | None = None,
) -> TrialResult:
    """Whatever the folder needs: start it, resume it from its checkpoint, or return its result.

    ``config`` None means the folder's own config (``etgl train --resume``); otherwise it must
    equal the folder's, so a sweep never mixes two plans in one folder. ``frames`` above a
    finished run's total extends it.
    """
    opened = open_trial(config, run_dir, sinks, frames)
    return opened if isinstance(opened, TrialResult) else opened.run()


def open_trial(
    config: RunConfig | None,
    run_dir: Path,
    sinks: Sequence[Sink] = (),
    frames: int | None = None,
    track: Sequence[str] | None = None,
) -> Trial | TrialResult:
    """``run_or_resume``'s trial before it runs: new, restarted in place or from its checkpoint,
    or the finished run's result. ``etgl train --resume``, the sweeps and a population's
    members all open a trial here (``track``: a continued run's trackers from now on; None:
    its own)."""
    folder = inspect_run(run_dir)
    if not folder.holds_run:
        if config is None:
            raise UserError(
                f"'{run_dir}' holds no etgl run to resume (no config.toml, metrics.csv or "
                "checkpoint.pt); give the folder a run was written to."
            )
        return Trial.start(config, run_dir, sinks)
    saved = load_run_config(run_dir)
    changed = trial_differences(saved, config) if config is not None else []
    if changed:
        raise UserError(
            f"'{run_dir}' holds a run of a different config ({differences_text(changed)}); "
            "etgl never mixes two configs in one folder, and a run continues only the config "
            "it was started with. Use another folder, or resume it with its own config."
        )
    if folder.holder is not None:
        raise in_use(run_dir, folder.holder)
    if folder.summary is not None and (frames is None or frames <= folder.summary["frames"]):
        return TrialResult.from_dict(folder.summary)
    if not folder.has_checkpoint:
        refuse_lost_checkpoints(folder)
        config = config or saved
        if track is not None:
            config = config.model_copy(update={"track": list(track)})
        return restart_trial(config, run_dir, sinks, frames=frames)
    return Trial.from_checkpoint(run_dir, sinks, frames=frames, track=track)


def refuse_lost_checkpoints(folder: RunFolderState) -> None:
    """A folder with no checkpoint restarts from scratch, unless it had one (finished, or
    run.json names one): then its checkpoints were deleted, and a restart would train over
    results it cannot give back."""
    if folder.recorded != "finished" and not folder.checkpoint_frames:
        return
    path, frames = folder.path, max(folder.frames, folder.checkpoint_frames)
    what = (
        f"a finished run of {frames:,} frames"
        if folder.recorded == "finished"
        else f"a run checkpointed at {folder.checkpoint_frames:,} frames"
    )
    raise UserError(
        f"'{path}' holds {what} (its metrics.csv and episodes.csv), but its checkpoint files "
        f"({CHECKPOINT}, {PREVIOUS}) are gone, so it cannot be continued: starting it over "
        "in place would train over those results. To train longer, start a new run with its "
        f"config (the same config and seed give the same first frames): etgl train --config "
        f"{path / 'config.toml'} --frames N --out NEW_FOLDER. To train it again in place, "
        "remove the folder first (in a sweep: remove the trial's folder and rerun the sweep "
        "command)."
    )


def restart_trial(
    config: RunConfig, run_dir: Path, sinks: Sequence[Sink] = (), frames: int | None = None
) -> Trial:
    """A run folder with no checkpoint yet has nothing to continue: start it again, in place."""
    if frames is not None:
        config = with_frames(config, frames)
    lock = RunLock(run_dir).acquire()  # before anything is deleted: one writer only
    try:
        clear_run_files(run_dir)
        return Trial.start(config, run_dir, sinks, lock=lock)
    except BaseException:
        lock.release()
        raise
