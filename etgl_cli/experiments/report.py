"""``etgl report DIR...``: per method, final and best success and coverage, the interquartile
mean with 95% stratified bootstrap CIs, the probability of improvement between methods, and
the success rate at fixed frame checkpoints; printed as a rich table, saved as CSV and Markdown.

Inputs: run folders (``etgl train``), sweep folders (``sweep.json``: ``etgl compare``,
``ablate``, ``coverage``) or folders that hold either one level down (``runs/``). Each run is
read from its own files alone: ``config.toml`` (or the sweep plan's config), ``run.json``
(status), ``metrics.csv`` (``eval_success`` and ``coverage`` at every evaluation).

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

Outputs, in ``--out`` (default: the folder given, when one sweep folder or folder of runs is):
``report.csv`` (a row per group), ``improvement.csv`` (a row per pair), ``report.md``; with
``--html`` also the figures and ``report.html``, one self-contained page (html_report.py).
"""

from __future__ import annotations

import csv
import math
import shlex
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from etgl_cli.errors import UserError, did_you_mean
from etgl_cli.experiments.runs import (
    RunRecord,
    collect_runs,
    output_folder,
    parse_backend,
    warn_damaged,
)
from etgl_cli.options import COUNT_FORMS, count_option, read_count
from etgl_cli.wording import plural

if TYPE_CHECKING:
    from rich.console import Console

    from etgl_cli.experiments.stats import Backend, Interval

REPORT_FILES = ("report.csv", "improvement.csv", "report.md")
# --------------------------------------------------------------------------- frames text


def frames_text(frames: float) -> str:
    """1000000 -> 1M, 300000 -> 300k, 1500000 -> 1.5M, 2003 -> 2003."""
    for unit, size in (("M", 1_000_000), ("k", 1_000)):
        if frames >= size:
            value = frames / size
            if abs(value * 100 - round(value * 100)) < 1e-9:
                return f"{value:g}{unit}"
    return f"{frames:g}" if isinstance(frames, float) else str(frames)


def parse_checkpoints(text: str) -> list[int]:
    """``1M,3M,6M`` / ``300k`` / ``250000`` (each as ``read_count`` reads a count flag) ->
    frames, sorted; anything else is a UserError."""
    values = []
    for part in text.split(","):
        value = read_count(part)
        if value is None or value < 1:
            raise UserError(
                f"--at '{text}': '{part.strip()}' is not a frame count; write whole frames "
                f"({COUNT_FORMS}), comma-separated, e.g. --at 1M,3M,6M or --at 50k,150k."
            )
        values.append(value)
    return sorted(set(values))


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
        parts = [f"seed {r.seed} {r.status} at {r.frames_done:,} frames" for r in unfinished]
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
            out.append(f"runs made by: {command}")
        out.append(f"report: {self.report_command}")
        return out

    def write(self, out: Path) -> list[Path]:
        """report.csv, improvement.csv, report.md into ``out`` (created)."""
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / name for name in REPORT_FILES]
        write_csv(paths[0], self)
        write_improvements(paths[1], self)
        write_markdown(paths[2], self)
        return paths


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


# --------------------------------------------------------------------------- output


def _cell_text(cell: Cell, sep: str = " ") -> str:
    if cell.interval is None:
        return "-" if cell.eligible else "n/a"
    i = cell.interval
    text = f"{i.point:.2f}" if cell.n == 1 else f"{i.point:.2f}{sep}[{i.low:.2f}, {i.high:.2f}]"
    if cell.n < cell.eligible:
        text += f" ({cell.n}/{cell.eligible})"
    return text


