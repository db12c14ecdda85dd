"""The CLI as a user meets it: exit codes, messages, run folders, reproducibility."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest
import tomllib
import torch
from typer.testing import CliRunner

from etgl_cli.cli import app

runner = CliRunner()
SHORT = [
    "--preset",
    "ddpg",
    "--frames",
    "600",
    "--set",
    "schedule.warmup=200",
    "--eval-every",
    "300",
    "--set",
    "schedule.eval_episodes=2",
    "--set",
    "schedule.updates_per_episode=2",
    "--set",
    "buffer.capacity=5000",
]


def invoke(*args: str):
    return runner.invoke(app, list(args))


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--env", "nope"], "Unknown environment 'nope'"),
        (["--explore", "et-gredy"], "Unknown explorer 'et-gredy'"),
        (["--buffer", "gdrbb"], "Unknown buffer 'gdrbb'"),
        (["--returns", "longst"], "Unknown return estimator 'longst'"),
        (["--preset", "nope"], "Unknown preset 'nope'"),
        (["--set", "explorer.sigmaa=0.3"], "Did you mean 'sigma'"),
        (["--set", "nosuchthing"], "malformed"),
        (["--set", "gamma=2"], "gamma"),
        (["--frames", "-5"], "--frames -5: it takes a whole number >= 1"),
        (["--set", "schedule.batch_size=0"], "schedule.batch_size"),
        (["--config", "/nonexistent/run.toml"], "does not exist"),
    ],
)
def test_bad_input_exits_2_with_one_paragraph(args, needle):
    result = invoke("train", "--preset", "ddpg", *args, "--print-config")
    assert result.exit_code == 2, result.output
    assert needle in result.output
    assert "Traceback" not in result.output


def test_out_that_is_a_file_or_holds_a_run_is_refused(tmp_path):
    target = tmp_path / "afile"
    target.write_text("keep me")
    result = invoke("train", *SHORT, "--out", str(target))
    assert result.exit_code == 2 and "is a file" in result.output
    assert target.read_text() == "keep me"
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.csv").write_text("precious\n")
    result = invoke("train", *SHORT, "--out", str(run))
    assert result.exit_code == 2 and "already holds a run" in result.output
    assert (run / "metrics.csv").read_text() == "precious\n"


def test_a_mistake_found_while_building_leaves_no_run_folder(tmp_path):
    out = tmp_path / "never"
    result = invoke("train", *SHORT, "--set", "buffer.capacity=50", "--out", str(out))
    assert result.exit_code == 2 and "cannot hold one episode" in result.output
    assert not out.exists()


def test_tensorboard_without_the_package_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # import tensorboard fails
    out = tmp_path / "tb"
    result = invoke("train", *SHORT, "--tensorboard", "--out", str(out))
    assert result.exit_code == 2 and "tensorboard" in result.output
    assert not out.exists()


def test_print_config_feeds_back(tmp_path):
    result = invoke("train", "--seed", "5", "--set", "explorer.budget=7", "--print-config")
    assert result.exit_code == 0
    data = tomllib.loads(result.stdout)
    assert data["seed"] == 5 and data["preset"] == "etgl-model"
    assert data["explorer"]["name"] == "et-greedy" and data["explorer"]["budget"] == 7
    assert data["explorer"]["density"]["name"] == "grid"
    path = tmp_path / "c.toml"
    path.write_text(result.output)
    again = invoke("train", "--config", str(path), "--print-config")
    assert again.exit_code == 0 and again.output == result.output


def _rows(path):
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_train_writes_the_run_folder_and_is_reproducible(tmp_path):
    outs = []
    for name in ("a", "b"):
        out = tmp_path / name
        result = invoke("train", *SHORT, "--seed", "3", "--out", str(out), "--quiet")
        assert result.exit_code == 0, result.output
        lines = result.output.strip().splitlines()
        assert lines[0] == str(out) and lines[1].startswith("frames=")
        outs.append(out)
    a, b = outs
    for name in ("config.toml", "metrics.csv", "episodes.csv", "checkpoint.pt", "summary.json"):
        assert (a / name).is_file(), name
    metrics_a, metrics_b = _rows(a / "metrics.csv"), _rows(b / "metrics.csv")
    assert [int(r["frames"]) for r in metrics_a] == [300, 600]
    for row_a, row_b in zip(metrics_a, metrics_b, strict=True):
        for column in row_a:
            if column not in ("fps", "wall_s"):
                assert row_a[column] == row_b[column], column
    episodes = _rows(a / "episodes.csv")
    assert episodes == _rows(b / "episodes.csv")
    assert len(episodes) == 6 and int(episodes[-1]["frames"]) == 600
    assert {"return", "length", "success", "final_x", "final_y"} <= set(episodes[0])
    # The saved config reproduces the run when fed back.
    config_a = tomllib.loads((a / "config.toml").read_text())
    assert config_a["seed"] == 3 and config_a["schedule"]["frames"] == 600
    checkpoint = torch.load(a / "checkpoint.pt", weights_only=False)
    assert {"loop", "algo", "explorer", "buffer", "env_rng"} <= set(checkpoint)
    assert checkpoint["loop"]["frames"] == 600
    assert checkpoint["loop"]["csv_rows"] == {"episodes.csv": 6, "metrics.csv": 2}


def test_different_seed_gives_different_numbers(tmp_path):
    for seed in ("1", "2"):
        assert (
            invoke(
                "train", *SHORT, "--seed", seed, "--out", str(tmp_path / seed), "--quiet"
            ).exit_code
            == 0
        )
    assert _rows(tmp_path / "1" / "episodes.csv") != _rows(tmp_path / "2" / "episodes.csv")


def test_listing_commands():
    result = invoke("strategies")
    assert result.exit_code == 0
    for name in ("gaussian", "fifo", "one-step", "ddpg", "sigma"):
        assert name in result.output
    result = invoke("envs")
    assert result.exit_code == 0
    for name in ("wallmaze", "wallmaze-s1", "wallmaze-s2", "100", "model"):
        assert name in result.output


def test_console_script_exit_code_and_help_imports_no_torch():
    bad = subprocess.run(
        [sys.executable, "-m", "etgl_cli", "train", "--env", "nope"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "Unknown environment" in bad.stderr
    assert "Traceback" not in bad.stderr
    code = (
        "import sys; from etgl_cli.cli import app\n"
        "try:\n    app(['--help'])\nexcept SystemExit: pass\n"
        "assert 'torch' not in sys.modules and 'mujoco' not in sys.modules, 'heavy import'"
    )
    probe = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert probe.returncode == 0, probe.stderr


def test_tensorboard_writes_event_files(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "tb"
    assert invoke("train", *SHORT, "--tensorboard", "--out", str(out), "--quiet").exit_code == 0
    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    assert {"eval/eval_success", "train/episode_return"} <= set(events.Tags()["scalars"])


def test_update_scale_frames_ties_updates_to_stored_frames(tmp_path):
    # 600 frames in episodes of 100 = the horizon: both scales give C per episode once
    # warm-up is over (episodes ending at frames 200, 300, ..., 600: 5 x 2 updates = 10) ...
    for scale in ("episode", "frames"):
        out = tmp_path / scale
        result = invoke(
            "train", *SHORT, "--set", f"schedule.update_scale={scale}", "--out", str(out), "--quiet"
        )
        assert result.exit_code == 0, result.output
        assert torch.load(out / "checkpoint.pt", weights_only=False)["loop"]["updates"] == 10
    # ... but real-time trees store fewer frames than the horizon per episode: 'frames'
    # then runs C per 100 stored frames, credit carried over (computed from episodes.csv).
    out = tmp_path / "realtime"
    result = invoke(
        "train",
        *SHORT,
        "--explore",
        "et-greedy",
        "--set",
        "explorer.model=realtime",
        "--set",
        "schedule.update_scale=frames",
        "--out",
        str(out),
        "--quiet",
    )
    assert result.exit_code == 0, result.output
    rows = _rows(out / "episodes.csv")
    after_warmup = [int(r["length"]) for r in rows if int(r["frames"]) >= 200]
    assert any(length < 100 for length in after_warmup)
    # Credit is carried over, so the whole run gets C per 100 stored frames once warm-up is
    # over, whatever the episode lengths: floor(2 x stored frames / 100) (its remainder < 1
    # is still owed), fewer than C per episode.
    updates = torch.load(out / "checkpoint.pt", weights_only=False)["loop"]["updates"]
    assert updates == (2 * sum(after_warmup)) // 100
    assert updates < 2 * len(after_warmup)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--env", "gym:NoSuchEnv-v0"], "Gymnasium has no environment 'NoSuchEnv-v0'"),
        (["--env", "wallmaze", "--seeds", "0-9"], "--seeds '0-9' is not a list of seeds"),
        (["--env", "wallmaze", "--seeds", "9..0"], "9..0 goes down; write 0..9."),
        (["--env", "wallmaze", "--seeds", "0..2", "--seed", "1"], "give one of them"),
        (["--env", "pointpush", "--preset", "etgl-realtime"], "needs a reversible environment"),
        (["--env", "wallmaze", "--device", "cuda"], "--device cuda places a population's"),
    ],
    ids=[
        "unknown-gym-id",
        "bad-seeds",
        "seeds-going-down",
        "seed-and-seeds",
        "realtime-on-pointpush",
        "device",
    ],
)
def test_print_config_refuses_what_train_refuses(args, needle, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    printed = invoke("train", *args, "--print-config")
    trained = invoke("train", *args, "--frames", "300", "--out", str(tmp_path / "run"))
    assert printed.exit_code == trained.exit_code == 2, (printed.output, trained.output)
    assert needle in " ".join(printed.output.split()) and "Traceback" not in printed.output
    assert list(tmp_path.iterdir()) == []


def test_a_name_a_preset_begins_suggests_the_default_preset_first():
    result = invoke("train", "--preset", "etgl", "--print-config")
    assert result.exit_code == 2 and "Did you mean 'etgl-model'?" in result.output
    shorter = invoke("train", "--preset", "ddpg-h", "--print-config")
    assert "Did you mean 'ddpg-her'?" in shorter.output


def test_an_unknown_table_in_a_runs_config_on_resume_is_one_paragraph(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    config = invoke("train", "--env", "wallmaze", "--preset", "ddpg", "--print-config")
    (run_dir / "config.toml").write_text(config.output + "\n[bogus]\nx = 1\n")
    result = invoke("train", "--resume", str(run_dir))
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert "config.toml' no longer validates: Unknown setting 'bogus'." in text
    assert "pydantic" not in text and "\n\n" not in result.output.strip()


@pytest.mark.parametrize("written", ["1000000", "1_000_000", "1e6", "1M", "1000k", "0.001e9"])
def test_every_count_flag_takes_the_same_number_forms(written):
    result = invoke(
        "train",
        *("--frames", written, "--eval-every", written, "--checkpoint-every", written),
        "--print-config",
    )
    assert result.exit_code == 0, result.output
    schedule = tomllib.loads(result.stdout)["schedule"]
    assert schedule["frames"] == schedule["eval_every"] == schedule["checkpoint_every"] == 10**6


def test_a_negative_count_is_out_of_range_not_malformed() -> None:
    """``-3`` is a whole number below the flag's minimum: the range message, as ``0`` gets."""
    for value in ("-3", "0"):
        result = invoke("compare", "--frames", value, "--dry-run")
        assert result.exit_code == 2, result.output
        text = " ".join(result.output.split())
        assert text.startswith(f"error: --frames {value}: it takes a whole number"), text


