"""``etgl envs show NAME [--png FILE]``: an environment's facts and its drawn layout."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from etgl_cli import cli, env_facts
from etgl_cli.cli import app

runner = CliRunner()
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def wide_console(monkeypatch):
    """Tables wide enough that no fact wraps (the test terminal is 80 columns)."""
    monkeypatch.setattr(cli.console, "_width", 240)


def invoke(*args: str):
    return runner.invoke(app, ["envs", "show", *args])


def assert_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 10_000  # a drawn maze, not an empty canvas


def test_wallmaze_facts_and_png(tmp_path):
    path = tmp_path / "f.png"
    result = invoke("wallmaze", "--png", str(path))
    assert result.exit_code == 0, result.output
    assert_png(path)
    for needle in (
        "Wall-maze (Trott et al. 2019)",
        "observation: (2,) float32",
        "a[0] in [-0.95, 0.95]",
        "100",
        "coverage goals model reversible",
        "max_steps = 100",
        "20 x 20 cells of 0.5",
        "400 of 400 free",
        "layout written to",
    ):
        assert needle in result.output, needle


def test_umaze_facts():
    result = invoke("umaze")
    assert result.exit_code == 0, result.output
    for needle in (
        "observation: (6,) float32",
        "a[1] in [-0.25, 0.25]",
        "500",
        "goal_threshold = 0.6",
        "1088 of 1600 free",
    ):
        assert needle in result.output, needle


def test_pointpush_png(tmp_path):
    path = tmp_path / "push.png"
    result = invoke("pointpush", "--png", str(path))
    assert result.exit_code == 0, result.output
    assert_png(path)
    assert "blocks = 'solid'" in result.output


def test_unknown_name_exits_2():
    result = invoke("wallmze")
    assert result.exit_code == 2
    assert "Unknown environment 'wallmze'" in result.output and "Did you mean" in result.output
    assert "Traceback" not in result.output


def test_png_into_a_missing_folder_or_a_directory_exits_2(tmp_path):
    missing = tmp_path / "nope" / "f.png"
    result = invoke("wallmaze", "--png", str(missing))
    assert result.exit_code == 2 and "does not exist" in result.output
    assert not missing.parent.exists()
    result = invoke("wallmaze", "--png", str(tmp_path))
    assert result.exit_code == 2 and "is a directory" in result.output
    assert "Traceback" not in result.output


def test_gym_envs_show_facts_but_draw_no_layout(tmp_path):
    name = "gym:etgl/WallMaze-v0"  # etgl's own gymnasium id: no extra package needed
    result = invoke(name)
    assert result.exit_code == 0, result.output
    assert "Any installed Gymnasium env" in result.output and "model access" in result.output
    result = invoke(name, "--png", str(tmp_path / "g.png"))
    assert result.exit_code == 2
    assert "no layout drawing" in result.output and "wallmaze" in result.output
    assert not (tmp_path / "g.png").exists()


def test_gymnasium_robotics_env_facts():
    pytest.importorskip("gymnasium_robotics")
    result = invoke("gym:PointMaze_UMaze-v3")
    assert result.exit_code == 0, result.output
    for needle in ("observation: (4,) float64", "300", "goals model", "qpos[0, 1]"):
        assert needle in result.output, needle


def test_envs_lists_each_action_dimensions_bounds():
    """U-maze's and Point-push's action box is [-1, 1] x [-0.25, 0.25] (move, turn), not
    "2 in [-1, 1]"; a box whose dimensions share their bounds stays short."""
    result = runner.invoke(app, ["envs"])
    assert result.exit_code == 0, result.output
    rows = {line.split("│")[1].strip(): line for line in result.output.splitlines() if "│" in line}
    for name in ("umaze", "pointpush"):
        assert "[-1, 1] x [-0.25, 0.25]" in rows[name], rows[name]
    assert "2 in [-0.95, 0.95]" in rows["wallmaze"]
    low, high = np.array([-1, -1, -1, 0.0]), np.array([1, 1, 1, 1.0])
    assert env_facts.box_text(low, high) == "[-1, 1]^3 x [0, 1]"


@pytest.mark.parametrize("name", ["umaze", "wallmaze"])
def test_the_layout_figure_has_coordinates_and_a_legend_for_start_and_goal(name):
    from etgl_cli import registry

    entry = registry.get("envs", name)
    env = entry.obj(entry.config_model())
    try:
        (ax,) = env_facts.layout_figure(name, env).axes
    finally:
        env.close()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[:2] == ["start", "goal"] and "free coverage cells" in labels
    assert len(ax.get_xticks()) > 1 and len(ax.get_yticks()) > 1
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x", "y")
