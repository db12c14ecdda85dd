"""Experiment trackers (``--track wandb,mlflow``): a run's config, curves and success curve
streamed to Weights & Biases or MLflow, beside the run folder's own files (which stay the
record: a tracker is a view of them).

A tracker's run id is kept in ``<run>/tracking.json``, so ``--resume`` continues the same
tracked run. Rows a killed run logged after its last checkpoint are logged again on resume
with the same numbers (wandb drops steps it has seen; MLflow keeps both points).
Where nothing says otherwise the trackers write locally: wandb in offline mode under
``<run>/wandb`` (``wandb sync`` uploads it; ``WANDB_MODE=online`` or an API key logs live),
MLflow to a file store in ``<run>/mlruns`` (``MLFLOW_TRACKING_URI`` names a server instead).
"""

from __future__ import annotations

import json
import os
import tempfile
import uuid
from pathlib import Path
from typing import Any

from etgl_cli.errors import UserError

TRACKERS = ("wandb", "mlflow")
TRACKING_FILE = "tracking.json"
PACKAGES = {"wandb": "wandb", "mlflow": "mlflow-skinny (or mlflow)"}


def check_available(names: list[str]) -> None:
    for name in names:
        try:
            __import__(name)
        except ImportError:
            raise UserError(
                f"--track {name} needs the {PACKAGES[name]} package, which is not installed: "
                f"pip install -e '.[track]' (or pip install {PACKAGES[name].split()[0]}), or "
                f"leave {name} out of --track."
            ) from None


def _saved_ids(run_dir: Path) -> dict[str, str]:
    try:
        data = json.loads((run_dir / TRACKING_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _save_id(run_dir: Path, tracker: str, run_id: str) -> None:
    from etgl_cli.rundir import atomic_write

    ids = {**_saved_ids(run_dir), tracker: run_id}
    atomic_write(run_dir / TRACKING_FILE, json.dumps(ids, indent=2) + "\n")


def flat_params(data: dict[str, Any]) -> dict[str, str]:
    """``{"algo": {"hidden": [128]}}`` -> ``{"algo.hidden": "[128]"}`` (trackers' params)."""
    from etgl_cli.describe import flatten

    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in flatten(data).items()}


def _numbers(row: dict[str, Any], prefix: str) -> dict[str, float]:
    """Numeric fields as ``prefix/name`` (``eval_success`` -> ``eval/success``)."""
    return {
        f"{prefix}/{key.removeprefix(prefix + '_')}": float(value)
        for key, value in row.items()
        if key != "frames" and isinstance(value, int | float) and not isinstance(value, bool)
    }


def _curve_image(run_dir: Path, folder: str) -> Path | None:
    from etgl_cli.plots import plot_success_curve

    return plot_success_curve(run_dir, Path(folder) / "success_curve.png")


class WandbSink:
    """One wandb run per etgl run (resumed with it), its config the run's whole config."""

    def __init__(self, run_dir: Path, config: dict[str, Any]) -> None:
        import wandb

        self.run_dir = run_dir
        mode = os.environ.get("WANDB_MODE") or (
            "online" if os.environ.get("WANDB_API_KEY") else "offline"
        )
        run_id = _saved_ids(run_dir).get("wandb") or uuid.uuid4().hex[:12]
        self.run = wandb.init(
            project=os.environ.get("WANDB_PROJECT", "etgl"),
            name=run_dir.name,
            id=run_id,
            resume="allow",
            dir=str(run_dir),
            mode=mode,
            config=config,
            settings=wandb.Settings(silent=True, console="off"),
        )
        _save_id(run_dir, "wandb", run_id)

    def on_episode(self, row: dict[str, Any]) -> None:
        self.run.log(
            {"train/episode_return": row["return"], "train/success": row["success"]},
            step=int(row["frames"]),
        )

    def on_eval(self, row: dict[str, Any]) -> None:
        self.run.log(_numbers(row, "eval"), step=int(row["frames"]))

    def close(self) -> None:
        import wandb

        with tempfile.TemporaryDirectory() as folder:
            curve = _curve_image(self.run_dir, folder)
            if curve is not None:
                self.run.log({"success_curve": wandb.Image(str(curve))})
        self.run.finish()


class MlflowSink:
    """One MLflow run per etgl run (resumed with it): params, metrics by frame, artifacts."""

    def __init__(self, run_dir: Path, config: dict[str, Any]) -> None:
        os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")  # local: no server needed
        from mlflow.tracking import MlflowClient

        self.run_dir = run_dir
        uri = os.environ.get("MLFLOW_TRACKING_URI") or (run_dir / "mlruns").resolve().as_uri()
        self.client = MlflowClient(tracking_uri=uri)
        run_id = _saved_ids(run_dir).get("mlflow")
        if run_id is None:
            name = os.environ.get("MLFLOW_EXPERIMENT_NAME", "etgl")
            found = self.client.get_experiment_by_name(name)
            experiment = found.experiment_id if found else self.client.create_experiment(name)
            run_id = self.client.create_run(experiment, run_name=run_dir.name).info.run_id
            from mlflow.entities import Param

            params = [Param(k, v[:6000]) for k, v in flat_params(config).items()]
            for i in range(0, len(params), 100):  # MLflow takes at most 100 params a batch
                self.client.log_batch(run_id, params=params[i : i + 100])
            _save_id(run_dir, "mlflow", run_id)
        else:
            self.client.update_run(run_id, status="RUNNING")
        self.run_id = run_id

    def _log(self, values: dict[str, float], frames: int) -> None:
        import time

        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        metrics = [Metric(key.replace("/", "_"), v, now, frames) for key, v in values.items()]
        self.client.log_batch(self.run_id, metrics=metrics)

    def on_episode(self, row: dict[str, Any]) -> None:
        self._log(
            {"train/episode_return": row["return"], "train/success": row["success"]},
            int(row["frames"]),
        )

    def on_eval(self, row: dict[str, Any]) -> None:
        self._log(_numbers(row, "eval"), int(row["frames"]))

    def close(self) -> None:
        from etgl_cli.rundir import read_status

        for name in ("config.toml",):
            if (self.run_dir / name).is_file():
                self.client.log_artifact(self.run_id, str(self.run_dir / name))
        with tempfile.TemporaryDirectory() as folder:
            curve = _curve_image(self.run_dir, folder)
            if curve is not None:
                self.client.log_artifact(self.run_id, str(curve))
        status = (read_status(self.run_dir) or {}).get("status")
        ended = {"finished": "FINISHED", "failed": "FAILED"}.get(str(status), "KILLED")
        self.client.set_terminated(self.run_id, status=ended)


def tracker_sinks(names: list[str], run_dir: Path, config: dict[str, Any]) -> list[Any]:
    kinds = {"wandb": WandbSink, "mlflow": MlflowSink}
    sinks: list[Any] = []
    for name in names:
        try:
            sinks.append(kinds[name](run_dir, config))
        except Exception as err:
            for sink in sinks:
                sink.close()
            first = str(err).strip().splitlines()[0] if str(err).strip() else ""
            raise UserError(
                f"--track {name}: the {name} run could not start ({type(err).__name__}: "
                f"{first[:300]}). Check the tracker's settings (for wandb WANDB_MODE and a "
                "login, for mlflow MLFLOW_TRACKING_URI), or leave it out of --track."
            ) from None
    return sinks
