"""The sweep engine: a plan of trials, written first, run on every core or on a Ray cluster.

A sweep folder is data before it is work (conventions 15; design.md section 9)::

    <out>/sweep.json         the plan: kind, command line, created, every trial's id, labels and
                             full config; written before any trial starts
    <out>/trials/<id>/       one ordinary run folder per trial (``etgl train --resume`` reads it)
    <out>/errors/<id>.txt    why a trial failed (its traceback); removed once it finishes
    <out>/.lock              one sweep process per folder at a time

Running the same plan again on the same folder does only what is missing: finished trials are
kept, interrupted ones resume from their checkpoints and failed ones rerun, all through the
trial's ``run_or_resume``. A different plan on an existing folder is refused (``UserError``,
naming the trials added, removed or changed) rather than mixed in.

Executors (``executors.py``; one trial per task, and a trial never depends on which process
ran it): ``workers=1`` in this process; ``workers=N`` (default one per core) a fresh local
process per trial, at most N at once; ``executor="ray"`` one Ray task per trial on a local Ray
instance or, with ``ray_address``, on an existing cluster, whose nodes must all see the sweep
folder (each trial writes its own run folder there, and the live view reads them). A trial
that raises, or whose process dies, is recorded ``failed`` and never stops the others.

Ctrl-C (SIGINT) or SIGTERM: every running trial checkpoints at its next episode boundary (a
second Ctrl-C stops them at once, keeping their last checkpoints), no new trial starts, and
the result says ``interrupted``: rerunning the same command resumes.

The live view (``sweep_progress.py``; ``rich.live.Live``, on a terminal) shows trials done /
running / failed / left, each running trial's frames and last eval success (its ``run.json``,
polled about once a second) and an ETA from the frames/s the sweep has made so far; without a
terminal, or with ``live=False``, it prints one line per finished trial. A trial's spec, folder
and outcome are ``sweep_trials.py``'s.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import re
import shlex
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from etgl_cli import numerics
from etgl_cli.errors import UserError
from etgl_cli.experiments.executors import NothingToRun, make_executor
from etgl_cli.experiments.jobs import Job, PopulationJob, Unit
from etgl_cli.experiments.sweep_progress import SweepProgress
from etgl_cli.experiments.sweep_trials import (
    SweepPlan,
    SweepResult,
    TrialOutcome,
    TrialSpec,
    outcome_from_folder,
    trial_dir,
)

if TYPE_CHECKING:
    from rich.console import Console

PLAN_FILE = "sweep.json"
RAY_LOG = "ray.log"  # what Ray itself prints, kept off the terminal
PLAN_FORMAT = 1
# Readable and filesystem-safe on every OS: method, budget, seed joined by '_' (see trial_id).
TRIAL_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+=-]{0,127}$")

Executor = Literal["local", "ray"]


@dataclass
class SweepOptions:
    """Where and how the trials run; not part of the plan (any executor resumes any sweep)."""

    workers: int | None = None  # None: one per core (local) or the cluster's CPUs (Ray)
    executor: Executor = "local"
    ray_address: str | None = None  # join this Ray cluster instead of starting a local one
    live: bool = True  # the live view (on a terminal); False: one line per finished trial
    population: int = 1  # a method's seeds packed this many to a process (one stacked update)
    device: str = "cpu"  # where a population's stacked update runs


# --------------------------------------------------------------------------- ids and folders


def trial_id(*parts: object) -> str:
    """A readable, filesystem-safe id: ``trial_id("et-greedy:env", "N20", "s0")`` ->
    ``et-greedy-env_N20_s0`` (characters other than letters, digits and ``.+=-`` become ``-``)."""
    cleaned = [re.sub(r"[^A-Za-z0-9.+=-]+", "-", str(part)).strip("-") for part in parts]
    return "_".join(c for c in cleaned if c)


def default_sweep_dir(name: str, trials: list[TrialSpec], root: Path = Path("runs")) -> Path:
    """``runs/<name>-<plan hash>``: the same command always lands in the same folder (so
    rerunning it resumes), and a changed plan in a new one."""
    digest = hashlib.sha256(_canonical([_trial_entry(t) for t in trials]).encode()).hexdigest()
    return root / f"{trial_id(name)}-{digest[:8]}"


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def _trial_entry(spec: TrialSpec) -> dict[str, Any]:
    try:
        labels = json.loads(json.dumps(spec.labels))
    except (TypeError, ValueError) as err:
        raise TypeError(f"trial {spec.id}: labels must be JSON data ({err})") from None
    return {"id": spec.id, "labels": labels, "config": spec.config.model_dump(mode="json")}


# --------------------------------------------------------------------------- the plan


def _check_trials(trials: list[TrialSpec]) -> None:
    if not trials:
        raise UserError("The sweep has no trials: nothing to run.")
    seen: set[str] = set()
    for spec in trials:
        if not TRIAL_ID.match(spec.id):
            raise UserError(
                f"Trial id '{spec.id}' cannot name a folder on every system: use up to 128 "
                "letters, digits and . _ + = - (starting with a letter or digit), e.g. "
                "method-a_N20_s0."
            )
        if spec.id in seen:
            raise UserError(
                f"Two trials of the sweep share the id '{spec.id}' (the same setting given "
                "twice?); each trial needs its own id and folder."
            )
        seen.add(spec.id)


def check_device_option(options: SweepOptions) -> None:
    """``--device`` beside the other sweep flags; one paragraph where it cannot apply."""
    from etgl_cli.population import check_device

    if options.population == 1:
        raise UserError(
            f"--device {options.device} places a population's stacked update, and "
            "--population 1 trains each trial alone, whose update stays on the CPU. Add "
            "--population K (K > 1), or leave --device out."
        )
    if options.executor == "ray":
        raise UserError(
            f"--device {options.device} with --executor ray is not offered yet: Ray would "
            "have to place each population on a node with a GPU. Use the local executor on "
            "a GPU machine, or leave --device out."
        )
    check_device(options.device)


def sweep_options(
    workers: int | None = None,
    executor: str | None = None,
    ray_address: str | None = None,
    no_live: bool = False,
    population: int = 1,
    device: str = "cpu",
) -> SweepOptions:
    """The sweep flags (``etgl_cli.options``) as ``SweepOptions``: ``--ray-address`` alone
    implies ``--executor ray``."""
    name = getattr(executor, "value", executor)  # an ExecutorChoice, or its name
    if name is None:
        name = "ray" if ray_address else "local"
    options = SweepOptions(
        workers=workers,
        executor=name,  # type: ignore[arg-type]  # run_sweep refuses anything else
        ray_address=ray_address,
        live=not no_live,
        population=population,
        device=device,
    )
    if device != "cpu":  # (a dry run's plan too)
        check_device_option(options)
    return options


def _check_options(options: SweepOptions) -> None:
    if options.executor not in ("local", "ray"):
        raise UserError(f"--executor '{options.executor}' is not an executor; use local or ray.")
    if options.workers is not None and options.workers < 1:
        raise UserError(f"--workers {options.workers}: give 1 or more (1 runs in-process).")
    if options.population < 1:
        raise UserError(
            f"--population {options.population}: give 1 (a process per trial) or more (that "
            "many seeds of a method trained as one population)."
        )
    if options.device != "cpu":
        check_device_option(options)
    if options.ray_address and options.executor != "ray":
        raise UserError(
            f"--ray-address {options.ray_address} joins a Ray cluster, but the executor is "
            f"'{options.executor}'; add --executor ray (or drop --ray-address)."
        )
    if options.executor == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise UserError(
                "--executor ray needs Ray, which is not installed: pip install -e '.[ray]' "
                "(or pip install 'ray>=2.9'), or use --executor local."
            )


def _plan_document(kind: str, trials: list[TrialSpec], command: list[str]) -> dict[str, Any]:
    from etgl_cli.runfolder.status import now_iso

    return {
        "format": PLAN_FORMAT,
        "kind": kind,
        "command": list(command),
        "created": now_iso(),
        "trials": [_trial_entry(t) for t in trials],
    }


def _read_plan_file(out: Path) -> dict[str, Any]:
    path = out / PLAN_FILE
    try:
        data = json.loads(path.read_text())
    except OSError as err:
        raise UserError(f"Cannot read the sweep plan '{path}': {err.strerror}.") from None
    except ValueError as err:
        raise UserError(
            f"'{path}' is not valid JSON ({err}); it was changed by hand, so the sweep cannot "
            "continue in this folder. Restore it or pick a new --out."
        ) from None
    if not isinstance(data, dict) or not isinstance(data.get("trials"), list):
        raise UserError(f"'{path}' is not an etgl sweep plan (no 'trials' list).")
    return data


def _normalised_config(data: Any) -> dict[str, Any] | str:
    """A saved config through today's RunConfig (so defaults added since compare equal), or
    why it no longer validates."""
    from etgl_cli.config import RunConfig

    try:
        return RunConfig.model_validate(data).model_dump(mode="json")
    except Exception as err:  # pydantic's error, or a strategy that is no longer installed
        return f"no longer validates ({str(err).splitlines()[0]})"


def _names(ids: list[str], limit: int = 5) -> str:
    more = f" and {len(ids) - limit} more" if len(ids) > limit else ""
    return ", ".join(ids[:limit]) + more


def plan_differences(saved: dict[str, Any], kind: str, trials: list[TrialSpec]) -> list[str]:
    """What separates a saved plan from this one (empty when they are the same plan)."""
    from etgl_cli.config import differences, differences_text

    problems = []
    if saved.get("kind") != kind:
        problems.append(f"it is a '{saved.get('kind')}' sweep, not '{kind}'")
    old = {t.get("id"): t for t in saved["trials"] if isinstance(t, dict)}
    new = {t.id: _trial_entry(t) for t in trials}
    added = [i for i in new if i not in old]
    removed = [str(i) for i in old if i not in new]
    if added:
        problems.append(f"trials added: {_names(added)}")
    if removed:
        problems.append(f"trials removed: {_names(removed)}")
    changed = []
    for ident, entry in new.items():
        if ident not in old:
            continue
        before = _normalised_config(old[ident].get("config"))
        if isinstance(before, str):
            changed.append(f"{ident} (its saved config {before})")
        elif settings := differences(before, entry["config"]):
            changed.append(f"{ident}: {differences_text(settings, 3)}")
        elif old[ident].get("labels") != entry["labels"]:
            changed.append(
                f"{ident}: labels (was {old[ident].get('labels')}, now {entry['labels']})"
            )
    if changed:  # last: its trials are apart by "; " too
        more = f"; and {len(changed) - 3} more trials" if len(changed) > 3 else ""
        problems.append(f"trials changed: {'; '.join(changed[:3])}{more}")
    return problems


def _check_out(out: Path, kind: str, trials: list[TrialSpec]) -> bool:
    """Refuse a folder that is not this sweep's; True when it already holds this plan."""
    from etgl_cli.runfolder.files import holds_run
    from etgl_cli.runfolder.lock import LOCK_FILE

    if out.exists() and not out.is_dir():
        raise UserError(f"--out '{out}' is a file; give a folder for the sweep (it is created).")
    if (out / PLAN_FILE).is_file():
        saved = _read_plan_file(out)
        problems = plan_differences(saved, kind, trials)
        if problems:
            command = shlex.join(saved.get("command") or []) or "(not recorded)"
            raise UserError(
                f"The sweep folder '{out}' holds a different plan: {'; '.join(problems)}. "
                "etgl never mixes two plans in one folder. Rerun the command that made it "
                f"({command}) to finish it, or pick a new --out for the new plan."
            )
        return True
    if holds_run(out):
        raise UserError(
            f"--out '{out}' holds a single run, not a sweep; pick a new folder for the sweep."
        )
    if out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):
        raise UserError(
            f"--out '{out}' is not empty and holds no {PLAN_FILE}, so it is not a sweep folder; "
            "pick a new or empty folder (etgl never writes among other files)."
        )
    return False


