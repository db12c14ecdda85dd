"""Inputs a new user tries that used to break: each exits 2 with one paragraph, writes nothing.

Every case runs ``etgl train`` for real (not ``--print-config``) with ``--out`` inside a
scratch folder that is also the working directory, and checks the exit code, that there is
no traceback, that the message names the value, and that no file or folder was created.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, get_args

import gymnasium
import numpy as np
import pytest
import tomllib
from gymnasium import spaces
from pydantic import BaseModel, ValidationError
from typer.testing import CliRunner

from etgl_cli import registry
from etgl_cli.cli import app
from etgl_cli.config import RunConfig, ScheduleConfig

runner = CliRunner()
FAST = ["--frames", "300", "--set", "schedule.warmup=100", "--eval-every", "300"]


def tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, *args: str) -> str:
    """Run ``etgl train ARGS --out tmp/run``; assert exit 2 and nothing written; the message."""
    monkeypatch.chdir(tmp_path)
    before = tree(tmp_path)
    out = tmp_path / "run"
    result = runner.invoke(app, ["train", *args, "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert result.output.startswith("error: ") and result.output.count("error:") == 1
    assert "\n\n" not in result.output.strip(), "one paragraph"
    assert not out.exists(), "a run folder was created"
    assert tree(tmp_path) == before, "a file was written"
    return " ".join(result.output.split())


def test_a_config_file_that_is_not_utf8(tmp_path, monkeypatch):
    garbage = tmp_path / "run.toml"
    garbage.write_bytes(bytes(range(128, 256)) * 3)
    text = refused(tmp_path, monkeypatch, *FAST, "--config", str(garbage))
    assert "run.toml' is not UTF-8 text" in text and "byte 0 is 0x80" in text


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--set", "algo.actor_lr=inf"], ["'algo.actor_lr' = inf is not a finite number", "> 0"]),
        (["--set", "algo.critic_lr=-inf"], ["'algo.critic_lr' = -inf is not a finite number"]),
        (
            ["--explore", "gaussian", "--set", "explorer.sigma=nan"],
            ["'explorer.sigma' = nan is not a number"],
        ),
        (
            ["--explore", "gaussian", "--set", "explorer.sigma=[0.1, nan]"],
            ["'explorer.sigma' = [0.1, nan]", "finite"],
        ),
        (["--set", "gamma=nan"], ["'gamma' = nan is not a number", "> 0.0 and <= 1.0"]),
        (
            ["--explore", "count-bonus", "--set", "explorer.density.cell=inf"],
            ["explorer.density", "cell: Input should be a finite number"],
        ),
        # A dict option no Config field types: caught by the run-config-wide check.
        (
            ["--env", "gym:PointMaze_UMaze-v3", "--set", "env.kwargs.reward_scale=inf"],
            ["'env.kwargs.reward_scale' = inf is not a finite number"],
        ),
    ],
)
def test_non_finite_numbers_are_refused(tmp_path, monkeypatch, args, needles):
    text = refused(tmp_path, monkeypatch, "--preset", "ddpg", *FAST, *args)
    for needle in needles:
        assert needle in text


@pytest.mark.parametrize(
    ("settings", "needle"),
    [
        (
            ["schedule.updates_per_episode=1000000000"],
            "'schedule.updates_per_episode' = 1000000000: Input should be less than or equal "
            "to 100000",
        ),
        (
            ["schedule.eval_episodes=1000000000"],
            "'schedule.eval_episodes' = 1000000000: Input should be less than or equal to 10000",
        ),
        (
            ["schedule.updates_per_episode=100000", "schedule.batch_size=1024"],
            "draw 102,400,000 transitions per update phase, all at once; etgl takes at most "
            "33,554,432",
        ),
    ],
)
def test_counts_that_would_run_for_days_are_refused(tmp_path, monkeypatch, settings, needle):
    sets = [arg for setting in settings for arg in ("--set", setting)]
    text = refused(tmp_path, monkeypatch, "--preset", "ddpg", *FAST, *sets)
    assert needle in text


def test_the_count_bounds_refuse_no_protocol_of_the_presets_or_the_thesis():
    from etgl_cli.config import MAX_EVAL_EPISODES, MAX_PHASE_TRANSITIONS, MAX_UPDATES_PER_EPISODE

    # The largest in use: the authors' Meta-World 250 updates of 512, evaluations of 20.
    assert MAX_UPDATES_PER_EPISODE >= 100 * 250 and MAX_PHASE_TRANSITIONS >= 100 * 250 * 512
    assert MAX_EVAL_EPISODES >= 100 * 20
    ScheduleConfig(updates_per_episode=100_000, batch_size=256, eval_episodes=10_000)


@pytest.mark.parametrize(
    ("hidden", "needle"),
    [
        ("[-3, 5]", "'algo.hidden[0]' = -3: Input should be greater than or equal to 1"),
        (
            "[200000, 200000]",
            "'algo.hidden[0]' = 200000: Input should be less than or equal to 4096",
        ),
        ("[0]", "'algo.hidden[0]' = 0"),
        ("[]", "at least 1 item"),
        ("[64, 64, 64, 64, 64, 64, 64, 64, 64]", "at most 8 items"),
        ("[4096, 4096, 4096, 4096]", "50,331,648 weights between hidden layers, more than"),
        ("[128, true]", "'algo.hidden[1]' = true"),
    ],
)
def test_layer_sizes_are_positive_and_bounded(tmp_path, monkeypatch, hidden, needle):
    text = refused(
        tmp_path, monkeypatch, "--preset", "ddpg", *FAST, "--set", f"algo.hidden={hidden}"
    )
    assert needle in text


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        # Found while building, before the run folder exists.
        (["--set", "explorer.density.cell=1e-9"], ["1e+20 cells (cell = 1e-09", "max_cells"]),
        (["--set", "explorer.density.cell=0.001"], ["1e+08 cells", "Use a larger cell"]),
        (
            ["--buffer", "fifo", "--set", "buffer.capacity=10000000000000"],
            ["replay storage of 10,000,000,000,000 transitions", "GiB of memory"],
        ),
        (
            ["--set", "explorer.model=buffer", "--set", "explorer.max_groups=1000000000000"],
            ["B_M (1,000,000,000,000 groups", "explorer.max_groups"],
        ),
        # Bounded in the config.
        (
            ["--explore", "ez-greedy", "--set", "explorer.budget=1000000000"],
            ["'explorer.budget' = 1000000000", "less than or equal to 100000"],
        ),
        (
            ["--set", "schedule.batch_size=100000000"],
            ["'schedule.batch_size' = 100000000", "65536"],
        ),
        (
            ["--buffer", "fifo", "--set", "buffer.capacity=120"],
            ["capacity of 120 transitions", "schedule.batch_size = 128"],
        ),
        (
            [
                "--buffer",
                "rs-drb",
                "--set",
                "buffer.capacity=100",
                "--set",
                "schedule.batch_size=256",
            ],
            ["capacity of 100 transitions", "schedule.batch_size = 256"],
        ),
        (["--set", "explorer.density.max_cells=1000000000000"], ["explorer.density", "max_cells"]),
    ],
)
def test_sizes_that_cannot_fit_are_refused_before_anything_is_written(
    tmp_path, monkeypatch, args, needles
):
    text = refused(tmp_path, monkeypatch, *FAST, *args)
    for needle in needles:
        assert needle in text


def test_tree_budget_is_bounded_in_the_config():
    # --print-config never builds a tree, so this cannot allocate anything while unbounded.
    result = runner.invoke(app, ["train", "--set", "explorer.budget=1000000000", "--print-config"])
    assert result.exit_code == 2 and "'explorer.budget' = 1000000000" in result.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (
            ["--set", "schedule.frames=true"],
            "'schedule.frames' = true: Input should be a valid integer",
        ),
        (["--set", 'schedule.frames="5"'], "'schedule.frames' = \"5\""),
        (["--set", "schedule.frames=5.0"], "without a decimal point"),
        (["--set", "tensorboard=1"], "'tensorboard' = 1: Input should be a valid boolean"),
        (["--set", "algo.tau=true"], "'algo.tau' = true"),
        (["--set", "seed=false"], "'seed' = false"),
    ],
)
def test_types_are_strict(tmp_path, monkeypatch, args, needle):
    text = refused(tmp_path, monkeypatch, "--preset", "ddpg", *args)
    assert needle in text


@pytest.mark.parametrize(
    ("name", "content", "needle"),
    [
        ("c.toml", "[schedule]\nframes = true\n", "'schedule.frames' = true"),
        ("c.yaml", "schedule:\n  frames: '5'\n", "write numbers without quotes"),
        ("c.toml", "[env]\nname = 5\n", "'env.name' = 5 is not a name"),
        ("c.toml", "env = 5\n", "'env' = 5 is not a name"),
        ("c.toml", "preset = 7\n", "'preset' = 7 is not a name"),
    ],
)
def test_config_files_are_checked_the_same_way(tmp_path, monkeypatch, name, content, needle):
    path = tmp_path / name
    path.write_text(content)
    text = refused(tmp_path, monkeypatch, "--config", str(path))
    assert needle in text


def test_ints_still_fill_float_fields_and_yaml_reads_exponents(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(
        "algo:\n  actor_lr: 1e-4\n  critic_lr: 2E-3\nschedule:\n  frames: 5000\n"
        "  warmup: 500\n  eval_every: 1000\n"
    )
    result = runner.invoke(
        app, ["train", "--config", str(path), "--set", "gamma=1", "--print-config"]
    )
    assert result.exit_code == 0, result.output
    data = tomllib.loads(result.stdout)
    assert data["gamma"] == 1.0 and data["schedule"]["frames"] == 5000
    assert data["algo"]["actor_lr"] == 1e-4 and data["algo"]["critic_lr"] == 2e-3
    # A section may be named by a string, as the env is.
    result = runner.invoke(app, ["train", "--set", "env=umaze", "--print-config"])
    assert result.exit_code == 0 and tomllib.loads(result.stdout)["env"]["name"] == "umaze"


def test_env_name_that_is_not_a_string(tmp_path, monkeypatch):
    text = refused(tmp_path, monkeypatch, "--set", "env=5")
    assert "'env' = 5 is not a name" in text and "wallmaze" in text


# --------------------------------------------------------------------------- gym: envs


class _AssertingEnv(gymnasium.Env):
    """Fails inside its own constructor, as gymnasium-robotics' Fetch envs do on some MuJoCo
    versions (``assert joint_type in (...)`` in ``set_joint_qpos``)."""

    def __init__(self, **kwargs: Any) -> None:
        joint_type = kwargs.get("joint_type", "ball")
        assert joint_type in ("hinge", "slide")


class _ResetFailsEnv(gymnasium.Env):
    """Builds, but its first ``reset`` (the adapter's probe) raises."""

    def __init__(self) -> None:
        box = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box}
        )
        self.action_space = box

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        raise RuntimeError("simulator handle is closed")

    def compute_reward(self, achieved: Any, desired: Any, info: Any) -> Any:
        return -np.ones(np.shape(achieved)[:-1])

    def compute_terminated(self, achieved: Any, desired: Any, info: Any) -> Any:
        return np.zeros(np.shape(achieved)[:-1], bool)


