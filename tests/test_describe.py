"""The CLI teaches itself: --version, examples at the end of every --help, etgl strategies."""

from __future__ import annotations

import re
import shlex
from importlib.metadata import version
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from etgl_cli.cli import app

ROOT = Path(__file__).resolve().parent.parent
WIDE = {"COLUMNS": "200"}  # so no line of the output wraps


def invoke(*args: str):
    return CliRunner().invoke(app, list(args), env=WIDE)


def command_paths() -> list[tuple[str, ...]]:
    """Every command of ``etgl`` (the root, each command, each subcommand of a group)."""
    paths: list[tuple[str, ...]] = []

    def walk(command: Any, path: tuple[str, ...]) -> None:
        paths.append(path)
        if hasattr(command, "commands"):  # a group (typer vendors its own click)
            for name, sub in command.commands.items():
                walk(sub, (*path, name))

    walk(typer.main.get_command(app), ())
    return paths


def click_command(path: tuple[str, ...]) -> Any:
    command = typer.main.get_command(app)
    for name in path:
        command = command.commands[name]
    return command


def help_examples(path: tuple[str, ...]) -> list[str]:
    """The command lines after the last 'Examples' heading of ``etgl PATH --help``."""
    result = invoke(*path, "--help")
    assert result.exit_code == 0, result.output
    lines = [line.strip() for line in result.output.splitlines()]
    assert "Examples" in lines, f"`etgl {' '.join(path)} --help` has no Examples section"
    tail = lines[len(lines) - lines[::-1].index("Examples") :]
    return [line for line in tail if line]


def test_version():
    result = invoke("--version")
    assert result.exit_code == 0
    assert result.output.strip() == f"etgl {version('etgl')}"


@pytest.mark.parametrize("path", command_paths(), ids=lambda p: " ".join(p) or "etgl")
def test_every_help_ends_with_real_examples(path):
    examples = help_examples(path)
    assert 1 <= len(examples) <= 3, examples
    for line in examples:
        words = shlex.split(line)
        assert words[0] == "etgl", line
        # The example runs this command (or, for a group, one of its subcommands)...
        target = tuple(w for w in words[1:] if not w.startswith("-"))[: len(path) + 1]
        assert target[: len(path)] == path, line
        command_path = target if target in command_paths() else path
        # ... with options that command has.
        known = {opt for p in click_command(command_path).params for opt in p.opts}
        for word in words[1:]:
            if word.startswith("--"):
                assert word.split("=")[0] in known, f"{word} is not an option of: {line}"


def test_train_and_strategies_examples_run(monkeypatch, tmp_path):
    monkeypatch.chdir(ROOT)  # examples name paths from the repository root
    examples = help_examples(("train",)) + help_examples(("strategies",)) + help_examples(())
    ran = 0
    for line in examples:
        words = shlex.split(line)[1:]
        if words[0] == "train":
            result = invoke(*words, "--print-config")  # resolves the whole config
        elif words[0] in ("strategies", "envs") and "--png" not in words:
            result = invoke(*words)
        else:
            continue
        assert result.exit_code == 0, f"{line}\n{result.output}"
        ran += 1
    assert ran >= 4


def test_strategies_overview_shows_option_descriptions():
    result = invoke("strategies")
    assert result.exit_code == 0, result.output
    assert "budget = 20: Tree budget N" in result.output  # name = default: what it means
    for kind_title in ("explorers (--explore NAME)", "buffers (--buffer NAME)", "presets"):
        assert kind_title in result.output
    assert "etgl strategies NAME" in result.output


def test_strategies_kind_shows_every_strategy_of_that_kind_in_full():
    result = invoke("strategies", "buffer")  # the singular and the section name work too
    assert result.exit_code == 0, result.output
    for name in ("fifo", "reservoir", "gdrb", "rs-drb", "cer", "per"):
        assert re.search(rf"^{re.escape(name)}  \(buffer; buffers\)", result.output, re.M), name
    assert invoke("strategies", "buffers").output == result.output
    assert "explorers" not in invoke("strategies", "returns").output


def test_strategies_name_shows_type_default_range_description_and_per_env_values():
    out = invoke("strategies", "et-greedy").output
    lines = [line.rstrip() for line in out.splitlines()]
    budget = lines.index(next(line for line in lines if line.startswith("budget ")))
    assert lines[budget].split(None, 1)[1] == "int, default 20, >= 1 and <= 100000"
    assert lines[budget + 1].strip() == "Tree budget N: nodes added per search (1 to 100,000)."
    # Thesis Table 5.2: N = 20 on Wall-maze and its variants, 40 on U-maze and Point-push.
    assert lines[budget + 2].strip() == (
        "preset etgl-model: pointpush, umaze: 40; wallmaze, wallmaze-s1, wallmaze-s2: 20"
    )
    assert 'stop             choice, default "unvisited", one of "unvisited", "goal", "both"' in out
    # The preset's own options appear (etgl-model grows trees on the perfect model).
    assert 'preset etgl-model: every env: "env"' in out


def test_strategies_preset_option_picks_whose_values_are_shown():
    out = invoke("strategies", "count-bonus", "--preset", "ddpg-count").output
    # Table 5.3: beta 25 Wall-maze, 5 MuJoCo; increment 0.001 / 0.01 / 0.1.
    beta = "preset ddpg-count: pointpush, umaze: 5.0; wallmaze, wallmaze-s1, wallmaze-s2: 25.0"
    assert beta in out
    assert (
        "preset ddpg-count: pointpush: 0.1; umaze: 0.01; wallmaze, wallmaze-s1, wallmaze-s2: 0.001"
        in out
    )


def test_a_name_of_two_kinds_shows_both_and_a_preset_shows_its_settings():
    out = invoke("strategies", "ddpg").output
    assert "ddpg  (algorithm; algorithms)" in out and "ddpg  (preset; presets)" in out
    assert re.search(r"explorer\.sigma\s+│ pointpush, umaze: \[0\.3, 0\.05\]", out)
    assert re.search(r"schedule\.updates_per_episode\s+│ every env: 20", out)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["strategies", "et-gredy"], "Did you mean 'et-greedy'?"),
        (["strategies", "explorres"], "Did you mean 'explorers'?"),
        (["strategies", "et-greedy", "--preset", "etgl-modle"], "Unknown preset 'etgl-modle'"),
    ],
)
def test_unknown_names_exit_2_with_a_near_match(args, needle):
    result = invoke(*args)
    assert result.exit_code == 2
    assert needle in result.output
    assert "Traceback" not in result.output


def test_strategies_show_the_thesis_text_values_where_they_differ() -> None:
    result = invoke("strategies", "gdrb")
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert 'preset etgl-model: every env: "fifo"' in text
    assert 'preset etgl-model with preset_values=thesis-text: every env: "reservoir"' in text
    # e_capacity is the same in both sets: no second line for it.
    assert text.count("preset_values=thesis-text") == 2
    preset = " ".join(invoke("strategies", "etgl-model").output.split())
    assert "thesis-text: every env: 200000" in preset
