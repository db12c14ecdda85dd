"""Durable runs: kill a training at any moment, resume it, and get the numbers of a run never
stopped; signals checkpoint; one writer per folder; faults leave the last checkpoint intact."""

from __future__ import annotations

import csv
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from etgl_cli.cli import app
from etgl_cli.config import parse_set, resolve
from etgl_cli.errors import UserError
from etgl_cli.runfolder import run_config
from etgl_cli.runfolder.files import create_run_dir
from etgl_cli.runfolder.status import read_status
from etgl_cli.signals import REPEAT_WINDOW_S
from etgl_cli.trial import Trial
from etgl_cli.trial_open import run_or_resume
from etgl_cli.trial_stops import TrialFailed

runner = CliRunner()
# Short but real: ETGL-DDPG (tree search, GDRB, longest returns) on Wall-maze, with a
# checkpoint every few episodes, so kills land before, between and during checkpoints.
RUN = [
    "--env",
    "wallmaze",
    "--preset",
    "etgl-model",
    "--frames",
    "8000",
    "--eval-every",
    "1000",
    "--checkpoint-every",
    "600",
    "--set",
    "schedule.warmup=1000",
    "--set",
    "schedule.eval_episodes=2",
    "--set",
    "schedule.updates_per_episode=4",
    "--set",
    "buffer.beta_capacity=20000",
    "--set",
    "buffer.e_capacity=5000",
    "--set",
    "seed=3",
]
TIMING = ("fps", "wall_s")


def etgl(*args: str) -> list[str]:
    return [sys.executable, "-m", "etgl_cli.cli", *args]


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        data = list(csv.DictReader(f))
    for row in data:
        for key in TIMING:
            row.pop(key, None)
    return data


def summary(run_dir: Path) -> dict:
    data = json.loads((run_dir / "summary.json").read_text())
    for key in (*TIMING, "run_dir"):
        data.pop(key)
    return data


def assert_same_run(a: Path, b: Path) -> None:
    for name in ("metrics.csv", "episodes.csv"):
        assert rows(a / name) == rows(b / name), name
    assert summary(a) == summary(b)
    assert np.array_equal(np.load(a / "visits.npy"), np.load(b / "visits.npy"))
    assert not list(b.glob("*.tmp"))


def count_rows(path: Path) -> int:
    try:
        return max(path.read_bytes().count(b"\n") - 1, 0)
    except OSError:
        return 0