@pytest.fixture
def broken_gym_envs():
    ids = {"etgltest/Asserting-v0": _AssertingEnv, "etgltest/ResetFails-v0": _ResetFailsEnv}
    for env_id, cls in ids.items():
        gymnasium.register(id=env_id, entry_point=cls, max_episode_steps=50)
    yield
    for env_id in ids:
        del gymnasium.registry[env_id]


@pytest.mark.parametrize(
    ("env_id", "needles"),
    [
        (
            "etgltest/Asserting-v0",
            [
                "'gym:etgltest/Asserting-v0' could not be built",
                "raised AssertionError",
                "test_inputs.py:",
                "in __init__",
            ],
        ),
        (
            "etgltest/ResetFails-v0",
            [
                "'gym:etgltest/ResetFails-v0' could not be built",
                "RuntimeError: simulator handle is closed",
            ],
        ),
    ],
)
def test_any_failure_while_building_a_gym_env_is_a_user_error(
    tmp_path, monkeypatch, broken_gym_envs, env_id, needles
):
    text = refused(tmp_path, monkeypatch, "--preset", "ddpg", *FAST, "--env", f"gym:{env_id}")
    for needle in needles:
        assert needle in text


def test_a_meta_world_task_without_metaworld_names_its_own_environment(tmp_path, monkeypatch):
    """metaworld pins MuJoCo 3.3.0, so it is not in .venv: the error says where it is."""
    monkeypatch.setitem(sys.modules, "metaworld", None)  # not importable, as in .venv
    text = refused(tmp_path, monkeypatch, *FAST, "--env", "metaworld:button-press-v3")
    assert "Meta-World is not installed here" in text
    assert "make setup-metaworld" in text