def table_rows(
    report: Report, section: Section, sep: str = " ", columns: list[str] | None = None
) -> tuple[list[str], list[list[str]]]:
    """The table of one section: method, runs, frames, then ``columns`` (default: all)."""
    columns = report.columns() if columns is None else columns
    header = ["method", "runs", "frames", *columns]
    rows = []
    for g in section.groups:
        # Planned frames (a finished run overshoots them by less than one episode).
        frames = frames_text(g.planned[0])
        if len(g.planned) > 1:
            frames += f"-{frames_text(g.planned[-1])} (mixed)"
        rows.append(
            [g.method, g.runs_text(), frames, *(_cell_text(g.cells[c], sep) for c in columns)]
        )
    return header, rows


def _fmt(value: float | None) -> str:
    return (
        "" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.6g}"
    )


def csv_header(report: Report) -> list[str]:
    head = [
        "env",
        "method",
        "protocol",
        "runs",
        "finished",
        "seeds",
        "planned_frames",
        "frames_min",
        "frames_max",
    ]
    for name in metric_names(report.checkpoints):
        key = name.replace(" ", "_").replace("@", "_at_")
        head += [f"{key}_{part}" for part in ("iqm", "low", "high", "mean", "std", "n")]
        if name.startswith("success@"):
            head.append(f"{key}_frames")
    return [*head, "notes"]


def write_csv(path: Path, report: Report) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(csv_header(report))
        for section in report.sections:
            for g in section.groups:
                done = [r.frames_done for r in g.runs if r.evals]
                row: list[Any] = [
                    g.env,
                    g.method,
                    g.protocol,
                    len(g.runs),
                    len(g.finished),
                    " ".join(str(r.seed) for r in g.runs),
                    " ".join(str(p) for p in g.planned),
                    min(done) if done else "",
                    max(done) if done else "",
                ]
                for name in metric_names(report.checkpoints):
                    cell = g.cells[name]
                    i = cell.interval
                    row += [
                        _fmt(i.point if i else None),
                        _fmt(i.low if i else None),
                        _fmt(i.high if i else None),
                        _fmt(cell.mean),
                        _fmt(cell.std),
                        cell.n,
                    ]
                    if name.startswith("success@"):
                        row.append(_fmt(cell.at_frames))
                row.append("; ".join(g.notes))
                writer.writerow(row)


IMPROVEMENT_COLUMNS = (
    "env",
    "protocol",
    "method_x",
    "method_y",
    "p_x_better",
    "low",
    "high",
    "runs_x",
    "runs_y",
    "score",
)


def write_improvements(path: Path, report: Report) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(IMPROVEMENT_COLUMNS)
        for section in report.sections:
            for imp in section.improvements:
                i = imp.interval
                writer.writerow(
                    [
                        imp.env,
                        imp.protocol,
                        imp.x,
                        imp.y,
                        _fmt(i.point),
                        _fmt(i.low),
                        _fmt(i.high),
                        imp.runs_x,
                        imp.runs_y,
                        "final success",
                    ]
                )


def _poi_matrix(section: Section) -> tuple[list[str], list[list[str]]]:
    methods = list(dict.fromkeys(imp.x for imp in section.improvements))
    table = {(imp.x, imp.y): imp.interval.point for imp in section.improvements}
    header = ["P(row > column)", *methods]
    rows = [[x, *("-" if x == y else f"{table[(x, y)]:.2f}" for y in methods)] for x in methods]
    return header, rows


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "| " + " | ".join(["---"] + ["---:"] * (len(header) - 1)) + " |",
        *("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in rows),
    ]


def write_markdown(path: Path, report: Report) -> None:
    lines = ["# etgl report", ""]
    for section in report.sections:
        lines += [f"## {report.title(section)}", ""]
        header, rows = table_rows(report, section)
        lines += _md_table(header, rows)
        lines.append("")
        if section.improvements:
            lines += [
                f"Probability of improvement on final success (reference {section.reference}, "
                "with 95% CIs against each other method):",
                "",
            ]
            lines += _md_table(*_poi_matrix(section))
            lines.append("")
            for imp in section.improvements:
                if imp.has_ci:
                    i = imp.interval
                    lines.append(
                        f"- P({imp.x} > {imp.y}) = {i.point:.2f} [{i.low:.2f}, {i.high:.2f}] "
                        f"({imp.runs_x} vs {imp.runs_y} runs)"
                    )
            lines.append("")
        notes = [(g.method, note) for g in section.groups for note in g.notes]
        if notes:
            lines += ["Notes:", ""]
            lines += [f"- {method}: {note}" for method, note in notes]
            lines.append("")
    lines += ["## How this was made", ""]
    lines += [f"- {line}" for line in report.lines()]
    path.write_text("\n".join(lines) + "\n")


