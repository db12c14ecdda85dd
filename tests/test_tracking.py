"""--track wandb,mlflow: the run's config and curves in real trackers (wandb offline, MLflow's
file store in the run folder), resumed with the run, and clear errors when they cannot be.
Trackers never hold a run hostage: a tracker that cannot be used at a new run's start is exit
2 before the folder exists (within seconds, and a signal ends the wait); one that fails later,
or cannot go on at a resume, is a warning and the run goes on without it."""

from __future__ import annotations

import csv
import itertools
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from etgl_cli import tracking
from etgl_cli.cli import app
from etgl_cli.config import build_config
from etgl_cli.trial import Trial

pytest.importorskip("wandb")
pytest.importorskip("mlflow")

runner = CliRunner()
TINY = [
    "--env",
    "wallmaze",
    "--preset",
    "ddpg",
    *("--set", "schedule.warmup=200", "--set", "schedule.eval_every=400"),
    *("--set", "schedule.eval_episodes=2", "--set", "schedule.checkpoint_every=400"),
    *("--set", "schedule.updates_per_episode=2", "--set", "algo.hidden=[32, 32]"),
    "--quiet",
]


def mlflow_run(run_dir: Path) -> Path:
    ids = json.loads((run_dir / "tracking.json").read_text())
    (found,) = list((run_dir / "mlruns").glob(f"*/{ids['mlflow']}"))
    return found


def metric(run: Path, name: str) -> list[tuple[int, float]]:
    rows = [line.split() for line in (run / "metrics" / name).read_text().splitlines()]
    return [(int(step), float(value)) for _, value, step in rows]


def evaluations(run_dir: Path, column: str = "eval_success") -> list[tuple[int, float]]:
    with open(run_dir / "metrics.csv", newline="") as handle:
        return [(int(r["frames"]), float(r[column])) for r in csv.DictReader(handle)]


WANDB_BLOCK = 32_768  # a .wandb file is a LevelDB-style log of 32 KiB blocks


def wandb_records(path: Path) -> Iterator[Any]:
    """The protobuf records of an offline run's .wandb file, read without a server: a 7-byte
    file header (':W&B', magic, version), then in 32 KiB blocks records of a 7-byte header
    (checksum, length, kind: 1 whole, 2-3-4 first, middle and last piece) and their bytes."""
    import struct

    from wandb.proto import wandb_internal_pb2

    data = path.read_bytes()
    assert data[:4] == b":W&B", path
    pos, pieces = 7, b""
    while pos + 7 <= len(data):
        left = WANDB_BLOCK - pos % WANDB_BLOCK
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7]) if left >= 7 else (0, 0, 0)
        if kind == 0:  # a block's zero padding
            pos += left
            continue
        chunk, pos = data[pos + 7 : pos + 7 + length], pos + 7 + length
        pieces = chunk if kind in (1, 2) else pieces + chunk
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pieces)
            yield record


def wandb_run(run_dir: Path) -> tuple[set[str], dict[str, Any], dict[str, list[tuple[int, float]]]]:
    """What the run folder's offline wandb runs recorded, every session's file in order: the
    run ids, the config, and each logged number's (step, value) history."""
    ids: set[str] = set()
    config: dict[str, Any] = {}
    history: dict[str, list[tuple[int, float]]] = {}
    for path in sorted((run_dir / "wandb").glob("offline-run-*/*.wandb")):
        for record in wandb_records(path):
            kind = record.WhichOneof("record_type")
            if kind == "run":
                ids.add(record.run.run_id)
                config.update({u.key: json.loads(u.value_json) for u in record.run.config.update})
            elif kind == "history":
                row = {
                    item.key or "/".join(item.nested_key): json.loads(item.value_json)
                    for item in record.history.item
                }
                for key, value in row.items():
                    if isinstance(value, int | float) and not key.startswith("_"):
                        history.setdefault(key, []).append((int(row["_step"]), float(value)))
    return ids, config, history


