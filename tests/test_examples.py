"""examples/: every config loads and trains; the two example plugin packages install and train.

The plugin packages are installed into a scratch virtual environment that sees this project's
venv (a ``.pth`` file adds its site-packages), so the project's venv is never changed, even
while other tests run beside this one; ``pip install --no-deps --no-index`` needs no network.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
import tomllib
from typer.testing import CliRunner

from etgl_cli.cli import app
from etgl_cli.config import build_config
from etgl_cli.trial_open import run_trial

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
CONFIGS = sorted((EXAMPLES / "configs").rglob("*.toml"))
EXPLORER_PACKAGE = EXAMPLES / "custom-explorer"
ENV_PACKAGE = EXAMPLES / "custom-env"
# A few hundred frames of any config: short episodes, tiny batches and buffers, few updates.
TINY = [
    "schedule.frames=200",
    "schedule.warmup=100",
    "schedule.eval_every=200",
    "schedule.eval_episodes=1",
    "schedule.batch_size=8",
    "schedule.checkpoint_every=1000000",
    "env.max_steps=40",
]
ONE_UPDATE = "schedule.updates_per_episode=1"  # (update_every configs take another)


def _name(path: Path) -> str:
    return str(path.relative_to(EXAMPLES / "configs"))


def test_there_is_a_config_per_preset_and_env_and_per_thesis_experiment():
    from etgl_cli import registry

    names = {_name(p) for p in CONFIGS}
    for preset in registry.names("presets"):
        for env in ("wallmaze", "wallmaze-s1", "wallmaze-s2", "umaze", "pointpush"):
            if preset == "etgl-realtime" and env == "pointpush":
                continue  # real-time trees need a reversible env
            assert f"presets/{env}/{preset}.toml" in names
    for env in ("wallmaze", "umaze", "pointpush"):
        assert sum(n.startswith(f"thesis/fig5.5-{env}/") for n in names) == 4
        assert f"thesis/fig5.6-{env}/etgl-model-avg8.toml" in names
    assert "quickstart-umaze.toml" in names


@pytest.mark.parametrize("path", CONFIGS, ids=_name)
def test_config_loads_with_etgl_train_and_says_what_it_is(path):
    result = CliRunner().invoke(app, ["train", "--config", str(path), "--print-config"])
    assert result.exit_code == 0, result.output
    printed = tomllib.loads(result.stdout)
    written = tomllib.loads(path.read_text())
    assert printed["preset"] == written["preset"]
    assert printed["env"]["name"] == written["env"]["name"]
    for key, value in written.get("schedule", {}).items():
        assert printed["schedule"][key] == value
    # The header names the command that runs the file.
    assert f"etgl train --config examples/configs/{_name(path)}" in path.read_text()


@pytest.mark.slow
def test_every_config_trains_a_few_hundred_frames(tmp_path):
    for i, path in enumerate(CONFIGS):
        config = build_config(config_file=path)
        # SAC's configs update once per update_every frames, so updates_per_episode would be
        # refused there (it would do nothing): shrink the setting the config uses.
        if config.schedule.update_every is not None:
            updates = "schedule.update_every=40"
        else:
            updates = ONE_UPDATE
        smaller = [updates, *(f"buffer.{k}=2000" for k in config.buffer if k.endswith("capacity"))]
        if "budget" in config.explorer:
            smaller.append("explorer.budget=5")
        config = build_config(config_file=path, sets=TINY + smaller)
        result = run_trial(config, tmp_path / str(i))
        assert result.frames >= 200, _name(path)
        assert (tmp_path / str(i) / "metrics.csv").is_file()


# --------------------------------------------------------------------------- plugins


@pytest.fixture(scope="module")
def plugin_python(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A scratch venv that sees the project's venv, with both example packages installed."""
    root = tmp_path_factory.mktemp("plugin-venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True)
    python = root / ("Scripts" if os.name == "nt" else "bin") / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    project = sysconfig.get_paths()["purelib"]
    # addsitedir (not a bare path) so the project's own .pth files (editable etgl) load too.
    (Path(purelib) / "etgl-project.pth").write_text(f"import site; site.addsitedir({project!r})\n")
    install = subprocess.run(
        [
            *(sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet"),
            *("--no-deps", "--no-build-isolation", "--no-index", "--disable-pip-version-check"),
            *("-e", str(EXPLORER_PACKAGE), "-e", str(ENV_PACKAGE)),
        ],
        capture_output=True,
        text=True,
    )
    assert install.returncode == 0, install.stdout + install.stderr
    return python


def _run(python: Path, *args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(python), *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.slow
def test_example_packages_pass_their_own_tests(plugin_python, tmp_path):
    tests = [str(EXPLORER_PACKAGE / "tests"), str(ENV_PACKAGE / "tests")]
    result = _run(plugin_python, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert " passed" in result.stdout and "skipped" not in result.stdout


@pytest.mark.slow
def test_plugins_show_up_and_train_together_from_the_cli(plugin_python, tmp_path):
    shown = _run(plugin_python, "-m", "etgl_cli", "strategies", "ou-noise")
    assert shown.returncode == 0, shown.stderr
    assert "Ornstein-Uhlenbeck" in shown.stdout and "theta" in shown.stdout
    envs = _run(plugin_python, "-m", "etgl_cli", "envs")
    assert envs.returncode == 0 and "two-rooms" in envs.stdout
    out = tmp_path / "run"
    sets = [a for item in [*TINY, ONE_UPDATE] for a in ("--set", item)]
    trained = _run(
        plugin_python,
        "-m",
        "etgl_cli",
        "train",
        "--preset",
        "ddpg",
        "--env",
        "two-rooms",
        "--explore",
        "ou-noise",
        *sets,
        "--quiet",
        "--out",
        str(out),
    )
    assert trained.returncode == 0, trained.stdout + trained.stderr
    config = tomllib.loads((out / "config.toml").read_text())
    assert config["env"]["name"] == "two-rooms" and config["explorer"]["name"] == "ou-noise"
    with (out / "episodes.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert rows and "ou_noise_norm" in rows[0]
    # The project's own environment never saw the packages.
    from etgl_cli import registry

    assert "ou-noise" not in registry.names("explorers")


# --------------------------------------------------------------------------- the success curve


def test_the_main_job_config_trains_and_draws_its_success_curve(tmp_path):
    out = tmp_path / "run"
    args = ["train", "--config", str(EXAMPLES / "configs" / "quickstart-umaze.toml")]
    args += [a for item in [*TINY, ONE_UPDATE] for a in ("--set", item)] + ["--out", str(out)]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    png = out / "success_curve.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "success curve" in result.output and str(png) in result.output  # the summary says where


def test_training_success_is_averaged_in_windows_of_frames(monkeypatch):
    from etgl_cli import plots

    monkeypatch.setattr(plots, "TRAIN_WINDOWS", 2)
    # Windows [0, 20) and [20, 40): successes 1, 0 then 1, 1.
    centres, means = plots._windowed([0, 10, 20, 30], [1, 0, 1, 1], 40)
    assert centres == [10.0, 30.0] and means == [0.5, 1.0]


def test_the_curve_never_fails_a_run(tmp_path, capsys):
    from etgl_cli.plots import plot_success_curve

    assert plot_success_curve(tmp_path) is None  # no metrics.csv
    (tmp_path / "metrics.csv").write_text("frames,eval_success\nnot,numbers\n")
    assert plot_success_curve(tmp_path) is None  # nothing to draw
    (tmp_path / "metrics.csv").write_text("frames,eval_success\n100,0.5\n200,1.0\n")
    capsys.readouterr()
    assert plot_success_curve(tmp_path, tmp_path / "missing" / "curve.png") is None  # unwritable
    said = capsys.readouterr().err
    assert "warning: the success curve" in said and "curve.png was not drawn" in said
    assert plot_success_curve(tmp_path) == tmp_path / "success_curve.png"


@pytest.mark.parametrize("path", sorted((EXAMPLES / "variants").glob("*.toml")), ids=str)
def test_example_variants_files_load_for_every_thesis_env(path):
    from etgl_cli.experiments.methods import load_variants

    for env in ("wallmaze", "umaze", "pointpush"):  # each variant's config resolves there
        methods = load_variants(path, env)
        assert methods and all(m.source.startswith("variants") for m in methods.values())
