"""How a trial stops before its end: it fails (``TrialFailed``) or a signal interrupts it
(``TrialInterrupted``). The trial raises them; its ``RunFolder`` turns a fault or a signal into
them and into the status ``run.json`` records; the CLI and the executors turn them into an exit
code (1, or 128 + the signal)."""

from __future__ import annotations

from pathlib import Path

from etgl_cli.signals import stop_reason
from etgl_cli.wording import etgl_program


class TrialFailed(Exception):
    """The trial stopped at run time (a non-finite loss, a full disk...): ``run.json`` says
    ``failed`` with this message, and the last good checkpoint is kept."""


class NonFiniteError(Exception):
    """A loss or a network parameter became NaN or inf (turned into ``TrialFailed``)."""


class TrialInterrupted(Exception):
    """SIGINT or SIGTERM (or SIGPIPE: its output closed): the trial checkpointed and marked
    itself ``interrupted``, or stopped at once from its last checkpoint (``checkpointed``
    False: a second signal, or work too long to finish within seconds); ``exit_code`` is 130,
    143 (or 141)."""

    def __init__(
        self,
        signum: int,
        run_dir: Path,
        frames: int,
        checkpointed: bool,
        last_checkpoint: int | None = None,
    ) -> None:
        self.signum, self.run_dir, self.frames = signum, run_dir, frames
        self.checkpointed = checkpointed
        self.exit_code = 128 + signum
        if checkpointed:
            how = f"at {frames:,} frames, checkpointed there; resume with"
        elif last_checkpoint is not None:
            how = (
                "at once, before its next checkpoint; resume from its last checkpoint "
                f"({last_checkpoint:,} frames) with"
            )
        else:
            how = "at once, before its first checkpoint; start it again with"
        super().__init__(
            f"interrupted ({stop_reason(signum)}) {how}: {etgl_program()} train --resume {run_dir}"
        )