def run_until(cmd: list[str], run_dir: Path, episodes: int, sig: int) -> int:
    """Start ``cmd``, send ``sig`` once episodes.csv has ``episodes`` rows; its exit code."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        if count_rows(run_dir / "episodes.csv") >= episodes:
            proc.send_signal(sig)
            break
        time.sleep(0.01)
    proc.wait(timeout=120)
    return proc.returncode


@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("straight") / "run"
    result = runner.invoke(app, ["train", *RUN, "--quiet", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def test_sigkill_at_random_moments_then_resume_equals_the_straight_run(straight, tmp_path):
    run_dir = tmp_path / "run"
    total_episodes = count_rows(straight / "episodes.csv")
    rng = np.random.default_rng(11)
    targets = sorted(rng.choice(np.arange(3, total_episodes - 2), size=4, replace=False))
    cmd = etgl("train", *RUN, "--quiet", "--out", str(run_dir))
    for target in targets:
        code = run_until(cmd, run_dir, int(target), signal.SIGKILL)
        assert code == -signal.SIGKILL, f"the run ended before episode {target}"
        assert read_status(run_dir)["status"] == "running"  # killed: nobody could say more
        if (run_dir / "checkpoint.pt").exists():  # it names the next checkpoint, not itself
            loop = torch.load(run_dir / "checkpoint.pt", weights_only=False)["loop"]
            assert loop["next_checkpoint"] > loop["frames"]
        cmd = etgl("train", "--resume", str(run_dir), "--quiet")
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert read_status(run_dir)["status"] == "finished"
    assert_same_run(straight, run_dir)


def test_tensorboard_after_a_kill_and_resume_shows_each_episode_once(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = tmp_path / "run"
    cmd = etgl("train", *RUN, "--frames", "4000", "--tensorboard", "--quiet", "--out", str(run_dir))
    assert run_until(cmd, run_dir, 25, signal.SIGKILL) == -signal.SIGKILL
    saved = torch.load(run_dir / "checkpoint.pt", weights_only=False)["loop"]
    assert count_rows(run_dir / "episodes.csv") > saved["episodes"]  # rows past the checkpoint
    time.sleep(1.1)  # event files are named by the second they open in
    done = subprocess.run(
        etgl("train", "--resume", str(run_dir), "--quiet"), capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert len(list((run_dir / "tensorboard").glob("events.out.tfevents.*"))) == 2
    events = EventAccumulator(str(run_dir / "tensorboard"))
    events.Reload()
    steps = [e.step for e in events.Scalars("train/success")]
    assert steps == [int(r["frames"]) for r in rows(run_dir / "episodes.csv")]
    evals = [e.step for e in events.Scalars("eval/eval_success")]
    assert evals == [int(r["frames"]) for r in rows(run_dir / "metrics.csv")]


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_checkpoints_marks_interrupted_and_resumes(straight, tmp_path, sig, code):
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        etgl("train", *RUN, "--quiet", "--out", str(run_dir)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    while count_rows(run_dir / "episodes.csv") < 25 and proc.poll() is None:
        time.sleep(0.01)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code
    status = read_status(run_dir)
    assert status["status"] == "interrupted"
    assert f"etgl train --resume {run_dir}" in err and "Traceback" not in err
    # The checkpoint was taken at the episode boundary after the signal.
    saved = torch.load(run_dir / "checkpoint.pt", weights_only=False)["loop"]
    assert saved["episodes"] >= 25 and saved["csv_rows"]["episodes.csv"] == saved["episodes"]
    result = runner.invoke(app, ["train", "--resume", str(run_dir), "--quiet"])
    assert result.exit_code == 0, result.output
    assert_same_run(straight, run_dir)


def test_a_live_run_has_one_writer_and_a_stale_lock_is_taken_over(tmp_path):
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        etgl("train", *RUN, "--frames", "200000", "--quiet", "--out", str(run_dir)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        while count_rows(run_dir / "episodes.csv") < 12:
            assert proc.poll() is None
            time.sleep(0.01)
        second = runner.invoke(app, ["train", "--resume", str(run_dir), "--quiet"])
        assert second.exit_code == 2
        assert f"pid {proc.pid}" in second.output and "Traceback" not in second.output
        other = runner.invoke(app, ["train", *RUN, "--quiet", "--out", str(run_dir)])
        assert other.exit_code == 2 and "already holds a run" in other.output
    finally:
        proc.kill()
        proc.wait()
    # The holder is dead: its lock file still names it, and --resume takes the folder over.
    assert (run_dir / ".lock").read_text().split()[0] == str(proc.pid)
    resumed = runner.invoke(app, ["train", "--resume", str(run_dir), "--quiet", "--frames", "9000"])
    assert resumed.exit_code == 0, resumed.output
    assert read_status(run_dir)["status"] == "finished"


def test_a_folder_in_use_is_refused_with_one_message_whichever_path_opens_it(tmp_path):
    """train --resume, the Python API (run_or_resume, Trial.from_checkpoint), a sweep's trial
    and a population's member all say the same paragraph of a folder another process writes."""
    from etgl_cli.experiments.jobs import run_trial_job
    from etgl_cli.population import run_or_resume_population
    from etgl_cli.runfolder.lock import RunLock

    config = _config()
    run_dir = tmp_path / "run"
    Trial.start(config, run_dir).run(stop_at=1000)  # checkpointed: every path would continue it
    holder = RunLock(run_dir).acquire()  # another writer (flock: another open file, same pid)
    said: dict[str, str] = {}
    try:
        resumed = runner.invoke(app, ["train", "--resume", str(run_dir), "--quiet"])
        assert resumed.exit_code == 2 and "Traceback" not in resumed.output
        said["train --resume"] = resumed.output.removeprefix("error: ")
        for name, opens in (
            ("run_or_resume", lambda: run_or_resume(None, run_dir)),
            ("run_or_resume(config)", lambda: run_or_resume(config, run_dir)),
            ("Trial.from_checkpoint", lambda: Trial.from_checkpoint(run_dir)),
            ("population", lambda: run_or_resume_population([(config, run_dir)])),
        ):
            with pytest.raises(UserError) as refused:
                opens()
            said[name] = str(refused.value)
        job = run_trial_job(config.model_dump(mode="json"), str(run_dir))
        assert job["status"] == "failed"
        said["sweep trial"] = job["error"]
    finally:
        holder.release()
    texts = {name: " ".join(text.split()) for name, text in said.items()}
    first = texts["train --resume"]
    assert f"'{run_dir}' is in use by a live etgl process (pid {os.getpid()} on " in first
    assert "kill -INT" in first
    assert texts == dict.fromkeys(texts, first)
    assert read_status(run_dir)["status"] == "interrupted"  # nobody wrote the folder meanwhile


