"""The live progress line: the core's columns, then the ones the explorer declares."""

from __future__ import annotations

import io
from pathlib import Path
from types import SimpleNamespace

from rich.console import Console

from etgl_cli import config as cfg
from etgl_cli.records import ProgressSink


def shown(sink: ProgressSink, console: Console) -> str:
    sink.close()
    return " ".join(console.export_text().split())


def recording() -> Console:
    return Console(file=io.StringIO(), width=200, record=True, force_terminal=False)


def test_the_progress_line_shows_the_columns_the_explorer_declares() -> None:
    console = recording()
    sink = ProgressSink(1_000, console=console)
    sink.show_explorer(SimpleNamespace(progress_columns={"held": "held", "epsilon": "eps"}))
    sink.on_episode({"episode": 3, "frames": 500, "held": 2.0, "epsilon": 0.25})
    assert "ep 3 held 2.000 eps 0.250 eval - ETA" in shown(sink, console)


def test_an_explorer_that_declares_none_adds_no_column() -> None:
    console = recording()
    sink = ProgressSink(1_000, console=console)
    sink.show_explorer(SimpleNamespace())  # e.g. Gaussian noise: nothing to show
    sink.on_episode({"episode": 1, "frames": 100, "epsilon": 0.5})
    text = shown(sink, console)
    assert "ep 1 eval - ETA" in text and "eps" not in text


def test_a_trial_hands_its_explorer_to_the_progress_line(tmp_path: Path) -> None:
    from etgl_cli.trial import Trial

    config = cfg.resolve(
        set_data={
            "schedule": {
                "warmup": 100,
                "eval_every": 300,
                "eval_episodes": 1,
                "updates_per_episode": 1,
                "batch_size": 16,
            }
        },
        flag_data={"preset": "etgl-model", "env": "wallmaze", "schedule": {"frames": 300}},
    )
    console = recording()
    sink = ProgressSink(300, console=console)
    Trial.start(config, tmp_path / "run", [sink]).run()
    assert sink.columns == {"epsilon": "eps"}  # epsilon_t-greedy's declaration
    assert "ep 3 eps 1.000 eval 0.00 ETA" in shown(sink, console)  # decay 0.9999988