def test_a_sweeps_refused_seed_count_names_only_what_a_sweep_takes() -> None:
    """A sweep runs seeds 0..N-1, so its refusal of ``--seeds 3`` never offers a list such
    as 0,3,5 (which a sweep refuses too)."""
    result = invoke("compare", "--seeds", "3", "--dry-run")
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert "--seeds 0..2 or --n-seeds 3" in text and "0,3,5" not in text, text


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["train", "--frames", "1e6x", "--print-config"], "--frames"),
        (["train", "--eval-every", "1.5", "--print-config"], "--eval-every"),
        (["coverage", "--n-seeds", "three", "--dry-run"], "--n-seeds"),
        (["ablate", "--workers", "2 cores", "--dry-run"], "--workers"),
        (["evaluate", "runs/x", "--episodes", "1e"], "--episodes"),
        (["report", "runs/x", "--reps", "1k5"], "--reps"),
        (["plot", "runs/x", "--points", "lots"], "--points"),
    ],
)
def test_a_bad_count_is_one_paragraph_naming_the_flag_and_the_forms(args, flag, tmp_path):
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert text.startswith(f"error: {flag} '{args[args.index(flag) + 1]}' is not a whole number")
    assert "1_000_000, 1e6 or 1M" in text and "\n\n" not in result.output.strip()
    assert "Usage:" not in result.output and "Traceback" not in result.output


