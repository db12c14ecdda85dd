"""The results page: the generated parts of docs/results.md (and README.md) from results/.

Each experiment is a folder under ``results/`` holding its runs' small files (config.toml,
metrics.csv, summary.json, run.json; never checkpoints; see results/README.md) and an
``experiment.toml`` saying what kind of experiment it is and the command that made its runs.
A page holds generated blocks,

    <!-- results: main-job table -->
    (generated: never edit by hand)
    <!-- /results -->

each naming an experiment folder and a view of it. This script rewrites every block from the
folder alone, with etgl's own report and plot code (``etgl_cli.experiments``), and draws the
figures into ``docs/img/results/``, so the page cannot drift from the data. ``--check``
writes nothing and exits 1 naming each block or figure that differs from what is committed
(``tests/test_results_page.py`` runs it, so drift fails CI).

    .venv/bin/python benchmarks/results_page.py            # what `make results` runs
    .venv/bin/python benchmarks/results_page.py --check
    .venv/bin/python benchmarks/results_page.py import /work/runs/seeds-main-job/native \
        results/main-job                                 # copy finished runs' small files

Kinds and their views (``experiment.toml``'s ``kind``):

- ``seeds`` (one config over seeds): ``table`` (a row per seed, k of n at ``threshold`` with
  its Wilson interval, and etgl report's table), ``summary`` (one sentence and the figure, for
  the README), ``success`` (etgl plot's success curves, IQM and 95% CI), ``terminal`` (etgl
  plot's where-episodes-ended figure, Figs 5.7-5.9);
- ``runs`` (any runs or sweeps, e.g. ``etgl compare``): ``table`` (etgl report's), ``success``,
  ``terminal``;
- ``coverage`` (an ``etgl coverage`` sweep): ``table`` (Table 5.6's layout with the thesis's
  value beside each cell), ``budgets``, ``curves`` (Fig 5.4), ``visits``: etgl coverage's own
  table and figures;
- ``authors`` (their stored curves, ``curves.csv``): ``table`` (mean and k of n at budgets).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import re
import shlex
import shutil
import statistics
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import tomllib

if TYPE_CHECKING:
    from etgl_cli.experiments.runs import RunRecord

ROOT = Path(__file__).resolve().parent.parent
RESULTS = Path("results")
IMAGES = Path("docs/img/results")
PAGES = (Path("docs/results.md"), Path("README.md"))
BLOCK = re.compile(
    r"(?P<open><!-- results: (?P<name>[a-z0-9-]+) (?P<view>[a-z]+) -->\n)(?P<body>.*?)"
    r"(?P<close><!-- /results -->)",
    re.S,
)
BACKEND = "numpy"  # the same estimators as rliable, vectorised; needs no extra package
# The small files of a run that results/ keeps (episodes.csv is cut to TERMINAL_POINTS rows).
RUN_FILES = ("config.toml", "metrics.csv", "summary.json", "run.json")
COVERAGE_FILES = ("visits.npy",)  # kept for the trials of an etgl coverage sweep only
EPISODE_COLUMNS = ("episode", "frames", "success", "final_x", "final_y")
TERMINAL_POINTS = 200  # per run: etgl plot draws at most 2,000 per panel, so 10 runs x 200
NO_RUNS = "No finished run is committed yet.\n"
CPU_FILE = "cpu_seconds.txt"  # benchmarks/seeds_table.py's <run>.cpu_s, kept beside the run


# --------------------------------------------------------------------------- experiments


@dataclass
class Experiment:
    """One folder of results/: its manifest and, read once, its runs."""

    name: str
    folder: Path  # relative to the repository root, as the page's commands name it
    meta: dict[str, Any]
    _runs: list[RunRecord] | None = None
    labels: list[str] = field(default_factory=list)  # etgl's own method labels of the runs
    cache: dict[str, Any] = field(default_factory=dict)  # what views of it share, read once

    @property
    def kind(self) -> str:
        return str(self.meta.get("kind", "runs"))

    @property
    def runs(self) -> list[RunRecord]:
        if self._runs is None:
            from etgl_cli.experiments.runs import collect_runs

            # An experiment whose runs are not in yet is a folder of its manifest alone.
            held = any(p.is_dir() for p in (ROOT / self.folder).iterdir())
            found = collect_runs([ROOT / self.folder]) if held else []
            self.labels = list(dict.fromkeys(r.method for r in found))
            if "label" in self.meta:  # one short name in tables and legends for every run
                for run in found:
                    run.method = str(self.meta["label"])
            self._runs = sorted(found, key=lambda r: (r.method, r.seed))
        return self._runs

    @property
    def finished(self) -> list[RunRecord]:
        return [r for r in self.runs if r.finished]


def load_experiment(name: str) -> Experiment:
    folder = RESULTS / name
    manifest = ROOT / folder / "experiment.toml"
    if not manifest.is_file():
        raise SystemExit(
            f"{folder}/experiment.toml is missing (results/README.md says what it holds)"
        )
    return Experiment(name, folder, tomllib.loads(manifest.read_text()))


@dataclass
class Page:
    """What one regeneration makes: every page's new text and every figure's bytes."""

    texts: dict[Path, str] = field(default_factory=dict)
    figures: dict[Path, bytes] = field(default_factory=dict)
    experiments: dict[str, Experiment] = field(default_factory=dict)

    def experiment(self, name: str) -> Experiment:
        if name not in self.experiments:
            self.experiments[name] = load_experiment(name)
        return self.experiments[name]

    def figure(self, path: Path, draw: Callable[[], Any]) -> None:
        """The figure at ``path`` (drawn once, however many blocks show it)."""
        if path not in self.figures:
            fig = draw()
            buffer = io.BytesIO()
            fig.savefig(buffer, format="png")
            self.figures[path] = buffer.getvalue()

    def figure_file(self, path: Path, write: Callable[[Path], None]) -> None:
        """The figure at ``path`` from a function that saves it to a file it is given."""
        if path not in self.figures:
            with tempfile.TemporaryDirectory() as scratch:
                target = Path(scratch) / path.name
                write(target)
                self.figures[path] = target.read_bytes()


# --------------------------------------------------------------------------- small helpers


def frames_text(frames: float) -> str:
    from etgl_cli.experiments.report_stats import frames_text as etgl_frames_text

    return etgl_frames_text(frames)


def approx(frames: float) -> str:
    """Frames to the nearest thousand (evaluations land at episode ends: 200,093 -> 200k)."""
    return frames_text(round(frames, -3))


def link(target: Path, page: Path) -> str:
    """``target`` (relative to the root) as a link from ``page``."""
    return Path(os.path.relpath(target, page.parent)).as_posix()


def read_json(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def machine_text(run: RunRecord) -> str:
    machine = read_json(run.run_dir / "run.json").get("machine") or {}
    cpu = machine.get("cpu", "CPU not recorded")
    capability = machine.get("torch_cpu_capability")
    return f"{cpu} ({capability})" if capability else str(cpu)


def finished_date(run: RunRecord) -> str:
    return str(read_json(run.run_dir / "run.json").get("updated", "?"))[:10]


def first_at(run: RunRecord, threshold: float) -> int | None:
    return next((e.frames for e in run.evals if (e.success or 0.0) >= threshold), None)


def joined(values: list[str]) -> str:
    unique = list(dict.fromkeys(values))
    return unique[0] if len(unique) == 1 else ", ".join(unique)


def md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "| " + " | ".join(["---"] + ["---:"] * (len(header) - 1)) + " |",
        *("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in rows),
    ]


def command_of(exp: Experiment) -> str:
    return str(exp.meta.get("command", "not recorded"))


# --------------------------------------------------------------------------- seeds


@dataclass
class SeedStats:
    """k of n seeds at the threshold, with the rate's Wilson interval and the first
    evaluation at the threshold over the seeds that got there."""

    threshold: float
    k: int
    n: int
    low: float
    high: float
    firsts: list[int]

    def text(self) -> str:
        seeds = "seed" if self.n == 1 else "seeds"
        out = (
            f"**{self.k} of {self.n} {seeds}** end at >= {self.threshold:g} eval success (95% "
            f"Wilson interval of the rate [{self.low:.2f}, {self.high:.2f}])"
        )
        if self.firsts:
            low, high = approx(min(self.firsts)), approx(max(self.firsts))
            span = low if low == high else f"{low}-{high}"
            out += f"; first evaluation at >= {self.threshold:g} at {span} frames"
            if len(self.firsts) > 2:
                out += f" (median {approx(statistics.median(self.firsts))})"
        return out


def seed_stats(exp: Experiment) -> SeedStats:
    from etgl_cli.experiments.agent_evaluation import wilson_interval

    threshold = float(exp.meta.get("threshold", 0.8))
    runs = exp.finished
    k = sum(1 for r in runs if r.successes()[-1] >= threshold)
    low, high = wilson_interval(k, len(runs)) if runs else (0.0, 1.0)
    firsts = [f for r in runs if (f := first_at(r, threshold)) is not None]
    return SeedStats(threshold, k, len(runs), low, high, firsts)


def dates_text(runs: list[RunRecord]) -> str:
    dates = sorted({finished_date(r) for r in runs})
    return dates[0] if len(dates) == 1 else f"{dates[0]} to {dates[-1]}"


def provenance(exp: Experiment, page: Path) -> str:
    runs = exp.finished
    data = f"[`{exp.folder}/`]({link(ROOT / exp.folder, ROOT / page)})"
    return (
        f"{joined([machine_text(r) for r in runs])}, numerics "
        f"{joined([str(r.config.numerics) for r in runs])}; finished {dates_text(runs)}; runs "
        f"made by `{command_of(exp)}`; data: {data}"
    )


def seed_rows(exp: Experiment, threshold: float) -> list[list[str]]:
    rows = []
    for run in exp.finished:
        summary = read_json(run.run_dir / "summary.json")
        first = first_at(run, threshold)
        cpu = run.run_dir / CPU_FILE
        rows.append(
            [
                str(run.seed),
                f"{summary['final_success']:.2f}",
                f"{summary['best_success']:.2f}",
                approx(first) if first is not None else "never",
                f"{summary['frames']:,}",
                f"{float(cpu.read_text()):,.0f} s" if cpu.is_file() else "not recorded",
                f"{summary['wall_s']:,.0f} s",
                finished_date(run),
            ]
        )
    return rows


SEED_HEADER = [
    "seed",
    "final eval success",
    "best",
    "first eval >= {t}",
    "frames",
    "CPU time",
    "wall time",
    "finished",
]


def view_seeds_table(page: Page, exp: Experiment, md: Path) -> str:
    stats = seed_stats(exp)
    if not stats.n:
        return NO_RUNS
    header = [h.format(t=f"{stats.threshold:g}") for h in SEED_HEADER]
    lines = [f"{stats.text()}.", "", provenance(exp, md) + ".", ""]
    lines += md_table(header, seed_rows(exp, stats.threshold))
    lines += ["", *report_lines(exp)]
    return "\n".join(lines) + "\n"


def view_seeds_summary(page: Page, exp: Experiment, md: Path) -> str:
    stats = seed_stats(exp)
    if not stats.n:
        return NO_RUNS
    figure = link(ROOT / success_figure(page, exp), ROOT / md)
    runs = exp.finished
    where = f"{joined([machine_text(r) for r in runs])}, {dates_text(runs)}"
    results = link(ROOT / "docs/results.md", ROOT / md)
    from etgl_cli.wording import plural

    anchor = exp.meta.get("anchor", exp.name)
    return (
        f"![{exp.meta.get('title', exp.name)}: eval success over {plural(stats.n, 'seed')}, "
        f"IQM and 95% CI, drawn by etgl plot]({figure})\n\n{stats.text()} ({where}; "
        f"[per seed, with the command]({results}#{anchor})).\n"
    )


# --------------------------------------------------------------------------- etgl report


def report_lines(exp: Experiment) -> list[str]:
    """etgl report's table over the experiment's runs, and how it was made."""
    from etgl_cli.experiments.report import table_rows
    from etgl_cli.experiments.report_stats import build_report

    report = build_report(
        exp.runs,
        backend=BACKEND,
        command_dirs=[exp.folder],
        command_args=["--backend", BACKEND],
        checkpoints=[int(c) for c in exp.meta["at"]] if "at" in exp.meta else None,
    )
    lines = []
    for section in report.sections:
        header, rows = table_rows(report, section)
        lines += [f"`etgl report`, {report.title(section)} (IQM [95% CI]):", ""]
        lines += [*md_table(header, rows), ""]
        notes = [f"{g.method}: {note}" for g in section.groups for note in g.notes]
        lines += [f"- note: {note}" for note in notes]
    statistic = next(line for line in report.lines() if line.startswith("statistic:"))
    lines += [f"- {statistic}", f"- `{report.report_command}`"]
    if "label" in exp.meta:
        etgl_labels = ", ".join(f"`{label}`" for label in exp.labels)
        lines.append(
            f"- method shown as `{exp.meta['label']}` ({exp.folder}/experiment.toml); etgl "
            f"report and plot label these runs {etgl_labels}: the preset and what the config "
            "sets apart from it"
        )
    return lines


def view_runs_table(page: Page, exp: Experiment, md: Path) -> str:
    if not exp.runs:
        return NO_RUNS
    return "\n".join([provenance(exp, md) + ".", "", *report_lines(exp)]) + "\n"


# --------------------------------------------------------------------------- figures


def success_figure(page: Page, exp: Experiment) -> Path:
    from etgl_cli.experiments.plot import curves_figure

    path = IMAGES / f"{exp.name}-success.png"
    command = shlex.join(["etgl", "plot", str(exp.folder), "--stat", "iqm", "--backend", BACKEND])

    def draw() -> Any:
        fig = curves_figure(exp.runs, "success", stat="iqm", backend=BACKEND, command=command)
        if fig is None:
            raise SystemExit(f"{exp.folder}: no run has an evaluation to draw")
        return fig

    page.figure(path, draw)
    return path


def terminal_figure(page: Page, exp: Experiment) -> Path:
    from etgl_cli.experiments.curves import sections
    from etgl_cli.experiments.plot import terminal_figure as draw_terminal

    path = IMAGES / f"{exp.name}-terminal.png"
    command = shlex.join(["etgl", "plot", str(exp.folder)])
    (env, protocol), methods = next(iter(sections(exp.runs).items()))
    page.figure(path, lambda: draw_terminal(env, protocol, methods, command=command))
    return path


def view_success(page: Page, exp: Experiment, md: Path) -> str:
    if not exp.finished:
        return NO_RUNS
    path = success_figure(page, exp)
    return f"![{exp.meta.get('title', exp.name)}: eval success]({link(ROOT / path, ROOT / md)})\n"


def view_terminal(page: Page, exp: Experiment, md: Path) -> str:
    if not exp.finished:
        return NO_RUNS
    path = terminal_figure(page, exp)
    alt = f"{exp.meta.get('title', exp.name)}: where training episodes ended"
    return f"![{alt}]({link(ROOT / path, ROOT / md)})\n"


# --------------------------------------------------------------------------- authors' curves


def read_authors(exp: Experiment) -> tuple[list[int], dict[str, list[float]]]:
    """(frames of each point, seed -> curve) of results/<name>/curves.csv."""
    with (ROOT / exp.folder / "curves.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    seeds = [c for c in rows[0] if c != "frames"]
    return [int(r["frames"]) for r in rows], {s: [float(r[s]) for r in rows] for s in seeds}


def view_authors_table(page: Page, exp: Experiment, md: Path) -> str:
    frames, curves = read_authors(exp)
    threshold = float(exp.meta.get("threshold", 1.0))
    rows = []
    for budget in [int(b) for b in exp.meta["at"]]:
        index = next(i for i, f in enumerate(frames) if f >= budget)
        at = [c[index] for c in curves.values()]
        reached = sum(1 for c in curves.values() if max(c[: index + 1]) >= threshold)
        rows.append(
            [
                frames_text(budget),
                f"{statistics.fmean(at):.2f}",
                f"{sum(1 for v in at if v >= threshold)} of {len(at)}",
                f"{reached} of {len(at)}",
            ]
        )
    firsts = [
        next((f for f, v in zip(frames, c, strict=True) if v >= threshold), None)
        for c in curves.values()
    ]
    got = [f for f in firsts if f is not None]
    header = ["frames", "mean", f"seeds at >= {threshold:g}", f"seeds at >= {threshold:g} by then"]
    lines = md_table(header, rows)
    first = f"{frames_text(min(got))}-{frames_text(max(got))}" if got else "none"
    source = f"[`{exp.folder}/curves.csv`]({link(ROOT / exp.folder, ROOT / md)})"
    lines += [
        "",
        f"{len(curves)} stored seeds; first evaluation at >= {threshold:g}: {first} "
        f"({len(got)} of {len(curves)} seeds); {exp.meta.get('source', '')}; extracted by "
        f"`{command_of(exp)}` into {source}.",
    ]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- coverage


@dataclass
class CoverageData:
    """A coverage sweep (``etgl coverage``) read back as etgl coverage reads it."""

    plan: Any  # coverage.CoveragePlan
    context: Any  # coverage_report.ReportContext
    cells: dict[tuple[str, int], Any]
    results: list[Any]
    unfinished: list[str]
    heatmap_budget: int


def coverage_plan(sweep: Any) -> Any:
    """The CoveragePlan of a sweep folder's plan: its trials' labels and recorded command."""
    from etgl_cli.experiments import coverage as cov
    from etgl_cli.experiments.coverage_request import parse_explorers

    labels = [t.labels for t in sweep.trials]
    command = list(sweep.command)
    first = sweep.trials[0].config
    return cov.CoveragePlan(
        env=str(first.env["name"]),
        budgets=sorted({int(label["budget"]) for label in labels}),
        explorers=parse_explorers(",".join(dict.fromkeys(str(x["explorer"]) for x in labels))),
        frames=first.schedule.frames,
        seeds=len({int(label["seed"]) for label in labels}),
        pure="--pure" in command,
        scale_threshold="--scale-threshold" in command,
        sets=[command[i + 1] for i, word in enumerate(command[:-1]) if word == "--set"],
    )


def coverage_data(exp: Experiment) -> CoverageData:
    from etgl_cli.experiments import coverage as cov
    from etgl_cli.experiments import coverage_figures as figures
    from etgl_cli.experiments import coverage_report as report
    from etgl_cli.experiments.sweep import load_sweep

    if "coverage" not in exp.cache:
        sweep, outcomes = load_sweep(ROOT / exp.folder)
        plan = coverage_plan(sweep)
        first = sweep.trials[0].config
        env, spec = cov.check_env(first)
        env.close()
        threshold, text = report.threshold_text(plan, first)
        configs = {t.id: t.config for t in sweep.trials}
        results, unfinished = report.collect(plan, spec, configs, outcomes)
        trial_wall = sum(float((o.summary or {}).get("wall_s", 0.0)) for o in outcomes)
        context = report.ReportContext(plan, spec, threshold, text, None, trial_wall)
        budget = figures.heatmap_budget(plan, cov._preset_budget(plan, sweep.trials))
        exp.cache["coverage"] = CoverageData(
            plan, context, report.summarise(results), results, unfinished, budget
        )
    return exp.cache["coverage"]


def view_coverage_table(page: Page, exp: Experiment, md: Path) -> str:
    from etgl_cli.experiments.coverage_report import table_rows as coverage_rows

    data = coverage_data(exp)
    if not data.results:
        return NO_RUNS
    header, rows = coverage_rows(data.plan, data.cells)
    lines = [provenance(exp, md) + ".", "", *md_table(header, rows), ""]
    lines += [f"- {line}" for line in data.context.lines()]
    if data.unfinished:
        lines.append(f"- trials not finished (not in the table): {', '.join(data.unfinished)}")
    return "\n".join(lines) + "\n"


def view_coverage_figure(page: Page, exp: Experiment, md: Path, which: str) -> str:
    from etgl_cli.build import make_env
    from etgl_cli.experiments import coverage_figures as figures

    data = coverage_data(exp)
    if not data.results:
        return NO_RUNS
    path = IMAGES / f"{exp.name}-{which}.png"
    if which == "budgets":
        page.figure_file(path, lambda to: figures.plot_budgets(to, data.context, data.cells))
    elif which == "curves":
        page.figure_file(path, lambda to: figures.plot_curves(to, data.context, data.results))
    else:
        env = make_env(exp.runs[0].config)
        try:
            page.figure_file(
                path,
                lambda to: figures.plot_visits(
                    to, data.context, env, data.results, data.heatmap_budget
                ),
            )
        finally:
            env.close()
    alt = f"{exp.meta.get('title', exp.name)}: coverage ({which}), drawn by etgl coverage"
    return f"![{alt}]({link(ROOT / path, ROOT / md)})\n"


VIEWS: dict[tuple[str, str], Callable[[Page, Experiment, Path], str]] = {
    ("seeds", "table"): view_seeds_table,
    ("seeds", "summary"): view_seeds_summary,
    ("seeds", "success"): view_success,
    ("seeds", "terminal"): view_terminal,
    ("runs", "table"): view_runs_table,
    ("runs", "success"): view_success,
    ("runs", "terminal"): view_terminal,
    ("authors", "table"): view_authors_table,
    ("coverage", "table"): view_coverage_table,
    ("coverage", "budgets"): lambda p, e, m: view_coverage_figure(p, e, m, "budgets"),
    ("coverage", "curves"): lambda p, e, m: view_coverage_figure(p, e, m, "curves"),
    ("coverage", "visits"): lambda p, e, m: view_coverage_figure(p, e, m, "visits"),
}


# --------------------------------------------------------------------------- pages


def render_text(page: Page, md: Path, text: str) -> str:
    """``text`` with every generated block of it rewritten."""

    def block(match: re.Match[str]) -> str:
        exp = page.experiment(match["name"])
        view = VIEWS.get((exp.kind, match["view"]))
        if view is None:
            known = sorted(v for k, v in VIEWS if k == exp.kind)
            raise SystemExit(
                f"{md}: '{match['view']}' is not a view of a {exp.kind} experiment "
                f"({exp.folder}); views: {', '.join(known)}"
            )
        return match["open"] + view(page, exp, md) + match["close"]

    return BLOCK.sub(block, text)


def render() -> Page:
    """Every page and figure, regenerated from results/ (nothing written)."""
    page = Page()
    for md in PAGES:
        page.texts[md] = render_text(page, md, (ROOT / md).read_text())
    return page


def differences(page: Page) -> list[str]:
    out = [
        f"{md} (a generated block)"
        for md, text in page.texts.items()
        if (ROOT / md).read_text() != text
    ]
    for path, data in page.figures.items():
        if not (ROOT / path).is_file() or (ROOT / path).read_bytes() != data:
            out.append(str(path))
    stale = sorted(p.relative_to(ROOT) for p in (ROOT / IMAGES).glob("*.png"))
    out += [f"{p} (no block shows it)" for p in stale if p not in page.figures]
    return out


def write(page: Page) -> list[Path]:
    (ROOT / IMAGES).mkdir(parents=True, exist_ok=True)
    written = []
    for md, text in page.texts.items():
        if (ROOT / md).read_text() != text:
            (ROOT / md).write_text(text)
            written.append(md)
    for path, data in page.figures.items():
        if not (ROOT / path).is_file() or (ROOT / path).read_bytes() != data:
            (ROOT / path).write_bytes(data)
            written.append(path)
    for stale in (ROOT / IMAGES).glob("*.png"):
        if stale.relative_to(ROOT) not in page.figures:
            stale.unlink()
            written.append(stale.relative_to(ROOT))
    return written


# --------------------------------------------------------------------------- import


def cut_episodes(source: Path, target: Path, points: int) -> None:
    """``points`` rows of ``episodes.csv`` spread evenly over the run (the rows etgl plot's
    terminal figure draws), only the columns it reads."""
    with source.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    if len(rows) > points:
        step = (len(rows) - 1) / (points - 1)
        rows = [rows[round(i * step)] for i in range(points)]
    with target.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=EPISODE_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def import_run(source: Path, target: Path, points: int, coverage: bool = False) -> bool:
    """A finished run's small files into ``target``; False (nothing copied) if unfinished."""
    status = (
        json.loads((source / "run.json").read_text()).get("status")
        if (source / "run.json").is_file()
        else None
    )
    if status != "finished" or not (source / "summary.json").is_file():
        return False
    target.mkdir(parents=True, exist_ok=True)
    for name in RUN_FILES + (COVERAGE_FILES if coverage else ()):
        if (source / name).is_file():
            shutil.copyfile(source / name, target / name)
    if (source / "episodes.csv").is_file():
        cut_episodes(source / "episodes.csv", target / "episodes.csv", points)
    cpu = source.parent / f"{source.name}.cpu_s"  # benchmarks/seeds_table.py's CPU time
    if cpu.is_file():
        shutil.copyfile(cpu, target / CPU_FILE)
    return True


