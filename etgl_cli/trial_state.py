"""What a trial counts and what it gives back: ``LoopState``, the loop's counters (with the
components' states, all a continuation needs: a checkpoint holds it as a dict), and
``TrialResult``, the finished run's numbers (its ``summary.json``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

LOSSES = ("critic_loss", "actor_loss")  # the update statistics the metrics rows average


@dataclass
class LoopState:
    """The loop's counters: with the components' states, all a continuation needs. A
    checkpoint holds ``asdict`` of it, so a field renamed here is a checkpoint format change."""

    frames: int = 0
    episodes: int = 0
    tree_steps: int = 0
    updates: int = 0
    next_eval: int = 0
    next_checkpoint: int = 0
    update_credit: float = 0.0  # updates earned by stored frames, not yet run
    last_eval_frames: int = -1
    evals: list[tuple[float, float]] = field(default_factory=list)
    loss_sums: dict[str, Any] = field(default_factory=dict)  # tensors: no sync per update
    loss_count: int = 0
    wall_s: float = 0.0  # wall time of the sessions before this one
    coverage_threshold: float | None = None  # K, fixed at the start (envs with coverage)
    csv_rows: dict[str, int] = field(default_factory=dict)
    best_success: float | None = None  # the best evaluation so far (best.pt holds its agent)

    def count_update(self, stats: dict[str, Any]) -> None:
        """One update's losses into the sums the next metrics row averages."""
        for key in LOSSES:
            if key in stats:
                self.loss_sums[key] = self.loss_sums.get(key, 0.0) + stats[key]
        self.loss_count += 1
        self.updates += 1

    def mean_losses(self) -> dict[str, float]:
        """Each loss's mean over the updates since the last evaluation (none: empty)."""
        if not self.loss_count:
            return {}
        return {k: float(v) / self.loss_count for k, v in self.loss_sums.items()}


def next_due(due: int, frames: int, every: int) -> int:
    """The first of ``due``, ``due + every``, ... past ``frames``: one evaluation or checkpoint
    per episode boundary, however many ``every`` the episode ran past."""
    while due <= frames:
        due += every
    return due


def evaluations_due(episode_ends: list[int], every: int) -> int:
    """How many evaluations a run whose episodes ended at ``episode_ends`` frames made, by
    ``next_due``'s rule: one at each boundary that reached the next multiple of ``every``
    (an episode longer than ``every`` makes one, not several)."""
    count, due = 0, every
    for frames in episode_ends:
        if frames >= due:
            count += 1
            due = next_due(due, frames, every)
    return count


@dataclass
class TrialResult:
    run_dir: Path
    frames: int
    episodes: int
    final_success: float
    best_success: float
    final_return: float
    tree_steps: int
    updates: int
    wall_s: float
    fps: float
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def of(cls, run_dir: Path, state: LoopState, wall: float, extra: dict[str, Any]) -> TrialResult:
        """The result of the run in ``run_dir`` as ``state`` counts it after ``wall`` seconds."""
        final_success, final_return = state.evals[-1]
        return cls(
            run_dir=run_dir,
            frames=state.frames,
            episodes=state.episodes,
            final_success=final_success,
            best_success=max(v for v, _ in state.evals),
            final_return=final_return,
            tree_steps=state.tree_steps,
            updates=state.updates,
            wall_s=wall,
            fps=state.frames / max(wall, 1e-9),
            extra=extra,
        )

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k not in ("run_dir", "extra")}
        out["run_dir"] = str(self.run_dir)
        out.update(self.extra)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrialResult:
        known = {f for f in cls.__dataclass_fields__ if f not in ("run_dir", "extra")}
        return cls(
            run_dir=Path(data["run_dir"]),
            **{k: data[k] for k in known},
            extra={k: v for k, v in data.items() if k not in known and k != "run_dir"},
        )
