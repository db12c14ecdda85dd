"""Words in what etgl prints: around numbers, and the program's name in a command to run."""

from __future__ import annotations

import os
import shlex
import shutil
import sys
from pathlib import Path
from typing import Any


def plural(count: int, noun: str, nouns: str | None = None) -> str:
    """The count and its noun, singular for exactly one: ``plural(1, "episode")`` is
    ``1 episode``, ``plural(1000, "trial")`` ``1,000 trials`` (``nouns``: an irregular
    plural)."""
    return f"{count:,} {noun if count == 1 else nouns or noun + 's'}"


def duration_text(seconds: float) -> str:
    """``1h05m``, ``3m07s``, ``42s``: a time span, whole seconds."""
    total = max(0, round(seconds))
    hours, rest = divmod(total, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}h{minutes:02d}m"
    return f"{minutes}m{secs:02d}s" if minutes else f"{secs}s"


def etgl_program() -> str:
    """How the user runs this etgl in a command etgl prints for them: ``etgl`` where the etgl
    on PATH is this interpreter's own script, else that script's path (``.venv/bin/etgl``
    under the working folder, absolute elsewhere): ``make train`` runs ``.venv/bin/etgl``
    without the venv on PATH, where a bare ``etgl`` is not found."""
    script = Path(sys.executable).with_name("etgl")
    found = shutil.which("etgl")
    if not script.is_file() or (found and Path(found).resolve() == script.resolve()):
        return "etgl"
    try:
        shown = str(script.relative_to(Path.cwd()))
    except ValueError:
        shown = str(script)
    return shlex.quote(shown if os.sep in shown else f".{os.sep}{shown}")


class WholeLine(str):
    """A line to print whole, after its table: a command to copy and run ("command: etgl
    compare ..."), a method's full label. A table's caption wraps at the table's width (80
    columns into a log), which would cut a command in two; ``table_notes`` keeps it out of
    the caption and ``print_whole`` prints it."""


def table_notes(lines: list[str]) -> tuple[Any, list[str]]:
    """A table's caption from ``lines`` (None for none), as plain text: a method's label
    ``etgl-model[algo.lr=...]`` is not rich markup; and its ``WholeLine`` lines apart."""
    from rich.text import Text

    notes = [line for line in lines if not isinstance(line, WholeLine)]
    caption = Text("\n".join(notes)) if notes else None
    return caption, [line for line in lines if isinstance(line, WholeLine)]


def print_whole(console: Any, lines: list[str]) -> None:
    """Each line on one line, however wide (a log or a pipe keeps it for copying)."""
    for line in lines:
        console.print(line, soft_wrap=True, markup=False, highlight=False)