def _check_not_running(out: Path, trials: list[TrialSpec]) -> None:
    """A trial folder still locked (a sweep stopped a moment ago may still be checkpointing)."""
    from etgl_cli.runfolder.lock import lock_holder

    for spec in trials:
        holder = lock_holder(trial_dir(out, spec.id))
        if holder is not None:
            raise UserError(
                f"Trial {spec.id} of '{out}' is still being run by pid {holder['pid']} on "
                f"{holder['host']} (a sweep stopped a moment ago may still be checkpointing "
                "it); wait for it to end, then rerun the command."
            )


def load_sweep(out: Path) -> tuple[SweepPlan, list[TrialOutcome]]:
    """Read a sweep folder back: its plan and each trial's outcome as the folders say now."""
    from etgl_cli.config import RunConfig

    if not (out / PLAN_FILE).is_file():
        raise UserError(f"'{out}' holds no {PLAN_FILE}, so it is not an etgl sweep folder.")
    saved = _read_plan_file(out)
    specs = []
    for entry in saved["trials"]:
        config = _normalised_config(entry.get("config"))
        if isinstance(config, str):
            raise UserError(f"Trial {entry.get('id')} of '{out / PLAN_FILE}': its config {config}.")
        specs.append(
            TrialSpec(entry["id"], RunConfig.model_validate(config), entry.get("labels") or {})
        )
    plan = SweepPlan(
        kind=str(saved.get("kind")),
        command=list(saved.get("command") or []),
        created=str(saved.get("created")),
        trials=specs,
    )
    return plan, [outcome_from_folder(out, spec) for spec in specs]


