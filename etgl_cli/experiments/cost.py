"""What a sweep's ``--dry-run`` says it would cost: per method, the trials left x frames /
frames/s, frames/s from the plan's finished trials in the sweep folder where there are some,
else from a short probe run of the method's first trial; CPU time, and the wall time on the
sweep's workers (``plan.run_experiment`` prints it before returning).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from etgl_cli.wording import plural

if TYPE_CHECKING:
    from rich.console import Console

    from etgl_cli.config import RunConfig
    from etgl_cli.experiments.sweep import SweepOptions
    from etgl_cli.experiments.sweep_trials import TrialSpec

PROBE_FRAMES = 3_000  # --dry-run: frames of the probe that measures a method's frames/s
PROBE_WARMUP = 1_000  # ... updates from here on, so the probe's rate includes them


@dataclass(frozen=True)
class ProbeSize:
    frames: int
    warmup: int  # updates from this frame on


@dataclass
class MethodCost:
    method: str
    trials_left: int
    frames: int
    fps: float
    # How fps was measured: the mean of this plan's finished trials, a probe run, or not at
    # all (no trial left, and none finished with a frames/s).
    measured_by: Literal["trials", "probe", "none"]
    finished_trials: int = 0  # "trials": how many gave the mean
    probe: ProbeSize | None = None  # "probe": the run that measured it


def probe_size(config: RunConfig) -> ProbeSize:
    """``PROBE_FRAMES``, or the trial's frames where it has fewer; the warm-up scaled with it
    (never more than the trial's own), so updates are in the probe's rate however short."""
    frames = min(PROBE_FRAMES, config.schedule.frames)
    return ProbeSize(frames, min(config.schedule.warmup, PROBE_WARMUP * frames // PROBE_FRAMES))


@dataclass
class CostEstimate:
    methods: list[MethodCost]
    workers: int
    population: int = 1  # --population: a method's trials this many to a process

    @property
    def cpu_s(self) -> float:
        return sum(m.trials_left * m.frames / m.fps for m in self.methods if m.fps > 0)

    @property
    def trials_left(self) -> int:
        return sum(m.trials_left for m in self.methods)

    @property
    def wall_s(self) -> float:
        # Whole processes (a trial, or a population of up to K) run one per worker: never
        # faster than the longest one. A population's own CPU gain is not counted.
        k = self.population
        units = sum(-(-m.trials_left // k) for m in self.methods)
        longest = max(
            (min(k, m.trials_left) * m.frames / m.fps for m in self.methods if m.trials_left),
            default=0.0,
        )
        return max(self.cpu_s / max(1, min(self.workers, units)), longest)


def probe_fps(config: RunConfig, size: ProbeSize) -> float:
    """Frames/s of ``config`` over a ``size`` run in a temporary folder (epsilon as at the
    start: for epsilon_t-greedy, the most trees)."""
    import tempfile

    from etgl_cli.trial import Trial

    schedule = config.schedule.model_copy(
        update={
            "frames": size.frames,
            "warmup": size.warmup,
            "eval_every": size.frames,
            "eval_episodes": 1,
            "checkpoint_every": 10 * size.frames,
        }
    )
    probe = config.model_copy(update={"schedule": schedule, "tensorboard": False})
    with tempfile.TemporaryDirectory(prefix="etgl-probe-") as tmp:
        result = Trial.start(probe, Path(tmp) / "probe").run()
    return float(result.fps)


def estimate_cost(
    trials: list[TrialSpec],
    method_label: str,
    frames: int,
    out: Path,
    options: SweepOptions,
    console: Console | None = None,
) -> CostEstimate:
    """Trials left x ``frames`` / frames/s per method (a trial's ``method_label`` label): frames/s
    from this plan's finished trials in ``out`` where there are some, else from a probe run
    (``probe_size``)."""
    import json

    from etgl_cli.experiments.sweep_trials import trial_dir
    from etgl_cli.runfolder.status import read_status

    by_method: dict[str, list[TrialSpec]] = {}
    for trial in trials:
        by_method.setdefault(str(trial.labels[method_label]), []).append(trial)
    costs = []
    for method, mine in by_method.items():
        rates, left = [], 0
        for spec in mine:
            folder = trial_dir(out, spec.id)
            status = read_status(folder) or {}
            summary_path = folder / "summary.json"
            if status.get("status") == "finished" and summary_path.is_file():
                summary = json.loads(summary_path.read_text())
                if summary.get("fps"):
                    rates.append(float(summary["fps"]))
                continue
            left += 1
        if rates:
            cost = MethodCost(method, left, frames, sum(rates) / len(rates), "trials", len(rates))
        elif left:
            size = probe_size(mine[0].config)
            if console is not None:
                console.print(
                    f"probing {method}: {size.frames:,} frames ...", highlight=False, markup=False
                )
            fps = probe_fps(mine[0].config, size)
            cost = MethodCost(method, left, frames, fps, "probe", probe=size)
        else:
            cost = MethodCost(method, left, frames, 0.0, "none")
        costs.append(cost)
    return CostEstimate(costs, planned_workers(options), options.population)


def planned_workers(options: SweepOptions) -> int:
    """How many trials the sweep runs at once (Ray's: 1 per task, the cluster decides)."""
    if options.workers is not None:
        return options.workers
    return (os.cpu_count() or 1) if options.executor == "local" else 1


def _hours(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _measured_from(cost: MethodCost) -> str:
    """The table's 'from' column: "3 trials", "probe" or "-"."""
    if cost.measured_by == "trials":
        return plural(cost.finished_trials, "trial")
    return "probe" if cost.measured_by == "probe" else "-"


def print_cost(console: Console, estimate: CostEstimate, options: SweepOptions) -> None:
    from rich.table import Table

    probed = any(m.measured_by == "probe" for m in estimate.methods)
    done = (
        "nothing was written; the probes ran in a temporary folder"
        if probed
        else "nothing was run or written"
    )
    table = Table(title=f"estimated cost (--dry-run: {done})")
    table.add_column("method", overflow="fold")
    for column in ("trials left", "frames each", "frames/s", "CPU time", "from"):
        table.add_column(column, justify="left" if column == "from" else "right")
    for m in estimate.methods:
        cpu = m.trials_left * m.frames / m.fps if m.fps > 0 else 0.0
        table.add_row(
            m.method,
            str(m.trials_left),
            f"{m.frames:,}",
            f"{m.fps:,.0f}" if m.fps else "-",
            _hours(cpu),
            _measured_from(m),
        )
    console.print(table)
    where = (
        plural(estimate.workers, "worker")
        if options.executor == "local"
        else "Ray (wall time: CPU time / the cluster's free CPUs)"
    )
    if estimate.population > 1:
        where += (
            f", each method's seeds {estimate.population} to a process (--population; its "
            "stacked updates' CPU saving, 1.0-1.6x measured, not counted)"
        )
    how = []
    if any(m.measured_by == "trials" for m in estimate.methods):
        how.append("'N trials': the mean frames/s of this plan's finished trials in the folder")
    probes = [m.probe for m in estimate.methods if m.probe is not None]
    if probes:  # methods of one plan probe alike, unless their configs' warm-ups differ
        frames = " or ".join(f"{n:,}" for n in sorted({p.frames for p in probes}))
        warmup = " or ".join(f"{n:,}" for n in sorted({p.warmup for p in probes}))
        how.append(
            f"'probe': a {frames}-frame run of the method's first trial config, updates "
            f"from frame {warmup}, epsilon as at the start (epsilon_t-greedy's trees "
            "cost most there, so ETGL methods cost less later in training)"
        )
    console.print(
        f"total: {plural(estimate.trials_left, 'trial')}, {_hours(estimate.cpu_s)} of CPU time; "
        "about "
        f"{_hours(estimate.wall_s)} of wall time on {where}, one core each (more on a busy "
        f"machine). frames/s from {'; '.join(how) or 'nothing (no trial left)'}.",
        highlight=False,
        markup=False,
        soft_wrap=True,
    )