def test_runs_started_in_the_same_second_get_their_own_folders(tmp_path, monkeypatch):
    first = create_run_dir(tmp_path / "wallmaze-ddpg-s0-20261215-020000", unique=True)
    second = create_run_dir(tmp_path / "wallmaze-ddpg-s0-20261215-020000", unique=True)
    assert first != second and first.is_dir() and second.is_dir()
    # And through the CLI, without --out, when the clock does not move.
    monkeypatch.chdir(tmp_path)
    fixed = tmp_path / "runs" / "same-second"
    monkeypatch.setattr(run_config, "default_run_dir", lambda config: fixed)
    short = ["--preset", "ddpg", "--frames", "300", "--set", "schedule.warmup=100"]
    short += ["--eval-every", "300"]
    for _ in range(2):
        result = runner.invoke(app, ["train", *short, "--quiet"])
        assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["same-second", "same-second-2"]


def _config(*extra: str):
    settings = [
        "schedule.frames=3000",
        "schedule.warmup=500",
        "schedule.eval_every=1000",
        "schedule.eval_episodes=1",
        "schedule.updates_per_episode=4",
        "schedule.checkpoint_every=1000",
        "buffer.capacity=5000",
        *extra,
    ]
    return resolve(set_data=parse_set(settings), flag_data={"preset": "ddpg"})


def test_a_non_finite_loss_fails_the_run_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    from etgl_cli.algorithms.ddpg import DDPG

    original = DDPG.update

    def poisoned(self, targets):
        if self.updates == 40:  # frame ~1,500: after the 1,000-frame checkpoint
            with torch.no_grad():
                self.critic.net[0].weight.fill_(float("nan"))
        return original(self, targets)

    monkeypatch.setattr(DDPG, "update", poisoned)
    run_dir = tmp_path / "run"
    with pytest.raises(TrialFailed, match=r"critic_loss.*non-finite.*at frame") as failure:
        Trial.start(_config(), run_dir).run()
    status = read_status(run_dir)
    assert status["status"] == "failed" and "critic_loss" in status["error"]
    assert "last good checkpoint (1,000 frames)" in str(failure.value)
    saved = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    assert saved["loop"]["frames"] == 1000
    assert all(torch.isfinite(t).all() for t in saved["algo"]["critic"].values())


def test_a_full_disk_mid_run_fails_cleanly_and_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    saves = {"n": 0}
    real_save = torch.save

    def save_until_full(obj, f, *args, **kwargs):
        saves["n"] += isinstance(obj, dict) and "loop" in obj  # checkpoints (not best.pt)
        if saves["n"] == 2 and "loop" in obj:
            f.write(b"partial")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", save_until_full)
    run_dir = tmp_path / "run"
    with pytest.raises(TrialFailed, match="No space left on device") as failure:
        Trial.start(_config(), run_dir).run()
    assert "last good checkpoint (1,000 frames)" in str(failure.value)
    assert not list(run_dir.glob("*.tmp"))
    assert read_status(run_dir)["status"] == "failed"
    monkeypatch.setattr(torch, "save", real_save)
    saved = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    assert saved["loop"]["frames"] == 1000
    # The failed run resumes from that checkpoint and finishes as a straight run does.
    resumed = run_or_resume(None, run_dir)
    straight = Trial.start(_config(), tmp_path / "straight").run()
    assert resumed.frames == straight.frames and resumed.final_return == straight.final_return
    assert_same_run(tmp_path / "straight", run_dir)