# --------------------------------------------------------------------------- run_sweep


def run_sweep(
    kind: str,
    trials: list[TrialSpec],
    out: Path,
    options: SweepOptions,
    console: Console,
    *,
    command: list[str] | None = None,
) -> SweepResult:
    """Write the plan, run whatever it still needs, and return every trial's outcome.

    ``kind`` names the experiment (``"coverage"``); ``command`` is recorded in the plan
    (default ``sys.argv``). Every check happens before anything is written. A failing trial
    never stops the others; the caller prints ``print_failures`` and exits with
    ``result.exit_code`` (``report_outcome`` does both).
    """
    command = list(sys.argv if command is None else command)
    _check_trials(trials)
    for spec in trials:  # before the forkserver starts: its trials inherit this environment
        numerics.require(spec.config.numerics)
    _check_options(options)
    _check_populations(trials, options.population)
    existing = _check_out(out, kind, trials)
    if existing:
        _check_not_running(out, trials)
    progress = SweepProgress(kind, out, trials, console, options.live)
    todo = [
        Job(spec.id, spec.config.model_dump(mode="json"), str(trial_dir(out, spec.id).resolve()))
        for spec in trials
        if not progress.outcomes[spec.id].reused
    ]
    # Ray starts (or joins its cluster) before the plan is written: a wrong address writes
    # nothing. With nothing left to run, no executor starts at all.
    executor = (
        make_executor(options.workers, options.executor, options.ray_address, out / RAY_LOG)
        if todo
        else NothingToRun()
    )
    start = time.perf_counter()
    try:
        with _sweep_folder(out, kind, trials, existing, command):
            result = SweepResult(kind, out, [], command)
            progress.announce(len(todo), executor.describe())
            with progress.showing():
                result.stop_signal = executor.run(
                    pack_populations(todo, options.population, options.device), progress
                )
            result.outcomes = [progress.outcomes[spec.id] for spec in trials]
            result.wall_s = time.perf_counter() - start
            progress.farewell(result)
            return result
    finally:
        executor.close()