def test_a_count_outside_its_range_names_the_range():
    result = invoke("evaluate", "runs/x", "--episodes", "2M")
    assert result.exit_code == 2
    assert "error: --episodes 2M: it takes a whole number from 1 to 1,000,000." in result.output
    assert invoke("train", "--frames", "0", "--print-config").output.startswith(
        "error: --frames 0: it takes a whole number >= 1"
    )


def test_at_and_budget_read_each_number_as_the_count_flags_do():
    from etgl_cli.experiments.coverage_request import parse_budgets
    from etgl_cli.experiments.report import parse_checkpoints

    assert parse_checkpoints("1e6,300k,1_500_000") == [300_000, 1_000_000, 1_500_000]
    assert parse_budgets("1e1..2e1") == [10, 15, 20]
    assert parse_budgets("1_0,2e1") == [10, 20]


def test_a_sweep_says_a_seed_range_must_go_up(tmp_path):
    result = invoke("compare", "--seeds", "4..0", "--out", str(tmp_path / "sweep"))
    assert result.exit_code == 2
    assert "error: --seeds '4..0': a range goes up, and 4..0 goes down; write 0..4." in (
        " ".join(result.output.split())
    )
    assert not (tmp_path / "sweep").exists()


def test_plural_says_one_in_the_singular():
    from etgl_cli.wording import plural

    assert [plural(n, "seed") for n in (0, 1, 2, 1000)] == [
        "0 seeds",
        "1 seed",
        "2 seeds",
        "1,000 seeds",
    ]
    assert plural(1, "analysis", "analyses") == "1 analysis"
    assert plural(3, "analysis", "analyses") == "3 analyses"