def test_track_streams_config_curves_and_the_success_curve_and_resume_continues_the_run(
    tmp_path: Path,
) -> None:
    run_dir = tmp_path / "run"
    first = runner.invoke(
        app, ["train", *TINY, "--frames", "800", "--track", "wandb,mlflow", "--out", str(run_dir)]
    )
    assert first.exit_code == 0, first.output
    run = mlflow_run(run_dir)
    assert metric(run, "eval_success") == evaluations(run_dir)  # every evaluation, by frame
    assert (run / "params" / "schedule.eval_every").read_text() == "400"
    assert (run / "params" / "env.name").read_text() == "wallmaze"
    artifacts = {p.name for p in (run / "artifacts").iterdir()}
    assert {"config.toml", "success_curve.png"} <= artifacts
    assert "status: 3" in (run / "meta.yaml").read_text()  # FINISHED
    (offline,) = list((run_dir / "wandb").glob("offline-run-*"))
    ids = json.loads((run_dir / "tracking.json").read_text())
    assert ids["wandb"] in offline.name
    # The wandb run read back from its records (what `wandb sync` would upload)
    run_ids, config, history = wandb_run(run_dir)
    assert run_ids == {ids["wandb"]}
    assert config["env"]["name"] == "wallmaze" and config["schedule"]["eval_every"] == 400
    assert history["eval/success"] == evaluations(run_dir)
    assert history["eval/critic_loss"] == evaluations(run_dir, "critic_loss")
    assert [step for step, _ in history["train/episode_return"]] == list(range(100, 801, 100))
    # Extended on resume: the same tracked runs go on, up to the new total.
    more = runner.invoke(app, ["train", "--resume", str(run_dir), "--frames", "1600", "--quiet"])
    assert more.exit_code == 0, more.output
    assert json.loads((run_dir / "tracking.json").read_text()) == ids
    assert mlflow_run(run_dir) == run and len(list((run_dir / "mlruns").glob("*/*/meta.yaml"))) == 1
    logged = metric(run, "eval_success")
    assert logged == evaluations(run_dir) and logged[-1][0] >= 1600
    run_ids, _, history = wandb_run(run_dir)  # the same wandb run, on to the new total
    assert run_ids == {ids["wandb"]} and history["eval/success"] == logged


def test_an_unknown_tracker_or_a_missing_package_is_one_paragraph_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run_dir = tmp_path / "run"
    bad = runner.invoke(app, ["train", *TINY, "--track", "neptune", "--out", str(run_dir)])
    assert bad.exit_code == 2 and "'neptune' is not a tracker" in bad.output
    monkeypatch.setitem(sys.modules, "wandb", None)  # as if not installed
    missing = runner.invoke(app, ["train", *TINY, "--track", "wandb", "--out", str(run_dir)])
    assert missing.exit_code == 2, missing.output
    assert "--track wandb needs the wandb package" in " ".join(missing.output.split())
    assert not run_dir.exists()


def tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def said(result: Any) -> str:
    return " ".join(result.output.split())


def test_a_tracker_that_fails_once_the_run_has_started_is_a_warning_and_the_run_finishes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def refuse(self, run_dir, config, resumed_at=None):
        raise ConnectionError("no server at http://127.0.0.1:1\nmore lines")

    monkeypatch.setattr(tracking.MlflowSink, "__init__", refuse)
    run_dir = tmp_path / "run"
    result = runner.invoke(
        app, ["train", *TINY, "--frames", "400", "--track", "mlflow", "--out", str(run_dir)]
    )
    assert result.exit_code == 0, result.output
    text = said(result)
    assert "warning: --track mlflow: the mlflow run could not start (ConnectionError: no " in text
    assert "the run goes on without mlflow" in text and "more lines" not in text
    assert json.loads((run_dir / "run.json").read_text())["status"] == "finished"
    assert not (run_dir / "tracking.json").exists()


