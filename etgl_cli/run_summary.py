"""What ``etgl train`` prints when a run ends: its ``TrialResult`` as a summary table (or, with
``--quiet``, the run folder and one line of numbers), after drawing its success curve
(``success_curve.png``). The run's summary.json holds the same numbers."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from etgl_cli.plots import plot_success_curve
from etgl_cli.trial_state import TrialResult


def print_summary(result: TrialResult, run_dir: Path, quiet: bool, console: Console) -> None:
    """The result (summary.json holds the same numbers) and the success curve, drawn now."""
    curve = plot_success_curve(run_dir)  # never raises; None when it could not draw
    if quiet:
        typer.echo(str(run_dir))
        typer.echo(
            f"frames={result.frames} episodes={result.episodes} "
            f"final_success={result.final_success:.3f} best_success={result.best_success:.3f} "
            f"final_return={result.final_return:.3f} fps={result.fps:.0f}"
        )
        return
    table = Table(title="etgl train: summary", show_header=True)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, value in (
        ("frames", f"{result.frames:,}"),
        ("episodes", f"{result.episodes:,}"),
        ("final eval success", f"{result.final_success:.3f}"),
        ("best eval success", f"{result.best_success:.3f}"),
        ("final eval return", f"{result.final_return:.3f}"),
        ("updates", f"{result.updates:,}"),
        ("tree steps (extra env steps)", f"{result.tree_steps:,}"),
        ("frames/s", f"{result.fps:,.0f}"),
        ("wall time (s)", f"{result.wall_s:,.1f}"),
        ("run folder", str(run_dir)),
        ("success curve", str(curve) if curve else "-"),
    ):
        table.add_row(key, value)
    console.print(table)