def import_runs(source: Path, target: Path, points: int) -> tuple[int, list[Path]]:
    """Every finished run under ``source`` (a run, a sweep, or a folder of either) into
    ``target``; (runs copied, runs left out as unfinished)."""
    from etgl_cli.experiments.runs import check_inputs
    from etgl_cli.experiments.sweep import PLAN_FILE

    copied, skipped = 0, []
    for folder, kind in check_inputs([source]):
        into = target if folder == source else target / folder.name
        coverage = kind == "sweep" and read_json(folder / PLAN_FILE).get("kind") == "coverage"
        if kind == "sweep":
            into.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(folder / PLAN_FILE, into / PLAN_FILE)
            trials = [p for p in sorted((folder / "trials").iterdir()) if p.is_dir()]
            pairs = [(t, into / "trials" / t.name) for t in trials]
        else:
            pairs = [(folder, into)]
        for run, dest in pairs:
            if import_run(run, dest, points, coverage):
                copied += 1
            else:
                skipped.append(run)
    return copied, skipped


# --------------------------------------------------------------------------- the command


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check", action="store_true", help="Write nothing; exit 1 if the page differs."
    )
    sub = parser.add_subparsers(dest="command")
    copy = sub.add_parser("import", help="Copy finished runs' small files into results/NAME.")
    copy.add_argument("source", type=Path, help="A run, a sweep, or a folder holding them.")
    copy.add_argument("target", type=Path, help="results/NAME")
    copy.add_argument(
        "--points", type=int, default=TERMINAL_POINTS, help="episodes.csv rows kept per run"
    )
    args = parser.parse_args(argv)
    if args.command == "import":
        copied, skipped = import_runs(args.source, args.target, args.points)
        print(f"{copied} finished run(s) copied into {args.target}")
        for run in skipped:
            print(f"left out (not finished): {run}")
        if not (args.target / "experiment.toml").is_file():
            print(f"next: write {args.target}/experiment.toml (results/README.md)")
        return 0
    from etgl_cli.errors import UserError

    try:
        page = render()
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.check:
        found = differences(page)
        for item in found:
            print(f"differs from results/: {item}")
        if found:
            print("regenerate with `make results` and commit the page, its figures and results/")
        return 1 if found else 0
    for path in write(page):
        print(f"written: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
