"""The statistics of ``etgl report``: runs grouped by environment, method and protocol, each
group's statistics over its runs (IQM, 95% stratified bootstrap CI, mean and std:
``stats.py``), and the probabilities of improvement between methods; ``report.py`` writes and
prints them.

Groups: runs are grouped by environment, method and protocol (a sweep trial's ``method`` and
``protocol`` labels; a lone run's preset, with the strategies it switched, e.g.
``ddpg[explorer=et-greedy]``, protocol "not recorded"), so a quick run is never averaged with
a thesis-protocol one.

Per group, each statistic over the runs that have it (``stats.py``: IQM and its CI; the CSV
also has the mean and standard deviation, the thesis's statistic):

- final / best success: the last / highest ``eval_success`` of every *finished* run;
- final / best coverage: likewise for ``coverage`` (envs with a coverage spec);
- success at a checkpoint c (``--at``; default 1/6, 1/2 and all of the most common planned
  frame budget: 1M, 3M, 6M for the thesis's 6M): the first evaluation at or after c frames
  (evaluations land at episode ends) of every run that got there, finished or not; the CSV
  says at which frames those evaluations were, on average.

Never silently averaged: unfinished runs (left out of final and best), finished runs of
different lengths, runs missing evaluations (fewer rows than their frames / eval_every) and
checkpoints some runs did not reach are written beside the numbers (the ``runs`` and ``n``
columns, and a note per method). Probability of improvement (P(X > Y) on final success; ties
count half): the whole matrix per environment, with CIs for the reference method (``--reference``,
default the first) against each other one.
"""

from __future__ import annotations

import math
import shlex
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from etgl_cli.errors import UserError, did_you_mean
from etgl_cli.wording import WholeLine, plural

if TYPE_CHECKING:
    from etgl_cli.experiments.runs import RunRecord
    from etgl_cli.experiments.stats import Backend, Interval

AXIS_TEXT = "env steps (frames + the tree steps real-time trees walk)"
# --------------------------------------------------------------------------- frames text


def frames_text(frames: float) -> str:
    """1000000 -> 1M, 300000 -> 300k, 1500000 -> 1.5M, 2003 -> 2003."""
    for unit, size in (("M", 1_000_000), ("k", 1_000)):
        if frames >= size:
            value = frames / size
            if abs(value * 100 - round(value * 100)) < 1e-9:
                return f"{value:g}{unit}"
    return f"{frames:g}" if isinstance(frames, float) else str(frames)