def test_the_cli_says_a_failure_in_one_paragraph_and_exits_1(tmp_path, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", full)
    result = runner.invoke(
        app,
        [
            "train",
            "--preset",
            "ddpg",
            "--frames",
            "400",
            "--set",
            "schedule.warmup=100",
            "--eval-every",
            "400",
            "--quiet",
            "--out",
            str(tmp_path / "run"),
        ],
    )
    assert result.exit_code == 1
    assert "No space left on device" in result.output and "Traceback" not in result.output


def test_resume_finished_extend_and_restart_without_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    Trial.start(_config(), run_dir).run()
    again = runner.invoke(app, ["train", "--resume", str(run_dir)])
    assert again.exit_code == 0 and "already finished" in again.output
    longer = runner.invoke(app, ["train", "--resume", str(run_dir), "--frames", "4000", "--quiet"])
    assert longer.exit_code == 0, longer.output
    assert json.loads((run_dir / "summary.json").read_text())["frames"] >= 4000
    assert "frames = 4000" in (run_dir / "config.toml").read_text()
    # A folder whose trial never reached a checkpoint restarts from scratch, saying so.
    fresh = tmp_path / "fresh"
    started = Trial.start(_config(), fresh)
    started.lock.release()
    assert (fresh / "metrics.csv").read_text().startswith("frames,episodes,eval_success")
    restarted = runner.invoke(app, ["train", "--resume", str(fresh), "--quiet"])
    assert restarted.exit_code == 0, restarted.output
    assert "restarting the run from scratch" in restarted.output
    reference = tmp_path / "reference"
    Trial.start(_config(), reference).run()
    assert_same_run(reference, fresh)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--resume", "{dir}", "--set", "seed=1"], "cannot be combined"),
        (["--resume", "{dir}/nothing"], "holds no etgl run"),
        (["--out", ""], "--out is empty"),
        (["--out", "{dir}/only-status"], "already holds a run"),
        (["--out", "{dir}/only-tensorboard"], "already holds a run"),
    ],
)
def test_run_folder_mistakes_exit_2_and_touch_nothing(tmp_path, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)  # `--out ""` would have written into the current folder
    (tmp_path / "only-status").mkdir()
    (tmp_path / "only-status" / "run.json").write_text('{"status": "failed"}')
    (tmp_path / "only-tensorboard" / "tensorboard").mkdir(parents=True)
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    result = runner.invoke(app, ["train", *(a.replace("{dir}", str(tmp_path)) for a in args)])
    assert result.exit_code == 2, result.output
    assert needle in result.output and "Traceback" not in result.output
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before
    assert (tmp_path / "only-status" / "run.json").read_text() == '{"status": "failed"}'


def test_extending_a_run_keeps_its_coverage_threshold(tmp_path):
    # K x frames / 1e6 with frames the budget the run started with: 1000 x 3000 / 1e6 = 3.
    run_dir = tmp_path / "run"
    Trial.start(_config("coverage.scale_threshold=true"), run_dir).run()
    before = rows(run_dir / "metrics.csv")
    result = run_or_resume(None, run_dir, frames=6000)
    assert result.frames >= 6000
    loop = torch.load(run_dir / "checkpoint.pt", weights_only=False)["loop"]
    assert loop["coverage_threshold"] == 3.0
    after = rows(run_dir / "metrics.csv")
    assert after[: len(before)] == before
    assert [float(r["coverage"]) for r in after] == sorted(float(r["coverage"]) for r in after)


