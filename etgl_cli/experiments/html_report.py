"""`etgl report --html`: one self-contained page of a report, readable offline and shareable.

Everything is inside the file: the tables of report.md, every figure as an embedded PNG, the
notes, each run's config and status with a link to its folder, and the commands that made the
runs and the report. No script, font or stylesheet is fetched from anywhere.
"""

from __future__ import annotations

import base64
import datetime as dt
import os
from dataclasses import dataclass, field
from html import escape
from pathlib import Path
from typing import TYPE_CHECKING

from etgl_cli.wording import plural

if TYPE_CHECKING:
    from etgl_cli.experiments.runs import RunRecord

HTML_FILE = "report.html"

STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 2rem auto;
       max-width: 72rem; padding: 0 1rem; color: #1d1d1f; line-height: 1.45; }
h1 { font-size: 1.7rem; margin-bottom: 0.2rem; }
h2 { font-size: 1.3rem; margin-top: 2.2rem; border-bottom: 1px solid #ddd; }
h3 { font-size: 1.05rem; margin-top: 1.4rem; }
.meta { color: #666; font-size: 0.9rem; }
table { border-collapse: collapse; margin: 0.6rem 0 1rem; font-size: 0.9rem; }
th, td { border: 1px solid #d6d6d6; padding: 0.25rem 0.55rem; text-align: right; }
th { background: #f3f3f5; }
th:first-child, td:first-child { text-align: left; }
td.status-finished { color: #1a7f37; } td.status-failed { color: #cf222e; }
td.status-interrupted, td.status-running, td.status-pending { color: #9a6700; }
figure { margin: 1rem 0 1.6rem; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: 0.85rem; }
code, pre { font-family: ui-monospace, Menlo, Consolas, monospace; font-size: 0.82rem; }
pre { background: #f6f8fa; padding: 0.6rem; overflow-x: auto; }
details { margin: 0.2rem 0; } .warning { color: #cf222e; }
"""


def _table(
    header: list[str], rows: list[list[str]], classes: list[dict[int, str]] | None = None
) -> str:
    """``classes[r][c]``: a CSS class for cell c of row r."""
    head = "".join(f"<th>{escape(h)}</th>" for h in header)
    body = []
    for r, row in enumerate(rows):
        cells = []
        for c, cell in enumerate(row):
            css = classes[r].get(c) if classes else None
            attr = f' class="{css}"' if css else ""
            cells.append(f"<td{attr}>{escape(cell)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


@dataclass
class PageSection:
    """One environment and protocol of a report, as plain tables (report.py fills them)."""

    title: str
    header: list[str]
    rows: list[list[str]]
    reference: str | None = None
    improvement_header: list[str] = field(default_factory=list)
    improvement_rows: list[list[str]] = field(default_factory=list)
    improvement_lines: list[str] = field(default_factory=list)  # P(x > y) with its CI
    notes: list[str] = field(default_factory=list)


def _section(section: PageSection) -> list[str]:
    parts = [f"<h2>{escape(section.title)}</h2>"]
    parts.append("<p>Interquartile mean over runs with its 95% CI.</p>")
    parts.append(_table(section.header, section.rows))
    if section.improvement_rows:
        parts.append(
            "<h3>Probability of improvement on final success</h3>"
            f"<p>Reference {escape(str(section.reference))}, with 95% CIs against each other "
            "method.</p>"
        )
        parts.append(_table(section.improvement_header, section.improvement_rows))
        if section.improvement_lines:
            parts.append(
                "<ul>"
                + "".join(f"<li>{escape(t)}</li>" for t in section.improvement_lines)
                + "</ul>"
            )
    if section.notes:
        parts.append("<h3>Notes</h3><ul>")
        parts += [f"<li>{escape(note)}</li>" for note in section.notes]
        parts.append("</ul>")
    return parts


def _figures(figures: list[Path]) -> list[str]:
    parts = []
    for path in figures:
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        parts.append(
            f'<figure><img alt="{escape(path.stem)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{escape(path.name)} (also saved beside this page)</figcaption></figure>"
        )
    return parts


def _final(run: RunRecord) -> str:
    successes = run.successes()
    return f"{successes[-1]:.2f}" if successes else "-"


def _machine(run: RunRecord) -> str:
    """Where the run ran, as its run.json recorded it (a seed's curve depends on the CPU)."""
    from etgl_cli.runfolder.status import read_status

    where = (read_status(run.run_dir) or {}).get("machine") or {}
    if not isinstance(where, dict) or not where.get("cpu"):
        return "not recorded"
    kernels = f"{where.get('torch_cpu_capability', '?')}, {where.get('numerics', '?')}"
    return f"{where['cpu']} ({kernels})"


def _runs(runs: list[RunRecord], page_dir: Path) -> list[str]:
    rows, configs = [], []
    for run in runs:
        rows.append(
            [
                run.method,
                str(run.seed),
                run.status,
                f"{run.frames_done:,}",
                _final(run),
                f"{max(run.successes()):.2f}" if run.successes() else "-",
                _machine(run),
                str(run.run_dir),
            ]
        )
    header = ["method", "seed", "status", "frames", "final", "best", "CPU (kernels)", "folder"]
    html = [_table(header, rows, [{2: f"status-{run.status}"} for run in runs])]
    for run, row in zip(runs, rows, strict=True):
        link = Path(os.path.relpath(run.run_dir.resolve(), page_dir.resolve())).as_posix()
        configs.append(
            f"<details><summary>{escape(run.method)}, seed {run.seed}: "
            f'<a href="{escape(link, quote=True)}/">{escape(row[-1])}</a> ({escape(run.status)})'
            f"</summary><pre>{escape(run.config.to_toml())}</pre></details>"
        )
    return [*html, "<h3>Configs</h3>", *configs]


def write_html(
    path: Path,
    title: str,
    sections: list[PageSection],
    runs: list[RunRecord],
    figures: list[Path],
    how: list[str],
    problems: list[str] | None = None,
) -> Path:
    """The page, into ``path``: tables, figures, notes, runs and configs, how it was made."""
    from etgl_cli import __version__

    made = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{escape(title)}</title><style>{STYLE}</style></head><body>",
        f"<h1>{escape(title)}</h1>",
        f'<p class="meta">{plural(len(runs), "run")}; page made {made} by etgl '
        f"{escape(__version__)}. "
        "Final and best: success rates of the deterministic policy's evaluations.</p>",
    ]
    if problems:
        parts.append('<h2 class="warning">Damaged files</h2><ul>')
        parts += [f'<li class="warning">{escape(p)}</li>' for p in problems]
        parts.append("</ul>")
    for section in sections:
        parts += _section(section)
    if figures:
        parts.append("<h2>Figures</h2>")
        parts += _figures(figures)
    parts.append("<h2>Runs</h2>")
    parts += _runs(runs, path.parent)
    parts.append("<h2>How this was made</h2><ul>")
    parts += [f"<li><code>{escape(line)}</code></li>" for line in how]
    parts.append("</ul></body></html>")
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return path