def test_an_out_that_holds_a_population_suggests_resuming_the_population(tmp_path):
    pop = tmp_path / "pop"
    tiny = ["--env", "wallmaze", "--preset", "ddpg", "--frames", "300", "--eval-every", "300"]
    tiny += ["--set", "schedule.warmup=100", "--quiet"]
    assert invoke("train", *tiny, "--seeds", "0..1", "--out", str(pop)).exit_code == 0
    before = sorted(p.relative_to(pop) for p in pop.rglob("*"))
    for args in (["--seeds", "0..1"], []):  # the population again, or a single run there
        result = invoke("train", *tiny, *args, "--out", str(pop))
        assert result.exit_code == 2, result.output
        text = " ".join(result.output.split())
        assert f"Continue the population with `etgl train --resume {pop}`" in text
        assert "/s0" not in text and "\n\n" not in result.output.strip()
    assert sorted(p.relative_to(pop) for p in pop.rglob("*")) == before
    resumed = invoke("train", "--resume", str(pop))  # the command it suggests works
    assert resumed.exit_code == 0, resumed.output
    said = " ".join(resumed.output.split())
    frames = [json.loads((pop / s / "run.json").read_text())["frames"] for s in ("s0", "s1")]
    assert (
        f"every member already finished (s0 at {frames[0]:,} frames, s1 at {frames[1]:,})" in said
    )
    assert f"nothing to do. Give --frames N (N > {max(frames):,}) to extend them." in said
    assert sorted(p.relative_to(pop) for p in pop.rglob("*")) == before  # nothing rewritten