def test_a_run_paused_with_stop_at_then_resumed_equals_the_straight_run(straight, tmp_path):
    run_dir = tmp_path / "run"
    config = resolve(
        flag_data={"preset": "etgl-model", "env": {"name": "wallmaze"}},
        file_data=None,
        set_data=parse_set(
            [
                "schedule.frames=8000",
                "schedule.eval_every=1000",
                "schedule.checkpoint_every=600",
                "schedule.warmup=1000",
                "schedule.eval_episodes=2",
                "schedule.updates_per_episode=4",
                "buffer.beta_capacity=20000",
                "buffer.e_capacity=5000",
                "seed=3",
            ]
        ),
    )
    paused = Trial.start(config, run_dir).run(stop_at=3000)
    assert 3000 <= paused.frames < 8000
    assert read_status(run_dir)["status"] == "interrupted"
    assert not (run_dir / "summary.json").exists()
    straight_evals = rows(straight / "metrics.csv")
    assert rows(run_dir / "metrics.csv") == straight_evals[: len(rows(run_dir / "metrics.csv"))]
    Trial.from_checkpoint(run_dir).run()
    assert_same_run(straight, run_dir)


# --------------------------------------------------------------------------- stopping long work

STOP_S = 20  # a signal must end the process this soon, start-up of the stop included
LONG = ["--env", "wallmaze", "--preset", "ddpg", "--frames", "100000", "--quiet"]
LONG += ["--checkpoint-every", "100", "--set", "schedule.warmup=200"]