def print_report(console: Console, report: Report) -> None:
    from rich.table import Table
    from rich.text import Text

    for section in report.sections:
        # Two tables of a few columns each, so an 80-column terminal shows every number.
        final = [c for c in report.columns() if not c.startswith("success@")]
        checkpoints = [c for c in report.columns() if c.startswith("success@")]
        notes = [f"{g.method}: {note}" for g in section.groups for note in g.notes]
        for columns, title, caption in (
            (final, "final and best", []),
            (checkpoints, "success at frame checkpoints", [*notes, *report.lines(section)]),
        ):
            header, rows = table_rows(report, section, sep="\n", columns=columns)
            table = Table(
                title=f"etgl report: {report.title(section)}: {title} (IQM [95% CI])",
                caption="\n".join(caption) or None,
                caption_justify="left",
            )
            for i, name in enumerate(header):
                if i == 0:
                    table.add_column(name, max_width=24, overflow="fold")
                else:
                    table.add_column(name, justify="right")
            for row in rows:
                table.add_row(*(Text(c) for c in row))
            console.print(table)
        if section.improvements:
            head, poi_rows = _poi_matrix(section)
            poi = Table(title=f"{section.env}: probability of improvement on final success")
            for i, name in enumerate(head):
                poi.add_column(name, justify="left" if i == 0 else "right")
            for row in poi_rows:
                poi.add_row(*(Text(c) for c in row))
            console.print(poi)


# --------------------------------------------------------------------------- the command


DirsArg = Annotated[
    list[Path],
    typer.Argument(
        help="Run folders, sweep folders, or folders holding them (e.g. runs/).",
        show_default=False,
    ),
]
AtOpt = Annotated[
    str | None,
    typer.Option(
        "--at",
        help="Frame checkpoints for the success rate, e.g. 1M,3M,6M (default: 1/6, 1/2 and "
        "all of the planned frames).",
    ),
]
ReportOutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out", help="Where the files go (default: the folder given, if it is a sweep folder)."
    ),
]
RepsOpt = Annotated[
    int | None,
    count_option("--reps", "Bootstrap resamples per interval (default 2000).", minimum=10),
]
AXIS_TEXT = "env steps (frames + the tree steps real-time trees walk)"
XOpt = Annotated[
    str,
    typer.Option(
        "--x",
        help="Where success@c is read: frames (the thesis's) or env-steps (frames + the extra "
        "env steps real-time trees walk, so etgl-realtime compares fairly).",
    ),
]
ReferenceOpt = Annotated[
    str | None,
    typer.Option(
        "--reference",
        help="Method whose probability of improvement over each other one gets a CI "
        "(default: the first).",
    ),
]
BackendOpt = Annotated[
    str | None,
    typer.Option(
        "--backend",
        help="Statistics: rliable (default where installed: pip install -e '.\\[report]') or "
        "numpy (the same estimators, vectorised; much faster).",
    ),
]


HtmlOpt = Annotated[
    bool,
    typer.Option(
        "--html",
        help="Also write report.html: one self-contained page (tables, every figure, the runs' "
        "configs and the commands) to read offline or send to someone without etgl.",
    ),
]


def args_after(flag: str, args: list[str]) -> list[str]:
    """``[flag, value]`` as given in ``args``, or nothing."""
    return args[args.index(flag) : args.index(flag) + 2] if flag in args else []


