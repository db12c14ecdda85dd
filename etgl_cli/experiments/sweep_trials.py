"""A sweep's trials: what each one is (``TrialSpec``), where its run folder lies in the sweep
folder, and what became of it (``TrialOutcome``, read back from its folder; ``SweepResult``, a
whole sweep's)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from etgl_cli.config import RunConfig

TRIALS_DIR = "trials"
ERRORS_DIR = "errors"

TrialStatus = Literal["finished", "failed", "interrupted", "running", "pending"]


@dataclass
class TrialSpec:
    """One trial of a plan: a readable id (its folder name), its config and its labels."""

    id: str
    config: RunConfig
    labels: dict[str, Any] = field(default_factory=dict)


@dataclass
class SweepPlan:
    """A sweep folder's ``sweep.json``, its configs validated again (``load_sweep``)."""

    kind: str
    command: list[str]
    created: str
    trials: list[TrialSpec]


@dataclass
class TrialOutcome:
    """What became of one trial: ``summary`` (its summary.json) when finished, else ``error``.

    ``status``: ``finished``; ``failed`` (``error`` says why); ``interrupted`` (stopped, resumes
    from its checkpoint); ``pending`` (not started); ``running`` (only from ``load_sweep``,
    while another process runs it). ``reused``: it had finished before this sweep started.
    """

    id: str
    labels: dict[str, Any]
    status: TrialStatus
    run_dir: Path
    summary: dict[str, Any] | None = None
    error: str | None = None
    reused: bool = False
    checkpoint_frames: int = 0  # where a resumed trial starts (the sweep's ETA counts from it)

    @property
    def error_line(self) -> str:
        lines = (self.error or "").strip().splitlines()
        return lines[0] if lines else ""


@dataclass
class SweepResult:
    kind: str
    out: Path
    outcomes: list[TrialOutcome]
    command: list[str]
    stop_signal: int | None = None  # the signal that interrupted the sweep (None: none)
    wall_s: float = 0.0

    @property
    def interrupted(self) -> bool:
        return self.stop_signal is not None

    @property
    def finished(self) -> list[TrialOutcome]:
        return [o for o in self.outcomes if o.status == "finished"]

    @property
    def failed(self) -> list[TrialOutcome]:
        return [o for o in self.outcomes if o.status == "failed"]

    @property
    def exit_code(self) -> int:
        """128 + the signal if interrupted (130 SIGINT, 143 SIGTERM, as ``etgl train``), 1 if a
        trial failed, else 0."""
        if self.stop_signal is not None:
            return 128 + self.stop_signal
        return 1 if self.failed else 0

    def by_id(self) -> dict[str, TrialOutcome]:
        return {o.id: o for o in self.outcomes}


def trial_dir(out: Path, trial: str) -> Path:
    return out / TRIALS_DIR / trial


def outcome_from_folder(out: Path, spec: TrialSpec) -> TrialOutcome:
    from etgl_cli.runfolder.status import inspect_run

    run_dir = trial_dir(out, spec.id)
    outcome = TrialOutcome(spec.id, spec.labels, "pending", run_dir)
    folder = inspect_run(run_dir)
    recorded = folder.recorded
    error_file = out / ERRORS_DIR / f"{spec.id}.txt"
    if folder.finished:
        outcome.status, outcome.summary = "finished", folder.summary
    elif recorded == "running" and folder.holder is not None:
        outcome.status = "running"
    elif recorded == "interrupted":  # a rerun after an old failure: the error is stale
        outcome.status = "interrupted"
    elif error_file.is_file():
        outcome.status, outcome.error = "failed", error_file.read_text()
    elif recorded == "failed":
        outcome.status, outcome.error = "failed", str(folder.status.get("error") or "failed")
    elif recorded in ("running", "interrupted"):
        outcome.status = "interrupted"
    outcome.checkpoint_frames = folder.checkpoint_frames
    return outcome