def stop_when(cmd: list[str], ready, sig: int, again_after: float | None = None) -> tuple[int, str]:
    """Start ``cmd``; once ``ready()`` (and a moment more), send ``sig`` (and again
    ``again_after`` seconds later). Its exit code and stderr; fails if it has not ended
    ``STOP_S`` after the signal."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        while proc.poll() is None and not ready() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()[1]
        time.sleep(1.0)  # well into the long work
        proc.send_signal(sig)
        if again_after is not None:
            time.sleep(again_after)
            proc.send_signal(sig)
        try:
            _, err = proc.communicate(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{signal.Signals(sig).name} did not stop it within {STOP_S} s")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err


def checkpointed_at(run_dir: Path) -> int:
    return int((read_status(run_dir) or {}).get("checkpoint_frames") or 0)


def assert_resumable(run_dir: Path) -> dict:
    """The folder says interrupted, and its last checkpoint is the one a resume continues."""
    from etgl_cli.runfolder.checkpoints import load_checkpoint

    status = read_status(run_dir)
    assert status["status"] == "interrupted", status
    loop = load_checkpoint(run_dir).state["loop"]
    assert loop["frames"] == status["checkpoint_frames"]
    assert count_rows(run_dir / "episodes.csv") >= loop["csv_rows"]["episodes.csv"]
    trial = Trial.from_checkpoint(run_dir)  # builds and restores: a resume would go on
    trial.folder.release()
    return loop


def test_sigterm_in_a_long_update_phase_stops_within_seconds(tmp_path):
    # 50,000 updates after every episode from frame 200 on: minutes per phase on a CPU.
    run_dir = tmp_path / "run"
    updates = ["--set", "schedule.updates_per_episode=50000"]
    cmd = etgl("train", *LONG, *updates, "--out", str(run_dir))
    code, err = stop_when(cmd, lambda: checkpointed_at(run_dir) > 0, signal.SIGTERM)
    assert code == 143, err
    said = " ".join(err.split())
    assert "interrupted (SIGTERM) at once, before its next checkpoint" in said
    assert f"resume from its last checkpoint ({checkpointed_at(run_dir):,} frames)" in said
    assert read_status(run_dir)["signal"] == "SIGTERM"
    loop = assert_resumable(run_dir)
    assert loop["updates"] == 0 and loop["frames"] < 200  # from before the phase


def test_sigterm_in_a_long_evaluation_stops_within_seconds_and_keeps_its_boundary(tmp_path):
    # 10,000 evaluation episodes at frame 300: a quarter of an hour on a CPU.
    run_dir = tmp_path / "run"
    cmd = etgl(
        "train",
        *LONG,
        "--eval-every",
        "300",
        "--set",
        "schedule.eval_episodes=10000",
        "--out",
        str(run_dir),
    )
    code, err = stop_when(cmd, lambda: checkpointed_at(run_dir) >= 200, signal.SIGTERM)
    assert code == 143, err
    assert "interrupted (SIGTERM) at " in err and "Traceback" not in err
    loop = assert_resumable(run_dir)
    # Checkpointed at the boundary the evaluation began at, the evaluation still due (it runs
    # first on resume), and none of it in metrics.csv.
    assert loop["frames"] >= 300 and loop["next_eval"] <= loop["frames"]
    assert count_rows(run_dir / "metrics.csv") == 0


def test_one_sigterm_delivered_twice_checkpoints_as_one(tmp_path):
    """``timeout 120 make train``: timeout signals make's process group and make passes its
    SIGTERM on, so etgl gets two within milliseconds; that is one request (checkpoint at the
    next episode boundary), not a second one (stop at once)."""
    run_dir = tmp_path / "run"
    cmd = etgl("train", *LONG, "--out", str(run_dir))
    # 0.1 s apart: well within the window, and far enough apart that the process handles each
    # (two that come while its main thread is in C, writing a checkpoint, arrive as one).
    code, err = stop_when(cmd, lambda: checkpointed_at(run_dir) > 0, signal.SIGTERM, 0.1)
    assert code == 143, err
    said = " ".join(err.split())
    assert "interrupted (SIGTERM) at " in said and "at once" not in said, said
    status = read_status(run_dir)
    assert status["checkpoint_frames"] == status["frames"] > 0  # checkpointed where it stopped
    assert_resumable(run_dir)


EXACT = ("schedule.eval_episodes=3",)


@pytest.fixture(scope="module")
def straight_short(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("straight-short") / "run"
    Trial.start(_config(*EXACT), run_dir).run()
    return run_dir


def _signal_on(obj, name: str, when, nth: int, sig: int, folder) -> None:
    """``obj.name`` receives ``sig`` (as the handler would) on the ``nth`` call while
    ``when()`` holds."""
    inner, calls = getattr(obj, name), [0]

    def wrapped(*args, **kwargs):
        calls[0] += bool(when())
        if calls[0] == nth and folder.signals.received is None:
            folder.signals.received = sig
            folder.signals.at = time.perf_counter()
        return inner(*args, **kwargs)

    setattr(obj, name, wrapped)


def test_a_signal_mid_evaluation_checkpoints_before_it_and_resumes_exactly(
    straight_short, tmp_path
):
    from etgl_cli.trial_stops import TrialInterrupted

    run_dir = tmp_path / "run"
    trial = Trial.start(_config(*EXACT), run_dir)
    second = int(rows(straight_short / "metrics.csv")[1]["frames"])
    # The second evaluation is cut 50 steps in.
    cut = lambda: len(trial.state.evals) == 1 and trial.state.frames >= second  # noqa: E731
    _signal_on(trial.comps.eval_env, "step", cut, 50, signal.SIGTERM, trial.folder)
    with pytest.raises(TrialInterrupted) as stop:
        trial.run()
    assert stop.value.checkpointed and stop.value.exit_code == 143
    assert f"interrupted (SIGTERM) at {second:,} frames" in str(stop.value)
    status = read_status(run_dir)
    assert (status["status"], status["signal"], status["checkpoint_frames"]) == (
        "interrupted",
        "SIGTERM",
        second,
    )
    assert count_rows(run_dir / "metrics.csv") == 1  # the cut evaluation left no row
    Trial.from_checkpoint(run_dir).run()
    assert_same_run(straight_short, run_dir)


@pytest.mark.parametrize("grace", [0.0, 60.0])
def test_a_signal_mid_update_phase_stops_consistently_and_resumes_exactly(
    straight_short, tmp_path, monkeypatch, grace
):
    """Grace 0: the rest of the phase is too long, it stops at once from the last checkpoint;
    60 s: the phase ends and the boundary checkpoints. Either resumes exactly."""
    from etgl_cli import signals
    from etgl_cli.trial_stops import TrialInterrupted

    monkeypatch.setattr(signals, "STOP_GRACE_S", grace)
    run_dir = tmp_path / "run"
    trial = Trial.start(_config(*EXACT), run_dir)
    first = int(rows(straight_short / "metrics.csv")[0]["frames"])  # the first checkpoint too
    # The second update of the first phase after that checkpoint.
    after = lambda: trial.state.frames > first  # noqa: E731
    _signal_on(trial.comps.algo, "update", after, 2, signal.SIGINT, trial.folder)
    with pytest.raises(TrialInterrupted) as stop:
        trial.run()
    assert stop.value.exit_code == 130
    status = read_status(run_dir)
    assert status["status"] == "interrupted" and status["signal"] == "SIGINT"
    if grace == 0.0:
        assert not stop.value.checkpointed
        assert f"resume from its last checkpoint ({first:,} frames)" in str(stop.value)
        assert status["checkpoint_frames"] == first
    else:
        assert stop.value.checkpointed
        assert status["checkpoint_frames"] == stop.value.frames > first
    Trial.from_checkpoint(run_dir).run()
    assert_same_run(straight_short, run_dir)


def test_a_second_signal_is_the_one_named(tmp_path):
    from etgl_cli.trial_stops import TrialInterrupted

    run_dir = tmp_path / "run"
    trial = Trial.start(_config(*EXACT), run_dir)
    update, calls = trial.comps.algo.update, [0]

    def update_then_signal(*args, **kwargs):  # SIGTERM, then Ctrl-C, through the handler
        calls[0] += 1
        if calls[0] in (2, 3):  # the first phase's 2nd and 3rd of 4
            trial.folder.signals._handle(signal.SIGTERM if calls[0] == 2 else signal.SIGINT, None)
        return update(*args, **kwargs)

    trial.comps.algo.update = update_then_signal
    with pytest.raises(TrialInterrupted) as stop:
        trial.run()
    assert stop.value.exit_code == 130 and str(stop.value).startswith("interrupted (SIGINT)")
    assert read_status(run_dir)["signal"] == "SIGINT"


@pytest.mark.parametrize(
    ("signum", "gap_s", "at_once"),
    [
        (signal.SIGTERM, 0.01, False),
        (signal.SIGTERM, REPEAT_WINDOW_S + 0.1, True),
        (signal.SIGINT, 0.01, True),  # Ctrl-C pressed twice, quickly: stop at once
    ],
)
def test_a_sigterm_again_is_a_second_request_only_after_the_repeat_window(
    tmp_path, signum, gap_s, at_once
):
    """A signal, then the same again ``gap_s`` later: a SIGTERM within ``REPEAT_WINDOW_S`` is
    the same request (the trial checkpoints at its next episode boundary); after it, or a
    second Ctrl-C at any gap, is a second one (it stops at once, from its last checkpoint)."""
    from etgl_cli.trial_stops import TrialInterrupted

    run_dir = tmp_path / "run"
    trial = Trial.start(_config(*EXACT), run_dir)
    update, calls = trial.comps.algo.update, [0]

    def update_then_signal(*args, **kwargs):  # in the first phase, through the handler
        calls[0] += 1
        if calls[0] in (2, 3):
            time.sleep(gap_s if calls[0] == 3 else 0)
            trial.folder.signals._handle(signum, None)
        return update(*args, **kwargs)

    trial.comps.algo.update = update_then_signal
    with pytest.raises(TrialInterrupted) as stop:
        trial.run()
    assert stop.value.exit_code == 128 + signum and stop.value.checkpointed is not at_once
    status = read_status(run_dir)
    assert status["status"] == "interrupted" and status["signal"] == signal.Signals(signum).name
    assert (status.get("checkpoint_frames") == stop.value.frames) is not at_once


def test_a_finished_run_whose_checkpoints_are_gone_is_not_retrained_over(tmp_path):
    run_dir = tmp_path / "run"
    Trial.start(_config(), run_dir).run()
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        (run_dir / name).unlink()
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    result = runner.invoke(app, ["train", "--resume", str(run_dir), "--frames", "4000"])
    assert result.exit_code == 2, result.output
    said = " ".join(result.output.split())
    assert "holds a finished run of 3,000 frames" in said and "checkpoint files" in said
    assert "etgl train --config" in said and "trial" not in said.split("(in a sweep")[0]
    with pytest.raises(UserError, match="finished run"):  # a sweep's trial: the same refusal
        run_or_resume(None, run_dir, frames=4000)
    after = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    assert after == before