def default_checkpoints(runs: list[RunRecord]) -> list[int]:
    """1/6, 1/2 and all of the most common planned frames (1M, 3M, 6M for 6M)."""
    budget = Counter(r.planned_frames for r in runs).most_common(1)[0][0]
    # Readable columns: 400k gives 67k, 200k, 400k rather than 66666.
    sixth = round(budget / 6, -3) if budget >= 6_000 else budget // 6
    return sorted({max(1, int(sixth)), max(1, budget // 2), budget})


# --------------------------------------------------------------------------- statistics


@dataclass
class Cell:
    """One statistic of one group: the runs' values and their IQM, CI, mean and std."""

    values: list[float]
    eligible: int  # runs that could have had it
    interval: Interval | None = None
    mean: float | None = None
    std: float | None = None
    at_frames: float | None = None  # checkpoints: mean frames of the evaluations used

    @property
    def n(self) -> int:
        return len(self.values)


@dataclass
class Group:
    env: str
    method: str
    protocol: str
    runs: list[RunRecord]
    cells: dict[str, Cell] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def finished(self) -> list[RunRecord]:
        return [r for r in self.runs if r.finished]

    @property
    def planned(self) -> list[int]:
        return sorted({r.planned_frames for r in self.runs})

    def runs_text(self) -> str:
        done = len(self.finished)
        counts = Counter(r.status for r in self.runs if not r.finished)
        rest = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
        return f"{done}/{len(self.runs)}" + (f" ({rest})" if rest else "")


def metric_names(checkpoints: list[int]) -> list[str]:
    names = ["final success", "best success", "final coverage", "best coverage"]
    return names + [f"success@{frames_text(c)}" for c in checkpoints]


def _fill(
    group: Group, checkpoints: list[int], axis: str = "frames"
) -> tuple[dict[str, list[tuple[int, float]]], dict[str, list[int]]]:
    """(run index, value) per statistic, and the frames of the checkpoint evaluations used;
    writes the group's notes about what is missing."""
    values: dict[str, list[tuple[int, float]]] = {m: [] for m in metric_names(checkpoints)}
    group.notes.clear()
    at_frames: dict[str, list[int]] = {}
    for i, run in enumerate(group.runs):
        successes, coverages = run.successes(), run.coverages()
        if run.finished and successes:
            values["final success"].append((i, successes[-1]))
            values["best success"].append((i, max(successes)))
            if coverages:
                values["final coverage"].append((i, coverages[-1]))
                values["best coverage"].append((i, max(coverages)))
        for c in checkpoints:
            found = run.at(c, axis)
            if found is not None and found.success is not None:
                name = f"success@{frames_text(c)}"
                values[name].append((i, found.success))
                at_frames.setdefault(name, []).append(found.at_axis(axis))
        group.notes += [f"seed {run.seed}: damaged: {problem}" for problem in run.problems]
        if run.missing_evaluations:
            group.notes.append(
                f"seed {run.seed}: {plural(run.missing_evaluations, 'evaluation')} missing "
                f"from its metrics.csv ({len(successes)} rows for {run.frames_done:,} frames, "
                f"one due every {run.eval_every:,})"
            )
    unfinished = [r for r in group.runs if not r.finished]
    if unfinished:
        # The last evaluation's frames: a run stopped between evaluations ran further (its
        # run.json says how far), but its curve ends there.
        parts = [
            f"seed {r.seed} {r.status}, last evaluated at {r.frames_done:,} frames"
            for r in unfinished
        ]
        group.notes.append(
            f"{len(unfinished)} of {len(group.runs)} runs not finished ({'; '.join(parts)}): "
            "left out of final and best"
        )
    planned = group.planned
    if len(planned) > 1:
        group.notes.append(
            f"runs of different lengths (planned for {', '.join(f'{p:,}' for p in planned)} "
            "frames): their final values are read at different frames"
        )
    for c in checkpoints:
        name = f"success@{frames_text(c)}"
        got = len(values[name])
        if got < len(group.runs):
            unit = "frames" if axis == "frames" else "env steps"
            group.notes.append(f"{name}: {got} of {len(group.runs)} runs reached {c:,} {unit}")
    return values, at_frames


def summarise_group(
    group: Group,
    checkpoints: list[int],
    reps: int,
    seed: int,
    backend: Backend,
    axis: str = "frames",
) -> None:
    """Fill ``group.cells``: per statistic, the IQM and CI (one bootstrap per set of runs
    that share the same statistics), mean and std."""
    import numpy as np

    from etgl_cli.experiments.stats import iqm_intervals, mean_std

    values, at_frames = _fill(group, checkpoints, axis)
    by_runs: dict[tuple[int, ...], list[str]] = {}
    for name, pairs in values.items():
        if pairs:
            by_runs.setdefault(tuple(i for i, _ in pairs), []).append(name)
    for runs, names in by_runs.items():
        matrix = np.array([[dict(values[n])[i] for n in names] for i in runs], dtype=np.float64)
        intervals = iqm_intervals(matrix, reps=reps, seed=seed, backend=backend)
        for k, name in enumerate(names):
            column = matrix[:, k].tolist()
            mean, std = mean_std(column)
            frames = at_frames.get(name)
            group.cells[name] = Cell(
                column,
                len(group.runs) if name.startswith("success@") else len(group.finished),
                intervals[k],
                mean,
                std,
                float(np.mean(frames)) if frames else None,
            )
    for name in values:
        if name not in group.cells:
            eligible = len(group.runs) if name.startswith("success@") else len(group.finished)
            group.cells[name] = Cell([], eligible)


@dataclass
class Improvement:
    env: str
    protocol: str
    x: str
    y: str
    runs_x: int
    runs_y: int
    interval: Interval  # point only (low = high = nan) where no CI was computed

    @property
    def has_ci(self) -> bool:
        return not math.isnan(self.interval.low)


@dataclass
class Section:
    """One environment and protocol: its groups and their probabilities of improvement."""

    env: str
    protocol: str
    groups: list[Group]
    improvements: list[Improvement]
    reference: str | None


@dataclass
class Report:
    sections: list[Section]
    checkpoints: list[int]
    reps: int
    seed: int
    backend: Backend
    run_commands: list[str]
    report_command: str
    axis: str = "frames"  # where success@c is read: frames, or env-steps (+ tree steps)

    @property
    def has_coverage(self) -> bool:
        return any(g.cells["final coverage"].n for s in self.sections for g in s.groups)

    def columns(self) -> list[str]:
        names = metric_names(self.checkpoints)
        if not self.has_coverage:
            names = [n for n in names if "coverage" not in n]
        return names

    def title(self, section: Section) -> str:
        from etgl_cli.experiments.quick import protocol_title

        runs = [r for g in section.groups for r in g.runs]
        planned = sorted({r.planned_frames for r in runs})
        configs = [r.config for r in runs]
        return f"{section.env}: {protocol_title(section.protocol, planned, configs)}"

    def lines(self, section: Section | None = None) -> list[str]:
        """How the numbers were made (every table and figure carries these)."""
        from etgl_cli.experiments.quick import protocol_text
        from etgl_cli.experiments.stats import BOOTSTRAP_REPS, CONFIDENCE, backend_text

        sections = [section] if section is not None else self.sections
        out = []
        for s in sections:
            runs = [r for g in s.groups for r in g.runs]
            planned = sorted({r.planned_frames for r in runs})
            seeds = sorted({r.seed for r in runs})
            one = planned[0] if len(planned) == 1 else None
            configs = [r.config for r in runs]
            out.append(f"{s.env}: protocol: {protocol_text(s.protocol, one, configs)}")
            out.append(
                f"{s.env}: frames: {', '.join(f'{p:,}' for p in planned)} per run; seeds: "
                f"{len(seeds)} ({', '.join(map(str, seeds))}); {plural(len(runs), 'run')}"
            )
        reps = f"{self.reps:,} resamples" + (" (default)" if self.reps == BOOTSTRAP_REPS else "")
        out.append(
            f"statistic: interquartile mean (IQM) over runs, {CONFIDENCE:.0%} stratified "
            f"bootstrap CI ({reps}, seed {self.seed}); {backend_text(self.backend)}; the CSV "
            "also has mean and std (the thesis's statistic)"
        )
        out.append(
            "final / best: last / highest evaluation of each finished run; success@c: the "
            f"first evaluation at or after c {'frames' if self.axis == 'frames' else AXIS_TEXT}; "
            "P(X > Y): probability of improvement on final success (ties count half)"
        )
        for command in self.run_commands:
            out.append(WholeLine(f"runs made by: {command}"))
        out.append(WholeLine(f"report: {self.report_command}"))
        return out


def _improvements(
    env: str,
    protocol: str,
    groups: list[Group],
    reference: str | None,
    reps: int,
    seed: int,
    backend: Backend,
) -> tuple[list[Improvement], str | None]:
    from etgl_cli.experiments.stats import (
        Interval,
        improvement_interval,
        probability_of_improvement,
    )

    scored = [g for g in groups if g.cells["final success"].n]
    if len(scored) < 2:
        return [], None
    names = [g.method for g in scored]
    ref = reference if reference in names else names[0]
    out = []
    for gx in scored:
        for gy in scored:
            if gx is gy:
                continue
            x, y = gx.cells["final success"].values, gy.cells["final success"].values
            if gx.method == ref:
                interval = improvement_interval(x, y, reps=reps, seed=seed, backend=backend)
            else:
                point = probability_of_improvement(x, y)
                interval = Interval(point, math.nan, math.nan)
            out.append(Improvement(env, protocol, gx.method, gy.method, len(x), len(y), interval))
    return out, ref


def build_report(
    runs: list[RunRecord],
    *,
    checkpoints: list[int] | None = None,
    reps: int | None = None,
    seed: int | None = None,
    backend: Backend | None = None,
    reference: str | None = None,
    command_dirs: list[Path] | None = None,
    command_args: list[str] | None = None,
    axis: str = "frames",
) -> Report:
    """The report of ``runs``: groups by (env, method, protocol), their statistics, and the
    probabilities of improvement per (env, protocol); ``success@c`` read at c ``axis``
    (frames, or env-steps)."""
    from etgl_cli.experiments.stats import BOOTSTRAP_REPS, BOOTSTRAP_SEED, default_backend

    if not runs:
        raise UserError("There are no runs to report.")
    checkpoints = checkpoints or default_checkpoints(runs)
    reps = reps or BOOTSTRAP_REPS
    seed = BOOTSTRAP_SEED if seed is None else seed
    backend = backend or default_backend()
    groups: dict[tuple[str, str, str], Group] = {}
    for run in runs:
        key = (run.env, run.method, run.protocol)
        groups.setdefault(key, Group(*key, runs=[])).runs.append(run)
    for group in groups.values():
        group.runs.sort(key=lambda r: r.seed)
        summarise_group(group, checkpoints, reps, seed, backend, axis)
    by_section: dict[tuple[str, str], list[Group]] = {}
    for group in groups.values():
        by_section.setdefault((group.env, group.protocol), []).append(group)
    if reference is not None:
        methods = {g.method for g in groups.values()}
        if reference not in methods:
            raise UserError(
                f"--reference '{reference}' is not a method of these runs."
                f"{did_you_mean(reference, methods)} Methods: {', '.join(sorted(methods))}."
            )
    sections = []
    for (env, protocol), members in by_section.items():
        improvements, ref = _improvements(env, protocol, members, reference, reps, seed, backend)
        sections.append(Section(env, protocol, members, improvements, ref))
    commands = list(dict.fromkeys(r.command for r in runs if r.command))
    if any(r.command is None for r in runs):
        commands.append("etgl train (each run's config.toml says how)")
    dirs = command_dirs if command_dirs is not None else sorted({r.run_dir for r in runs})
    report_command = shlex.join(["etgl", "report", *map(str, dirs), *(command_args or [])])
    return Report(sections, checkpoints, reps, seed, backend, commands, report_command, axis)
