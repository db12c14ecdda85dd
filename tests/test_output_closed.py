"""What etgl does for a user outside its venv and behind a pipe: the commands it prints run
as printed (``make train`` runs ``.venv/bin/etgl`` with no venv on PATH), and a closed stdout
(``etgl train ... | head``) stops the run at once, checkpointed and resumable."""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

from etgl_cli.runfolder.status import read_status

SCRIPT = Path(sys.executable).with_name("etgl")
# Without the venv's bin: where `make train` runs it, a bare `etgl` is not found.
BARE_PATH = os.pathsep.join(
    p for p in os.environ["PATH"].split(os.pathsep) if Path(p) != SCRIPT.parent
)
SHORT = [
    "train",
    "--env",
    "wallmaze",
    "--frames",
    "20000",
    "--eval-every",
    "500",
    "--checkpoint-every",
    "500",
    "--set",
    "schedule.warmup=500",
    "--set",
    "schedule.eval_episodes=1",
]


def bare(cmd: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PATH": BARE_PATH}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_printed_resume_command_names_the_script_and_runs(tmp_path):
    run_dir = tmp_path / "run"
    env = {**os.environ, "PATH": BARE_PATH}
    proc = subprocess.Popen(
        [str(SCRIPT), *SHORT, "--quiet", "--out", str(run_dir)],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    while not (run_dir / "checkpoint.pt").exists() and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    command = err.strip().rsplit(" with: ", 1)[1]
    assert command == f"{SCRIPT} train --resume {run_dir}", err
    done = bare([*shlex.split(command), "--frames", "2000", "--quiet"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert read_status(run_dir)["status"] == "finished"


def test_a_closed_stdout_stops_the_run_checkpointed_and_resumable(tmp_path):
    run_dir = tmp_path / "run"
    started = time.monotonic()
    proc = subprocess.Popen(
        [str(SCRIPT), *SHORT, "--out", str(run_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().startswith("etgl train")
    proc.stdout.close()  # `| head -1`: the reader goes away after the first line
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - started < 60  # it stopped; 20,000 frames take minutes
    assert proc.returncode == 128 + signal.SIGPIPE, err
    assert f"resume with: etgl train --resume {run_dir}" in err and "Traceback" not in err
    status = read_status(run_dir)
    assert status["status"] == "interrupted", status
    assert status["signal"] == "SIGPIPE" and "broken pipe" in status["reason"]
    assert status["checkpoint_frames"] == status["frames"] < 20000
    done = subprocess.run(
        [str(SCRIPT), "train", "--resume", str(run_dir), "--frames", "2000", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert read_status(run_dir)["status"] == "finished"