@pytest.mark.parametrize(
    "uri", ["::::", "foo://bar", "file:///proc/x", "http://127.0.0.1:1"], ids=str
)
def test_an_mlflow_uri_that_cannot_be_used_is_exit_2_before_the_run_folder_exists(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, uri: str
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    before, run_dir, start = tree(tmp_path), tmp_path / "run", time.monotonic()
    args = ["train", *TINY, "--frames", "400", "--track", "mlflow", "--out", str(run_dir)]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert time.monotonic() - start < 30  # a server that is not there: no 2-minute retries
    assert f"MLFLOW_TRACKING_URI='{uri}' cannot be used for --track mlflow" in said(result)
    assert "Traceback" not in result.output and "\n\n" not in result.output.strip()
    assert not run_dir.exists() and tree(tmp_path) == before  # no '::::' folder either


@pytest.fixture
def silent_server() -> Iterator[socket.socket]:
    """A loopback port that takes connections and never answers."""
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(120)
    yield server
    server.close()


def start_tracked_run(port: int, run_dir: Path, timeout_s: str) -> subprocess.Popen:
    """``etgl train --track mlflow`` against the server at ``port``, in a process of its own."""
    env = {
        **os.environ,
        "MLFLOW_TRACKING_URI": f"http://127.0.0.1:{port}",
        "ETGL_TRACKER_TIMEOUT": timeout_s,
    }
    cmd = [sys.executable, "-m", "etgl_cli.cli", "train", *TINY, "--frames", "400"]
    return subprocess.Popen(
        [*cmd, "--track", "mlflow", "--out", str(run_dir)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def ended(proc: subprocess.Popen, server: socket.socket, sig: int | None = None) -> float:
    """Once ``proc`` asks ``server`` (send it ``sig`` then): seconds until it ended."""
    try:
        connection, _ = server.accept()  # etgl waits for the server now
        if sig is not None:
            proc.send_signal(sig)
        start = time.monotonic()
        proc.wait(timeout=60)
        connection.close()
        return time.monotonic() - start
    finally:
        proc.kill()
        proc.wait()


def test_a_silent_mlflow_server_is_given_up_within_the_timeout(
    tmp_path: Path, silent_server: socket.socket
) -> None:
    run_dir = tmp_path / "run"
    proc = start_tracked_run(silent_server.getsockname()[1], run_dir, "1")
    assert ended(proc, silent_server) < 10  # 1 s and no retries (MLflow's own: minutes)
    output = proc.stdout.read() if proc.stdout else ""
    assert proc.returncode == 2, output
    assert "cannot be used for --track mlflow: no answer within 1 s" in " ".join(output.split())
    assert "Traceback" not in output and not run_dir.exists()


def test_sigint_ends_the_wait_for_a_silent_mlflow_server_within_seconds(
    tmp_path: Path, silent_server: socket.socket
) -> None:
    run_dir = tmp_path / "run"
    proc = start_tracked_run(silent_server.getsockname()[1], run_dir, "300")
    assert ended(proc, silent_server, signal.SIGINT) < 10
    output = proc.stdout.read() if proc.stdout else ""
    assert proc.returncode == 130 and "Traceback" not in output and not run_dir.exists()


# --------------------------------------------------------------------------- resuming


@pytest.fixture(scope="module")
def tracked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run tracked with MLflow, finished at 400 frames (extended by the tests)."""
    run_dir = tmp_path_factory.mktemp("tracked") / "run"
    args = ["train", *TINY, "--frames", "400", "--track", "mlflow", "--out", str(run_dir)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return run_dir


def extended(
    tracked: Path, tmp_path: Path, *args: str, before: Callable[[Path], Any] = print
) -> tuple[Path, Any]:
    """A copy of the tracked run, changed by ``before``, resumed to 800 frames with ``args``."""
    run_dir = tmp_path / "run"
    shutil.copytree(tracked, run_dir)
    before(run_dir)
    command = ["train", "--resume", str(run_dir), "--frames", "800", "--quiet", *args]
    return run_dir, runner.invoke(app, command)


def test_a_resume_whose_mlflow_store_is_gone_goes_on_in_a_new_mlflow_run(
    tracked: Path, tmp_path: Path
) -> None:
    old = json.loads((tracked / "tracking.json").read_text())["mlflow"]
    run_dir, result = extended(tracked, tmp_path, before=lambda d: shutil.rmtree(d / "mlruns"))
    assert result.exit_code == 0, result.output
    text = said(result)
    assert f"warning: --track mlflow: the run's MLflow run {old} is not in" in text
    assert "goes to a new MLflow run" in text
    new = json.loads((run_dir / "tracking.json").read_text())["mlflow"]
    assert new != old
    logged = metric(mlflow_run(run_dir), "eval_success")
    assert logged and logged[0][0] > 400 and logged[-1][0] >= 800  # the rest of the run


def test_a_resume_where_the_tracker_package_is_missing_goes_on_without_it(
    tracked: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "mlflow", None)  # as if uninstalled
    run_dir, result = extended(tracked, tmp_path)
    assert result.exit_code == 0, result.output
    assert "but the mlflow-skinny (or mlflow) package is not installed here" in said(result)
    assert json.loads((run_dir / "run.json").read_text())["status"] == "finished"
    assert 'track = [\n    "mlflow",\n]' in (run_dir / "config.toml").read_text()  # kept


def test_resume_with_an_empty_track_or_an_edited_track_goes_on_untracked(
    tracked: Path, tmp_path: Path
) -> None:
    logged = metric(mlflow_run(tracked), "eval_success")
    run_dir, result = extended(tracked, tmp_path / "flag", "--track", "")
    assert result.exit_code == 0, result.output
    assert "the rest of the run is not tracked" in said(result)
    assert "track = []" in (run_dir / "config.toml").read_text()
    assert metric(mlflow_run(run_dir), "eval_success") == logged  # nothing more was logged

    def untrack(folder: Path) -> None:
        config = folder / "config.toml"
        config.write_text(config.read_text().replace('track = [\n    "mlflow",\n]', "track = []"))

    edited, result = extended(tracked, tmp_path / "edited", before=untrack)
    assert result.exit_code == 0, result.output  # a tracker is no part of the run's identity
    assert metric(mlflow_run(edited), "eval_success") == logged
    refused = runner.invoke(app, ["train", "--resume", str(edited), "--track", "tensorboard"])
    assert refused.exit_code == 2 and "cannot be switched on with --resume" in said(refused)


def test_a_junk_tracking_json_says_that_a_new_tracked_run_starts(
    tracked: Path, tmp_path: Path
) -> None:
    old = json.loads((tracked / "tracking.json").read_text())["mlflow"]
    run_dir, result = extended(
        tracked, tmp_path, before=lambda d: (d / "tracking.json").write_text("{junk")
    )
    assert result.exit_code == 0, result.output
    text = said(result)
    assert "warning: --track mlflow: tracking.json is damaged (it cannot be read" in text
    assert "from 400 frames, goes to a new mlflow run" in text
    assert json.loads((run_dir / "tracking.json").read_text())["mlflow"] != old


def test_the_documented_commands_read_a_tracked_run_back(
    tracked: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """docs/concepts.md: with the track extra (mlflow-skinny) alone, `mlflow runs describe` and
    MlflowClient read the run's file store, given MLFLOW_ALLOW_FILE_STORE=true."""
    from click.testing import CliRunner as ClickRunner
    from mlflow.cli import cli
    from mlflow.tracking import MlflowClient

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"file://{tracked.resolve()}/mlruns")
    monkeypatch.setenv("MLFLOW_ALLOW_FILE_STORE", "true")
    run_id = json.loads((tracked / "tracking.json").read_text())["mlflow"]
    described = ClickRunner().invoke(cli, ["runs", "describe", "--run-id", run_id])
    assert described.exit_code == 0, described.output
    run = json.loads(described.output[described.output.index("{") :])
    assert run["data"]["params"]["env.name"] == "wallmaze"
    assert "eval_success" in run["data"]["metrics"]
    history = MlflowClient().get_metric_history(run_id, "eval_success")
    assert [(m.step, m.value) for m in history] == evaluations(tracked)
    docs = (Path(__file__).parents[1] / "docs" / "concepts.md").read_text()
    assert "MLFLOW_ALLOW_FILE_STORE=true" in docs and "mlflow runs describe --run-id" in docs
    assert 'get_metric_history(run, "eval_success")' in docs


# --------------------------------------------------------------------------- start-up


def test_the_first_frames_do_not_wait_for_a_tracker_to_start(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """wandb.init takes seconds (tens on a loaded machine): the loop runs meanwhile."""
    first_episode, started_after_it = threading.Event(), []

    class SlowToStart:
        def __init__(self, run_dir: Path, config: dict[str, Any], resumed_at: Any) -> None:
            started_after_it.append(first_episode.wait(15))

        def on_episode(self, row: dict[str, Any]) -> None: ...

        def on_eval(self, row: dict[str, Any]) -> None: ...

        def close(self) -> None: ...

    class Watch(SlowToStart):
        def __init__(self) -> None: ...

        def on_episode(self, row: dict[str, Any]) -> None:
            first_episode.set()

    monkeypatch.setattr(tracking, "WandbSink", SlowToStart)
    sets = [arg for flag, arg in itertools.pairwise(TINY) if flag == "--set"]
    config = build_config(env="wallmaze", preset="ddpg", frames=400, sets=sets, track="wandb")
    Trial.start(config, tmp_path / "run", [Watch()]).run()
    assert started_after_it == [True]
