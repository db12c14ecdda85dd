"""A rich progress line that fits its console. rich squeezes every column of a line too wide
for the console, cutting each mid-number (``3000000/60000…``, a frame count read as 60,000)
or dropping one whole; this line instead shows the highest-ranked columns that fit, each in
full, in their order.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from rich.console import Console, ConsoleOptions, RenderableType, RenderResult
from rich.measure import Measurement
from rich.progress import Progress, ProgressColumn, Task, TimeRemainingColumn
from rich.table import Table
from rich.text import Text


class FramesColumn(ProgressColumn):
    """``3,000,000/6,000,000``: frames done of the total, with thousands separators (rich's
    ``MofNCompleteColumn`` prints ``3000000/6000000``, hard to read at a glance)."""

    def render(self, task: Task) -> Text:
        done = f"{int(task.completed):,}"
        return Text(done if task.total is None else f"{done}/{int(task.total):,}")


class EtaColumn(TimeRemainingColumn):
    """``ETA 0:42:00``: the time left with its label, one column kept or left out whole."""

    def render(self, task: Task) -> Text:
        return Text.assemble("ETA ", super().render(task))


class FittedProgress(Progress):
    """rich's ``Progress``, each task on a ``FittedLine``."""

    def __init__(self, ranked: Sequence[tuple[ProgressColumn, int]], **options: Any) -> None:
        """``ranked``: the columns in their order on the line, each with its rank (on a narrow
        console the lowest-ranked go first); ``options``: rich ``Progress``'s."""
        self.ranked = list(ranked)  # before rich's __init__: its Live asks for the renderables
        super().__init__(*(column for column, _ in ranked), **options)

    def get_renderables(self) -> Iterable[RenderableType]:
        ranks = [rank for _, rank in self.ranked]
        for task in self.tasks:
            if task.visible:
                yield FittedLine([column(task) for column, _ in self.ranked], ranks)


class FittedLine:
    """Cells on one line, as many as fit the width it is rendered at: by rank, each that still
    fits (the top-ranked always, cut by rich where even it does not); empty cells left out."""

    def __init__(self, cells: list[RenderableType], ranks: list[int]) -> None:
        self.cells, self.ranks = cells, ranks

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        widths = [Measurement.get(console, options, cell).maximum for cell in self.cells]
        room, kept = options.max_width, set[int]()
        for i in sorted(range(len(self.cells)), key=lambda i: -self.ranks[i]):
            need = widths[i] + (1 if kept else 0)  # a space between two cells
            if widths[i] and (need <= room or not kept):
                kept.add(i)
                room -= need
        line = Table.grid(padding=(0, 1))
        for _ in kept:
            line.add_column(no_wrap=True)
        line.add_row(*(self.cells[i] for i in sorted(kept)))
        yield line
