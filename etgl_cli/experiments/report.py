"""``etgl report DIR...``: per method, final and best success and coverage, the interquartile
mean with 95% stratified bootstrap CIs, the probability of improvement between methods, and
the success rate at fixed frame checkpoints; printed as a rich table, saved as CSV and Markdown.

Inputs: run folders (``etgl train``), sweep folders (``sweep.json``: ``etgl compare``,
``ablate``, ``coverage``) or folders that hold either one level down (``runs/``). Each run is
read from its own files alone: ``config.toml`` (or the sweep plan's config), ``run.json``
(status), ``metrics.csv`` (``eval_success`` and ``coverage`` at every evaluation).

The groups, their statistics and what they leave out (never silently averaged) are
``report_stats.py``'s; this module writes and prints them, and is the command.

Outputs, in ``--out`` (default: the folder given, when one sweep folder or folder of runs is):
``report.csv`` (a row per group), ``improvement.csv`` (a row per pair), ``report.md``; with
``--html`` also the figures and ``report.html``, one self-contained page (html_report.py).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from etgl_cli.errors import UserError
from etgl_cli.experiments.report_stats import build_report, frames_text, metric_names
from etgl_cli.experiments.runs import (
    RunRecord,
    collect_runs,
    output_folder,
    parse_backend,
    warn_damaged,
)
from etgl_cli.options import COUNT_FORMS, count_option, read_count
from etgl_cli.wording import WholeLine, print_whole, table_notes

if TYPE_CHECKING:
    from rich.console import Console

    from etgl_cli.experiments.report_stats import Cell, Report, Section
    from etgl_cli.experiments.stats import Backend

REPORT_FILES = ("report.csv", "improvement.csv", "report.md")
# --------------------------------------------------------------------------- checkpoints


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


# --------------------------------------------------------------------------- output


def write_report(report: Report, out: Path) -> list[Path]:
    """report.csv, improvement.csv, report.md into ``out`` (created)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / name for name in REPORT_FILES]
    write_csv(paths[0], report)
    write_improvements(paths[1], report)
    write_markdown(paths[2], report)
    return paths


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

    from etgl_cli.experiments.curves import short_labels

    for section in report.sections:
        # Two tables of a few columns each, so an 80-column terminal shows every number.
        final = [c for c in report.columns() if not c.startswith("success@")]
        checkpoints = [c for c in report.columns() if c.startswith("success@")]
        notes = [f"{g.method}: {note}" for g in section.groups for note in g.notes]
        # Short labels (as the figures' legends) and the long ones given in full below the
        # first table: a label of its settings folded into 24 columns was 15 lines tall.
        labels, legend = short_labels([g.method for g in section.groups])
        legend = [WholeLine(line) for line in legend]
        for columns, title, caption in (
            (final, "final and best", legend),
            (checkpoints, "success at frame checkpoints", [*notes, *report.lines(section)]),
        ):
            header, rows = table_rows(report, section, sep="\n", columns=columns)
            notes, commands = table_notes(caption)
            table = Table(
                title=f"etgl report: {report.title(section)}: {title} (IQM [95% CI])",
                caption=notes,
                caption_justify="left",
            )
            for i, name in enumerate(header):
                if i == 0:
                    table.add_column(name, max_width=24, overflow="fold")
                else:
                    table.add_column(name, justify="right")
            for row in rows:
                table.add_row(Text(labels.get(row[0], row[0])), *(Text(c) for c in row[1:]))
            console.print(table)
            print_whole(console, commands)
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
    written = write_report(result, target)
    if html:
        written += _write_page(runs, result, target, dirs, args, chosen, axis)
    print_report(console, result)
    console.print(
        f"{', '.join(p.name for p in written)} written to {target}", highlight=False, markup=False
    )