@contextlib.contextmanager
def _sweep_folder(
    out: Path, kind: str, trials: list[TrialSpec], existing: bool, command: list[str]
) -> Iterator[None]:
    """The sweep folder, made, locked and holding the plan, for as long as the sweep runs."""
    from etgl_cli.runfolder.files import atomic_write
    from etgl_cli.runfolder.lock import RunLock

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"Cannot create the sweep folder '{out}': {err.strerror}.") from None
    lock = RunLock(out, "sweep folder").acquire()
    try:
        # Again under the lock: another sweep may have written its plan since the check.
        if _check_out(out, kind, trials) != existing:
            raise UserError(
                f"Another etgl sweep wrote a plan into '{out}' while this one started; "
                "rerun the command to check the plan against it."
            )
        if not existing:
            document = _plan_document(kind, trials, command)
            atomic_write(out / PLAN_FILE, json.dumps(document, indent=2) + "\n")
        yield
    finally:
        lock.release()


def _check_populations(trials: list[TrialSpec], size: int) -> None:
    if size == 1:
        return
    from etgl_cli.population import check_stackable

    for spec in trials:
        check_stackable(
            spec.config,
            f"--population {size} trains each method's seeds as a population",
            f"Trial {spec.id} cannot; use --population 1.",
        )


def pack_populations(jobs: list[Job], size: int, device: str = "cpu") -> list[Unit]:
    """The jobs whose configs differ only in the seed, packed into populations of up to
    ``size`` members in plan order (a lone one stays a single trial, but with a ``device``
    other than the CPU: a population of one, so its update runs there too)."""
    from etgl_cli.config import population_key

    if size == 1:
        return list(jobs)
    groups: dict[str, list[Job]] = {}
    for job in jobs:
        groups.setdefault(population_key(job.config), []).append(job)
    units: list[Unit] = []
    for members in groups.values():
        for start in range(0, len(members), size):
            chunk = members[start : start + size]
            alone = len(chunk) == 1 and device == "cpu"
            units.append(chunk[0] if alone else PopulationJob(chunk, device))
    return units