# --------------------------------------------------------------------------- printing


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--env", "[bold red]x[/]"], "Unknown environment '[bold red]x[/]'"),
        (
            ["--set", 'explorer.name=""'],
            "The explorer section ([explorer] in a config file) needs a 'name' (got \"\")",
        ),
        (["--set", "explorer.name=5"], "needs a 'name' (got 5)"),
    ],
)
def test_user_text_is_printed_literally(tmp_path, monkeypatch, args, needle):
    text = refused(tmp_path, monkeypatch, "--preset", "ddpg", *args)
    assert needle in text


def test_the_tensorboard_hint_keeps_its_brackets(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # import tensorboard fails
    text = refused(tmp_path, monkeypatch, "--preset", "ddpg", *FAST, "--tensorboard")
    assert "pip install -e '.[tensorboard]'" in text


def test_the_console_script_prints_markup_literally_too():
    import subprocess
    import sys

    bad = subprocess.run(
        [sys.executable, "-m", "etgl_cli", "train", "--env", "[red]x[/]", "--print-config"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "Unknown environment '[red]x[/]'" in bad.stderr
    assert "Traceback" not in bad.stderr


# --------------------------------------------------------------------------- every config


def _configs() -> list[Any]:
    """Every registered strategy's Config model, plus the run config's own models."""
    models: list[Any] = [
        pytest.param(RunConfig, id="run"),
        pytest.param(ScheduleConfig, id="schedule"),
    ]
    for kind in registry.KINDS:
        for name in registry.names(kind):
            model = getattr(registry.get(kind, name).obj, "Config", None)
            if model is None:  # presets have no options
                continue
            models.append(pytest.param(model, id=f"{kind}:{name}"))
    return models


def _kinds(annotation: Any) -> set[type]:
    """The plain types a field annotation admits (``float | list[float]`` -> {float, list})."""
    args = get_args(annotation)
    if not args:
        return {annotation} if isinstance(annotation, type) else set()
    if getattr(annotation, "__origin__", None) in (list, tuple, dict):
        return {annotation.__origin__}
    return set().union(*(_kinds(a) for a in args))


@pytest.mark.parametrize("model", _configs())
def test_every_config_refuses_non_finite_numbers_bools_and_unknown_keys(model: type[BaseModel]):
    from etgl_cli.config import resolve

    base = resolve().model_dump(mode="json") if model is RunConfig else {}
    model.model_validate(base)  # the defaults pass, so every refusal below is the value's
    with pytest.raises(ValidationError):
        model.model_validate({**base, "no_such_option": 1})
    checked = 0
    for name, info in model.model_fields.items():
        kinds = _kinds(info.annotation)
        bad_values: list[Any] = []
        if float in kinds:
            bad_values += [math.inf, -math.inf, math.nan]
        if int in kinds or float in kinds:
            bad_values += [True, "5"]
        for bad in bad_values:
            with pytest.raises(ValidationError):
                model.model_validate({**base, name: bad})
            checked += 1
    assert checked or not any(
        {int, float} & _kinds(i.annotation) for i in model.model_fields.values()
    )


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        (
            "dup.yaml",
            "schedule:\n  batch_size: 64\n  batch_size: 32\n",
            "'batch_size' is given twice",
        ),
        ("dup.yml", "seed: 1\nseed: 2\n", "the key 'seed' is given twice in one mapping (line 2)"),
        ("dup.json", '{"schedule": {"warmup": 1, "warmup": 2}}', "'warmup' is given twice"),
    ],
)
def test_a_key_given_twice_is_refused_in_every_format(tmp_path, monkeypatch, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    assert message in refused(tmp_path, monkeypatch, "--config", str(path), *FAST)


def test_a_yaml_variants_file_with_a_key_given_twice_is_refused(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("mine:\n  preset: etgl-model\n  preset: ddpg\n")
    result = runner.invoke(
        app, ["compare", "--variants", str(path), "--methods", "mine", "--dry-run"]
    )
    assert result.exit_code == 2, result.output
    assert "'preset' is given twice" in result.output and "Traceback" not in result.output


def test_a_huge_set_value_is_cut_in_the_error(tmp_path, monkeypatch):
    message = refused(tmp_path, monkeypatch, "--set", "seed=" + "x" * 100_000, *FAST)
    assert len(message) < 400 and "(100,002 characters)" in message and "'seed'" in message
    message = refused(tmp_path, monkeypatch, "--set", "y" * 50_000, *FAST)
    assert len(message) < 400 and "malformed" in message


def test_a_device_as_config_is_named_for_what_it_is(tmp_path, monkeypatch):
    message = refused(tmp_path, monkeypatch, "--config", "/dev/null", *FAST)
    assert "Config file '/dev/null' is not a regular file" in message


def test_a_missing_variants_file_is_called_a_variants_file(tmp_path):
    missing = tmp_path / "nope.toml"
    result = runner.invoke(app, ["compare", "--variants", str(missing), "--dry-run"])
    assert result.exit_code == 2
    assert f"Variants file '{missing}' does not exist" in " ".join(result.output.split())


def test_a_dotted_key_in_yaml_says_yaml_needs_nesting(tmp_path, monkeypatch):
    path = tmp_path / "c.yaml"
    path.write_text("schedule.batch_size: 64\n")
    message = refused(tmp_path, monkeypatch, "--config", str(path), *FAST)
    assert "'schedule.batch_size'" in message and "nest it instead" in message


@pytest.mark.parametrize(
    "args",
    [
        ["--set", "algo.name=" + "x" * 100_000],
        ["--env", "y" * 100_000],
        ["--env", "gym:" + "y" * 100_000],
        ["--env", "z" * 100_000 + ":ID"],
        ["--set", "k" * 100_000 + "=1"],
        ["--set", "schedule." + "k" * 100_000 + "=1"],
        ["--track", "w" * 100_000],
    ],
    ids=["algo-name", "env", "gym-id", "env-family", "key", "nested-key", "tracker"],
)
def test_a_huge_name_or_key_is_cut_in_the_error(tmp_path, monkeypatch, args):
    message = refused(tmp_path, monkeypatch, *args, *FAST)
    assert len(message) < 800 and "characters)" in message, message[:1000]


def test_torch_threads_is_bounded_and_an_empty_track_is_refused(tmp_path, monkeypatch):
    message = refused(tmp_path, monkeypatch, "--set", "torch_threads=10000", *FAST)
    assert "'torch_threads' = 10000: Input should be less than or equal to 256" in message
    message = refused(tmp_path, monkeypatch, "--track", "", *FAST)
    assert "--track '' names no tracker; leave --track out" in message


def test_an_exponent_without_a_point_is_a_whole_number():
    printed = runner.invoke(
        app, ["train", "--set", "schedule.frames=1e5", "--set", "gamma=1e0", "--print-config"]
    )
    assert printed.exit_code == 0, printed.output
    config = tomllib.loads(printed.stdout)
    assert config["schedule"]["frames"] == 100_000 and config["gamma"] == 1.0
    point = runner.invoke(app, ["train", "--set", "schedule.frames=1.5e5", "--print-config"])
    assert point.exit_code == 2
    assert "without a decimal point, e.g. 150000" in " ".join(point.output.split())


def test_yaml_merge_keys_are_read(tmp_path, monkeypatch):
    path = tmp_path / "c.yaml"
    path.write_text(
        "algo: &net\n  name: ddpg\n  hidden: [32, 32]\n"
        "schedule:\n  <<: {warmup: 100, eval_every: 300}\n  eval_every: 600\n  frames: 900\n"
    )
    printed = runner.invoke(app, ["train", "--config", str(path), "--print-config"])
    assert printed.exit_code == 0, printed.output
    schedule = tomllib.loads(printed.stdout)["schedule"]
    assert (schedule["warmup"], schedule["eval_every"], schedule["frames"]) == (100, 600, 900)
    path.write_text("schedule:\n  <<: {warmup: 100}\n  frames: 900\n  frames: 300\n")
    assert "'frames' is given twice" in refused(tmp_path, monkeypatch, "--config", str(path))
