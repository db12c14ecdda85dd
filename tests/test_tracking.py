"""--track wandb,mlflow: the run's config and curves in real trackers (wandb offline, MLflow's
file store in the run folder), resumed with the run, and clear errors when they cannot be."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from etgl_cli.cli import app
from etgl_cli.rundir import RUN_FILES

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


def evaluations(run_dir: Path) -> list[tuple[int, float]]:
    with open(run_dir / "metrics.csv", newline="") as handle:
        return [(int(r["frames"]), float(r["eval_success"])) for r in csv.DictReader(handle)]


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
    assert list(offline.glob("*.wandb"))  # the run's records, for `wandb sync`
    ids = json.loads((run_dir / "tracking.json").read_text())
    assert ids["wandb"] in offline.name
    # Extended on resume: the same tracked runs go on, up to the new total.
    more = runner.invoke(app, ["train", "--resume", str(run_dir), "--frames", "1600", "--quiet"])
    assert more.exit_code == 0, more.output
    assert json.loads((run_dir / "tracking.json").read_text()) == ids
    assert mlflow_run(run_dir) == run and len(list((run_dir / "mlruns").glob("*/*/meta.yaml"))) == 1
    logged = metric(run, "eval_success")
    assert logged == evaluations(run_dir) and logged[-1][0] >= 1600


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


def test_a_tracker_that_cannot_start_leaves_no_half_made_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from etgl_cli import tracking

    def refuse(self, run_dir, config):
        raise ConnectionError("no server at http://127.0.0.1:1\nmore lines")

    monkeypatch.setattr(tracking.MlflowSink, "__init__", refuse)
    run_dir = tmp_path / "run"
    result = runner.invoke(app, ["train", *TINY, "--track", "mlflow", "--out", str(run_dir)])
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert "--track mlflow: the mlflow run could not start (ConnectionError: no server" in text
    assert not any((run_dir / name).exists() for name in RUN_FILES)
