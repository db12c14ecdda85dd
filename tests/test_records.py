"""The live progress line: the core's columns, then the ones the explorer declares; plain
lines where the output is not a terminal."""

from __future__ import annotations

import io
from pathlib import Path
from types import SimpleNamespace

from rich.console import Console

from etgl_cli import config as cfg
from etgl_cli.records import PopulationProgress, ProgressSink


def shown(sink: ProgressSink, console: Console) -> str:
    sink.close()
    return " ".join(console.export_text().split())


def recording(terminal: bool = True) -> Console:
    return Console(file=io.StringIO(), width=200, record=True, force_terminal=terminal)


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


def test_output_that_is_not_a_terminal_gets_plain_lines_at_evals_and_every_while(
    monkeypatch,
) -> None:
    from etgl_cli import records

    console = recording(terminal=False)
    sink = ProgressSink(1_000, console=console)
    sink.show_explorer(SimpleNamespace(progress_columns={"epsilon": "eps"}))
    sink.on_episode({"episode": 1, "frames": 100, "epsilon": 0.5})
    assert console.export_text(clear=False) == ""  # not yet: a line every PLAIN_EVERY_S
    sink.on_eval({"eval_success": 0.25})
    monkeypatch.setattr(records, "PLAIN_EVERY_S", 0.0)
    sink.on_episode({"episode": 2, "frames": 200, "epsilon": 0.4})
    lines = shown(sink, console).split("train ")[1:]
    assert (
        lines[0] == "100/1,000 frames (10.0%), 0 frames/s, 1 episode, eps 0.500, eval success 0.25 "
    )
    assert lines[1].startswith("200/1,000 frames (20.0%), ")
    assert "frames/s, 2 episodes, eps 0.400, eval success 0.25, ETA 0s" in lines[1]
    assert "━" not in console.export_text(), "no live bar in a log"


def test_a_population_gets_plain_lines_at_eval_rounds_and_every_while(monkeypatch) -> None:
    from etgl_cli import records

    console = recording(terminal=False)
    progress = PopulationProgress(3, console=console)
    progress.show_members(frames=300, total=3_000, running=3, successes=[], eval_rounds=0)
    assert console.export_text(clear=False) == ""  # not yet: no round, PLAIN_EVERY_S ahead
    progress.show_members(600, 3_000, 3, [0.5, 0.0], eval_rounds=0)
    assert console.export_text(clear=False) == ""  # a round is every member's evaluation
    progress.show_members(900, 2_800, 2, [0.5, 0.0, 0.25], eval_rounds=1)
    monkeypatch.setattr(records, "PLAIN_EVERY_S", 0.0)
    progress.show_members(1_200, 2_800, 2, [0.5, 0.0, 0.25], eval_rounds=1)
    lines = shown(progress, console).split("population ")[1:]
    assert lines[0].startswith("900/2,800 frames (32.1%), 3 members (2 running), ")
    assert lines[0].endswith("frames/s, eval success mean 0.25 (min 0.00, max 0.50), ETA 0s ")
    assert lines[1].startswith("1,200/2,800 frames (42.9%), 3 members (2 running), ")
    assert "━" not in console.export_text(), "no live bar in a log"


def one_row(progress: ProgressSink | PopulationProgress, width: int) -> list[str]:
    """The live line as a terminal ``width`` columns wide shows it, row by row."""
    terminal = Console(file=io.StringIO(), width=width, record=True, force_terminal=True)
    terminal.print(progress.progress.get_renderable())
    return terminal.export_text().splitlines()


def test_the_live_line_keeps_its_frames_and_success_whole_on_an_80_column_terminal() -> None:
    """rich squeezes every column of a line too wide for the terminal (the frame count cut to
    '3000000/60000…', or gone): the line drops its least important columns instead."""
    sink = ProgressSink(6_000_000, console=recording())
    sink.show_explorer(SimpleNamespace(progress_columns={"epsilon": "eps"}))
    sink.on_episode({"episode": 1, "frames": 0, "epsilon": 1.0})
    sink.on_episode({"episode": 123_456, "frames": 3_000_000, "epsilon": 0.5})
    sink.on_eval({"eval_success": 0.4})
    sink.progress.update(sink.task, fps=1_234.0)  # a real rate (the test's clock gives any)
    population = PopulationProgress(10, console=recording())
    population.show_members(0, 60_000_000, 10, [], eval_rounds=0)
    population.show_members(33_000_000, 60_000_000, 10, [0.35, 0.0, 0.8], eval_rounds=1)
    for line, frames, success in (
        (sink, "3,000,000/6,000,000", "eval 0.40"),
        (population, "33,000,000/60,000,000", "eval mean 0.38 (min 0.00, max 0.80)"),
    ):
        rows = one_row(line, 80)
        assert len(rows) == 1 and len(rows[0]) <= 80, rows
        assert frames in rows[0] and success in rows[0] and "ETA" in rows[0], rows
        assert "…" not in rows[0], rows
        wide = one_row(line, 200)[0]
        assert "━" in wide and "fr " in wide, wide  # where there is room: every column
        line.close()
    assert "ep 123456 eps 0.500 eval 0.40" in one_row(sink, 80)[0]  # room for these too


def test_the_last_plain_line_says_where_the_run_ended() -> None:
    """Into a log, lines come after evaluations (and every 30 s): the run's last frames after
    its last evaluation get one more line when it ends, so a log never ends at 99%."""
    console = recording(terminal=False)
    sink = ProgressSink(1_000, console=console)
    sink.on_episode({"episode": 1, "frames": 0})
    sink.on_episode({"episode": 2, "frames": 500})
    sink.on_eval({"eval_success": 0.5})
    sink.on_episode({"episode": 3, "frames": 1_020})  # past the total: no evaluation due
    said = [
        line for line in console.export_text(clear=False).splitlines() if line.startswith("train ")
    ]
    assert [line.split(", ")[0] for line in said] == ["train 500/1,000 frames (50.0%)"]
    sink.close()
    said = [
        line for line in console.export_text(clear=False).splitlines() if line.startswith("train ")
    ]
    assert said[-1].startswith("train 1,020/1,000 frames (102.0%)"), said
    sink.close()  # nothing new: no line again
    assert (
        len([x for x in console.export_text(clear=False).splitlines() if x.startswith("train ")])
        == 2
    )