@pytest.mark.parametrize(
    ("seeds", "differ"),
    [
        ("0..2", "asks for s0, s1, s2: s2 is not in it."),
        ("0", "asks for s0: s1 would be left out."),
        ("5..6", "asks for s5, s6: s5, s6 are not in it and s0, s1 would be left out."),
    ],
)
def test_a_population_into_a_folder_of_another_population_is_refused(tmp_path, seeds, differ):
    """Other seeds into the folder of seeds 0..1 would rewrite its population.csv to list
    only them: refused in one paragraph naming the seeds there, the seeds asked for and which
    differ, nothing written, with the command that continues the one there."""
    pop = tmp_path / "pop"
    tiny = ["--env", "wallmaze", "--preset", "ddpg", "--frames", "300", "--eval-every", "300"]
    tiny += ["--set", "schedule.warmup=100", "--quiet"]
    assert invoke("train", *tiny, "--seeds", "0..1", "--out", str(pop)).exit_code == 0
    before = {p: p.read_bytes() for p in pop.rglob("*") if p.is_file()}
    result = invoke("train", *tiny, "--seeds", seeds, "--out", str(pop))
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit) and "Traceback" not in result.output
    text = " ".join(result.output.split())
    assert f"--out '{pop}' holds a population of s0, s1, and --seeds {differ}" in text, text
    assert f"Continue the one there (s0, s1) with `etgl train --resume {pop}`" in text, text
    assert "\n\n" not in result.output.strip()
    assert {p: p.read_bytes() for p in pop.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize(
    ("name", "suggested"),
    [
        ("etgl", "Did you mean one of 'etgl-model', 'etgl-buffer', 'etgl-model-her', "),
        ("etgl-modle", "Did you mean one of 'etgl-model', 'etgl-model-her'?"),
        ("ddgp", "Did you mean 'ddpg'?"),
        ("zzz", "is not a method. Methods:"),
    ],
)
def test_an_unknown_method_suggests_the_closest_names(name, suggested, tmp_path):
    result = invoke("compare", "--methods", name, "--out", str(tmp_path / "sweep"))
    assert result.exit_code == 2
    text = " ".join(result.output.split())
    assert suggested in text and "\n\n" not in result.output.strip()
    if name == "etgl":  # every method it begins is offered, the default preset first
        assert "'etgl-sac'" in text and "'etgl-td3'" in text and "more starting with 'etgl'" in text
    assert not (tmp_path / "sweep").exists()


def test_train_into_a_pipe_prints_plain_progress_lines_and_quiet_none(tmp_path):
    import os

    env = {k: v for k, v in os.environ.items() if not k.startswith(("FORCE_COLOR", "TTY_"))}
    tiny = ["--env", "wallmaze", "--preset", "ddpg", "--frames", "600", "--eval-every", "300"]
    tiny += ["--set", "schedule.warmup=100", "--set", "schedule.updates_per_episode=2"]
    command = [sys.executable, "-m", "etgl_cli", "train", *tiny]
    piped = subprocess.run(
        [*command, "--out", str(tmp_path / "a")], capture_output=True, text=True, env=env
    )
    assert piped.returncode == 0, piped.stderr
    lines = [line for line in piped.stdout.splitlines() if line.startswith("train ")]
    assert [line.split(",")[0] for line in lines] == [
        "train 300/600 frames (50.0%)",
        "train 600/600 frames (100.0%)",
    ], piped.stdout
    assert "eval success 0.00" in lines[0] and "/s ep " not in piped.stdout  # no live line
    quiet = subprocess.run(
        [*command, "--out", str(tmp_path / "b"), "--quiet"], capture_output=True, text=True, env=env
    )
    assert quiet.returncode == 0 and "frames (" not in quiet.stdout + quiet.stderr
    assert quiet.stdout.splitlines()[0] == str(tmp_path / "b")


def test_the_train_header_is_one_line_in_a_log(tmp_path) -> None:
    """Written to a file (80 columns by default), the header still holds the run's settings
    and its folder on one line, so grep finds them together."""
    out = tmp_path / ("a-long-folder-name-for-the-run-" * 3)
    result = invoke(
        "train",
        "--env",
        "wallmaze",
        "--preset",
        "ddpg",
        "--frames",
        "300",
        "--set",
        "schedule.warmup=100",
        "--set",
        "schedule.eval_every=300",
        "--out",
        str(out),
    )
    assert result.exit_code == 0, result.output
    header = next(line for line in result.output.splitlines() if "etgl train" in line)
    assert "returns=" in header and header.endswith(str(out)), result.output


def _printed_config(*args: str) -> dict:
    result = invoke("train", "--env", "umaze", "--explore", "ez-greedy", *args, "--print-config")
    assert result.exit_code == 0, result.output
    return tomllib.loads(result.stdout)


def test_train_quick_rescales_the_thesis_settings_to_its_frames() -> None:
    plain = _printed_config("--frames", "30k", "--eval-every", "3k")
    quick = _printed_config("--frames", "30k", "--quick")
    assert plain["explorer"]["decay"] == 0.9999988  # the preset's, for 6M frames
    # By hand: decay ** (6e6 / 3e4) = 0.9999988 ** 200; warm-up 20,000 x 3e4 / 6e6 = 100,
    # below the floor min(5,000, 3,000) = 3,000; capacities 1e6 and 5e4 x 1/200 = 5,000 and
    # 250, both up to the floor 5,000; an evaluation every 30,000 / 30 = 1,000 frames.
    assert quick["explorer"]["decay"] == pytest.approx(0.9999988**200, rel=1e-12)
    assert quick["schedule"]["warmup"] == 3_000
    assert quick["buffer"]["beta_capacity"] == 5_000
    assert quick["buffer"]["e_capacity"] == 5_000
    assert quick["schedule"]["eval_every"] == 1_000
    assert quick["schedule"]["frames"] == 30_000
    assert _printed_config("--quick")["schedule"]["frames"] == 300_000  # --quick's budget


def test_train_quick_keeps_what_set_and_flags_give() -> None:
    args = ("--frames", "30k", "--quick", "--set", "explorer.decay=0.999", "--eval-every", "5k")
    quick = _printed_config(*args)
    assert quick["explorer"]["decay"] == 0.999
    assert quick["schedule"]["eval_every"] == 5_000
    assert quick["schedule"]["warmup"] == 3_000  # the rest still rescaled


def test_train_quick_is_refused_beside_a_config_file_and_resume(tmp_path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('[env]\nname = "umaze"\n')
    result = invoke("train", "--config", str(path), "--quick", "--print-config")
    assert result.exit_code == 2
    assert "--quick" in result.output and "--config" in result.output
    assert "Traceback" not in result.output
    result = invoke("train", "--resume", str(tmp_path), "--quick")
    assert result.exit_code == 2 and "--quick cannot be combined" in result.output


def test_a_short_train_without_quick_notes_the_unscaled_settings(tmp_path) -> None:
    short = ["--env", "umaze", "--explore", "ez-greedy", "--frames", "3000"]
    fits = [
        "--set",
        "schedule.warmup=500",
        "--eval-every",
        "1500",
        "--set",
        "buffer.e_capacity=5000",
    ]
    result = invoke("train", *short, *fits, "--out", str(tmp_path / "a"))
    assert result.exit_code == 0, result.output
    note = next(line for line in result.stderr.splitlines() if line.startswith("note:"))
    assert "explorer.decay" in note and "buffer.beta_capacity" in note and "--quick" in note
    assert "buffer.e_capacity" not in note and "schedule.warmup" not in note  # given: kept
    printed = invoke("train", *short, *fits, "--print-config")
    assert printed.exit_code == 0 and note in printed.stderr and "note:" not in printed.stdout
    tomllib.loads(printed.stdout)  # still a config file
    quiet = invoke("train", *short, *fits, "--out", str(tmp_path / "b"), "--quiet")
    assert quiet.exit_code == 0 and "note:" not in quiet.output
    quick = invoke("train", *short, "--quick", "--out", str(tmp_path / "c"))
    assert quick.exit_code == 0, quick.output
    assert "note:" not in quick.output


def test_a_schedule_too_long_for_train_frames_offers_quick_first() -> None:
    result = invoke("train", "--env", "umaze", "--frames", "2000", "--print-config")
    assert result.exit_code == 2
    assert "To fix it, give --quick" in result.output and "Traceback" not in result.output


def test_the_unscaled_note_gives_the_explorers_reason_only_where_it_has_one() -> None:
    """DDPG's Gaussian noise has no schedule tied to the frames: its note names the buffer
    left at its 6M-frame size, and says nothing of an explorer's schedule."""
    args = ["--env", "umaze", "--preset", "ddpg", "--frames", "30k", "--eval-every", "3k"]
    result = invoke("train", *args, "--set", "schedule.warmup=2000", "--print-config")
    assert result.exit_code == 0, result.output
    assert "(buffer.capacity not rescaled); --quick rescales them" in result.stderr
    assert "explorer" not in result.stderr
    ez = invoke(
        "train", *args, "--set", "schedule.warmup=2000", "--explore", "ez-greedy", "--print-config"
    )
    assert "the explorer's schedule runs as over 6,000,000 frames" in ez.stderr
