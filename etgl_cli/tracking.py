"""Experiment trackers (``--track wandb,mlflow``): a run's config, curves and success curve
streamed to Weights & Biases or MLflow, beside the run folder's own files (which stay the
record: a tracker is a view of them).

A tracker's run id is kept in ``<run>/tracking.json``, so ``--resume`` continues the same
tracked run. Rows a killed run logged after its last checkpoint are logged again on resume
with the same numbers (wandb drops steps it has seen; MLflow keeps both points).
Where nothing says otherwise the trackers write locally: wandb in offline mode under
``<run>/wandb`` (``wandb sync`` uploads it; ``WANDB_MODE=online`` or an API key logs live),
MLflow to a file store in ``<run>/mlruns`` (``MLFLOW_TRACKING_URI`` names a server instead).

Trackers never hold a run hostage. A new run checks each tracker before its folder exists
(the package; MLflow's tracking URI, and that its server answers within
``ETGL_TRACKER_TIMEOUT`` seconds): a problem there is one paragraph and exit 2. From then on
each tracker works on a thread of its own (``TrackerThread``), so the first frame never waits
for a tracker to start (wandb takes seconds to tens of seconds) and the loop never waits for
its network; a tracker that fails later, or cannot go on when the run is resumed (its
package gone), is a warning and the run goes on without it.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import tempfile
import threading
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from etgl_cli.errors import UserError, cut_for_message, warn

TRACKERS = ("wandb", "mlflow")
TRACKING_FILE = "tracking.json"
PACKAGES = {"wandb": "wandb", "mlflow": "mlflow-skinny (or mlflow)"}
TIMEOUT_S = float(os.environ.get("ETGL_TRACKER_TIMEOUT", "5"))
"""How long a tracker's server may take to answer at a new run's start (and per request)."""
CLOSE_S = 60.0
"""How long the end of a run waits for a tracker to send what it has queued and finish."""


def check_available(names: list[str]) -> None:
    for name in names:
        if not _installed(name):
            raise UserError(
                f"--track {name} needs the {PACKAGES[name]} package, which is not installed: "
                f"pip install -e '.[track]' (or pip install {PACKAGES[name].split()[0]}), or "
                f"leave {name} out of --track."
            )


def _installed(name: str) -> bool:
    try:
        __import__(name)
    except ImportError:
        return False
    return True


def check_trackers(names: list[str]) -> None:
    """Before a new run's folder is made: every tracker's package, and MLflow's tracking URI
    (its form, and that the store or server answers within ``TIMEOUT_S``); ``UserError``."""
    check_available(names)
    if "mlflow" in names:
        check_mlflow_uri()


def usable_on_resume(names: list[str]) -> list[str]:
    """The run's trackers that can go on here: one whose package is missing is left out,
    with a warning (the run folder keeps every row; a later resume where it is installed
    takes it up again)."""
    usable = []
    for name in names:
        if _installed(name):
            usable.append(name)
        else:
            warn(
                f"the run is tracked with {name}, but the {PACKAGES[name]} package is not "
                f"installed here, so it resumes without {name} (the run folder keeps every "
                f"row; pip install -e '.[track]' to track the rest)."
            )
    return usable


# --------------------------------------------------------------------------- MLflow's URI


def check_mlflow_uri(timeout: float | None = None) -> None:
    """``MLFLOW_TRACKING_URI``, when set, must name a store MLflow can use: a plain folder,
    ``file:///PATH``, a server (``http(s)://``) that answers within ``timeout`` seconds, or
    another store MLflow knows (``databricks``, a database URI). Checked by asking the store
    for one experiment, on a thread: a server that never answers cannot hang the run."""
    uri = os.environ.get("MLFLOW_TRACKING_URI", "")
    if not uri.strip():
        return
    timeout = TIMEOUT_S if timeout is None else timeout
    shown = cut_for_message(uri)
    if "://" not in uri and ":" in uri:  # '::::' would be a folder of that name in the cwd
        raise UserError(_uri_error(shown, "it is neither a URI (SCHEME://...) nor a folder"))
    failure = _answers_within(uri, timeout)
    if failure:
        raise UserError(_uri_error(shown, failure))


def _uri_error(shown: str, why: str) -> str:
    return (
        f"MLFLOW_TRACKING_URI='{shown}' cannot be used for --track mlflow: {why.rstrip('.')}. "
        "Give an "
        "MLflow server (http://HOST:PORT), a file store (file:///ABSOLUTE/PATH, or a folder), "
        "or unset it for a file store in the run folder; or leave mlflow out of --track. "
        "Nothing was written."
    )


def _answers_within(uri: str, timeout: float) -> str | None:
    """None if the store at ``uri`` lists an experiment within ``timeout`` s, else why not."""
    outcome: list[str | None] = []

    def ask() -> None:
        try:
            with _quick_requests(timeout):
                from mlflow.tracking import MlflowClient

                MlflowClient(tracking_uri=uri).search_experiments(max_results=1)
            outcome.append(None)
        except Exception as err:  # mlflow raises many kinds for a store it cannot use
            outcome.append(_why_not(err, timeout))

    _allow_file_store()
    asking = threading.Thread(target=ask, name="etgl-mlflow-check", daemon=True)
    asking.start()
    asking.join(timeout + 2)  # a signal still ends the wait (the default handlers are in place)
    if not outcome:
        return f"no answer within {timeout:g} s (set ETGL_TRACKER_TIMEOUT to wait longer)"
    return outcome[0]


def _why_not(err: Exception, timeout: float) -> str:
    """What a failed request to the store says, in a few words (MLflow's message for a server
    runs to hundreds of characters of URL and urllib3 repr)."""
    text = " ".join(str(err).split())
    if "timed out" in text.lower() or "timeout" in type(err).__name__.lower():
        return f"no answer within {timeout:g} s (set ETGL_TRACKER_TIMEOUT to wait longer)"
    for cause in ("Connection refused", "Name or service not known", "No route to host"):
        if cause.lower() in text.lower():
            return f"{cause.lower()} ({type(err).__name__})"
    return f"{type(err).__name__}: {text[:200]}" + ("..." if len(text) > 200 else "")


@contextlib.contextmanager
def _quick_requests(timeout: float) -> Iterator[None]:
    """MLflow's HTTP requests without retries and at most ``timeout`` s each, where the user
    set neither (its defaults: 7 retries with backoff and 120 s, over two minutes for a
    server that is not there)."""
    wanted = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0", "MLFLOW_HTTP_REQUEST_TIMEOUT": f"{timeout:g}"}
    added = [key for key in wanted if key not in os.environ]
    os.environ.update({key: wanted[key] for key in added})
    try:
        yield
    finally:
        for key in added:
            os.environ.pop(key, None)


def _allow_file_store() -> None:
    # MLflow 3 refuses a file store unless asked; etgl's default store is a folder of the run.
    os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")


# --------------------------------------------------------------------------- tracking.json


def _saved_ids(run_dir: Path) -> tuple[dict[str, str], str | None]:
    """The trackers' saved run ids, and what is wrong with ``tracking.json`` if it is damaged
    (None when it is fine or not there yet)."""
    path = run_dir / TRACKING_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return {}, None
    except (OSError, ValueError) as err:
        return {}, f"it cannot be read ({type(err).__name__})"
    if not isinstance(data, dict):
        return {}, f"it holds {type(data).__name__}, not a table of run ids"
    ids = {k: v for k, v in data.items() if k in TRACKERS and isinstance(v, str) and v}
    bad = sorted(k for k in data if k in TRACKERS and k not in ids)
    return ids, (f"its {', '.join(bad)} id is not an id" if bad else None)


_SAVING = threading.Lock()  # the trackers' threads save their ids into one file


def _save_id(run_dir: Path, tracker: str, run_id: str) -> None:
    from etgl_cli.runfolder.files import atomic_write

    with _SAVING:
        ids = {**_saved_ids(run_dir)[0], tracker: run_id}
        atomic_write(run_dir / TRACKING_FILE, json.dumps(ids, indent=2) + "\n")


def _saved_id(run_dir: Path, tracker: str, resumed_at: int | None) -> str | None:
    """The tracker's saved run id; a resumed run without one says that a new tracked run
    starts (a damaged tracking.json says what is wrong with it)."""
    ids, damage = _saved_ids(run_dir)
    found = ids.get(tracker)
    if found is None and resumed_at is not None:
        why = f"{TRACKING_FILE} is damaged ({damage})" if damage else f"no {tracker} run id"
        why += "" if damage else f" is saved in {TRACKING_FILE}"
        warn(
            f"--track {tracker}: {why}, so the rest of this run, from {resumed_at:,} frames, "
            f"goes to a new {tracker} run (its id is saved in {TRACKING_FILE}); the run folder "
            "keeps every row."
        )
    return found


# --------------------------------------------------------------------------- the sinks


def flat_params(data: dict[str, Any]) -> dict[str, str]:
    """``{"algo": {"hidden": [128]}}`` -> ``{"algo.hidden": "[128]"}`` (trackers' params)."""
    from etgl_cli.config import flatten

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

    def __init__(
        self, run_dir: Path, config: dict[str, Any], resumed_at: int | None = None
    ) -> None:
        import wandb

        self.run_dir = run_dir
        mode = os.environ.get("WANDB_MODE") or (
            "online" if os.environ.get("WANDB_API_KEY") else "offline"
        )
        run_id = _saved_id(run_dir, "wandb", resumed_at) or uuid.uuid4().hex[:12]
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

    def __init__(
        self, run_dir: Path, config: dict[str, Any], resumed_at: int | None = None
    ) -> None:
        _allow_file_store()
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", f"{TIMEOUT_S:g}")
        from mlflow.tracking import MlflowClient

        self.run_dir = run_dir
        uri = os.environ.get("MLFLOW_TRACKING_URI") or (run_dir / "mlruns").resolve().as_uri()
        self.client = MlflowClient(tracking_uri=uri)
        run_id = _saved_id(run_dir, "mlflow", resumed_at)
        if run_id is not None and not self._continues(run_id, uri, resumed_at):
            run_id = None
        if run_id is None:
            run_id = self._new_run(config)
            _save_id(run_dir, "mlflow", run_id)
        self.run_id = run_id

    def _continues(self, run_id: str, uri: str, resumed_at: int | None) -> bool:
        """Mark the saved run running again; False (said why) if the store no longer has it
        (its mlruns/ deleted, or MLFLOW_TRACKING_URI names another store now)."""
        from mlflow.exceptions import MlflowException

        try:
            self.client.update_run(run_id, status="RUNNING")
        except MlflowException as err:
            if err.error_code != "RESOURCE_DOES_NOT_EXIST":
                raise
            at = f" from {resumed_at:,} frames" if resumed_at is not None else ""
            warn(
                f"--track mlflow: the run's MLflow run {run_id} is not in {cut_for_message(uri)} "
                f"(its store was deleted or moved), so the rest of this run{at} goes to a new "
                f"MLflow run (its id is saved in {TRACKING_FILE}); the run folder keeps every row."
            )
            return False
        return True

    def _new_run(self, config: dict[str, Any]) -> str:
        from mlflow.entities import Param

        name = os.environ.get("MLFLOW_EXPERIMENT_NAME", "etgl")
        found = self.client.get_experiment_by_name(name)
        experiment = found.experiment_id if found else self.client.create_experiment(name)
        run_id = self.client.create_run(experiment, run_name=self.run_dir.name).info.run_id
        params = [Param(k, v[:6000]) for k, v in flat_params(config).items()]
        for i in range(0, len(params), 100):  # MLflow takes at most 100 params a batch
            self.client.log_batch(run_id, params=params[i : i + 100])
        return str(run_id)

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
        from etgl_cli.runfolder.status import read_status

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


class TrackerThread:
    """A tracker started and fed on a thread of its own, its calls in order: the loop hands
    it rows and goes on. A tracker that fails (at its start or later) is one warning, and the
    rest of the run goes on without it; ``close`` waits at most ``CLOSE_S`` for it to finish."""

    def __init__(self, name: str, start: Callable[[], Any]) -> None:
        self.name = name
        self.calls: queue.SimpleQueue[tuple[str, dict[str, Any]] | None] = queue.SimpleQueue()
        self.failed = False
        self.thread = threading.Thread(
            target=self._work, args=(start,), name=f"etgl-{name}", daemon=True
        )
        self.thread.start()

    def _work(self, start: Callable[[], Any]) -> None:
        try:
            sink = start()
        except Exception as err:
            self._fail("could not start", err)
            return
        while (call := self.calls.get()) is not None:
            if self.failed:
                continue
            try:
                getattr(sink, call[0])(call[1])
            except Exception as err:
                self._fail("stopped taking the run's rows", err)
        with contextlib.suppress(Exception):  # what failed before fails here again
            sink.close()

    def _fail(self, what: str, err: Exception) -> None:
        self.failed = True
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        warn(
            f"--track {self.name}: the {self.name} run {what} ({type(err).__name__}: "
            f"{cut_for_message(first)}); the run goes on without {self.name}, and its folder "
            "keeps every row."
        )

    def on_episode(self, row: dict[str, Any]) -> None:
        if not self.failed:
            self.calls.put(("on_episode", dict(row)))

    def on_eval(self, row: dict[str, Any]) -> None:
        if not self.failed:
            self.calls.put(("on_eval", dict(row)))

    def close(self) -> None:
        self.calls.put(None)
        self.thread.join(CLOSE_S)
        if self.thread.is_alive():
            warn(
                f"--track {self.name}: the {self.name} run had not finished within "
                f"{CLOSE_S:g} s of the run's end, so it may lack the last rows; the run folder "
                "has them all."
            )


def tracker_sinks(
    names: list[str], run_dir: Path, config: dict[str, Any], resumed_at: int | None = None
) -> list[TrackerThread]:
    """A ``TrackerThread`` per tracker (``resumed_at``: the frames a resumed run goes on
    from, None for a new run)."""
    kinds = {"wandb": WandbSink, "mlflow": MlflowSink}
    return [
        TrackerThread(name, lambda kind=kinds[name]: kind(run_dir, config, resumed_at))
        for name in names
    ]