def _write_page(
    runs: list[RunRecord],
    result: Report,
    target: Path,
    dirs: list[Path],
    args: list[str],
    backend: Backend | None,
    axis: str,
) -> list[Path]:
    """The figures (saved beside the page too) and report.html embedding them."""
    from etgl_cli.experiments.html_report import HTML_FILE, PageSection, write_html
    from etgl_cli.experiments.plot import write_figures

    # The figures' footnotes say how to redraw them: with etgl plot, so its flags only.
    plot_args = [*(["--x", axis] if axis != "frames" else []), *args_after("--out", args)]
    figures = write_figures(
        runs, target, backend=backend, command_dirs=dirs, command_args=plot_args, axis=axis
    )
    sections = []
    for section in result.sections:
        header, rows = table_rows(result, section)
        page = PageSection(result.title(section), header, rows, section.reference)
        if section.improvements:
            page.improvement_header, page.improvement_rows = _poi_matrix(section)
            page.improvement_lines = [
                f"P({i.x} > {i.y}) = {i.interval.point:.2f} [{i.interval.low:.2f}, "
                f"{i.interval.high:.2f}] ({i.runs_x} vs {i.runs_y} runs)"
                for i in section.improvements
                if i.has_ci
            ]
        page.notes = [f"{g.method}: {note}" for g in section.groups for note in g.notes]
        sections.append(page)
    envs = ", ".join(dict.fromkeys(s.env for s in result.sections)) or "no runs"
    shown = [r for s in result.sections for g in s.groups for r in g.runs]
    problems = [p for r in runs for p in r.problems]
    page_path = target / HTML_FILE
    write_html(
        page_path, f"etgl report: {envs}", sections, shown, figures, result.lines(), problems
    )
    return [*figures, page_path]


def _check_report_files(target: Path, html: bool) -> None:
    """Each file the report writes can be written (a folder of that name is refused first)."""
    from etgl_cli.experiments.html_report import HTML_FILE
    from etgl_cli.output_paths import check_output_file

    for name in [*REPORT_FILES, *([HTML_FILE] if html else [])]:
        check_output_file(
            target / name,
            "The report file",
            "etgl writes that file there: move the folder away, or give another --out",
        )


def report(
    dirs: DirsArg,
    at: AtOpt = None,
    out: ReportOutOpt = None,
    reps: RepsOpt = None,
    reference: ReferenceOpt = None,
    backend: BackendOpt = None,
    x: XOpt = "frames",
    html: HtmlOpt = False,
) -> None:
    """Tables of runs: IQM and 95% CIs, success at checkpoints, probability of improvement."""
    from rich.console import Console

    console = Console()
    axis = x.lower()
    if axis not in ("frames", "env-steps"):
        raise UserError(f"--x '{x}' is not an x-axis; use frames or env-steps.")
    checkpoints = parse_checkpoints(at) if at is not None else None
    chosen = parse_backend(backend)
    target = output_folder(dirs, out, "report")
    _check_report_files(target, html)
    runs = collect_runs(dirs)
    warn_damaged(runs)
    args: list[str] = []
    for flag, value in (("--at", at), ("--reps", reps), ("--reference", reference)):
        if value is not None:
            args += [flag, str(value)]
    if axis != "frames":
        args += ["--x", axis]
    if out is not None:
        args += ["--out", str(out)]
    if html:
        args.append("--html")
    result = build_report(
        runs,
        checkpoints=checkpoints,
        reps=reps,
        backend=chosen,
        reference=reference,
        command_dirs=dirs,
        command_args=args,
        axis=axis,
    )
    written = result.write(target)
    if html:
        written += _write_page(runs, result, target, dirs, args, chosen, axis)
    print_report(console, result)
    console.print(
        f"{', '.join(p.name for p in written)} written to {target}", highlight=False, markup=False
    )
