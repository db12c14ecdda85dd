"""Reading runs: what run folders and sweep folders hold, for report, plot and evaluate.

Each run is read from its own files alone: ``config.toml`` (or the sweep plan's config),
``run.json`` (status) and ``metrics.csv`` (``eval_success`` and ``coverage`` at every
evaluation); every damaged file is named in the run's ``problems``, never dropped silently.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from etgl_cli.errors import UserError
from etgl_cli.wording import plural

if TYPE_CHECKING:
    from collections.abc import Mapping

    from etgl_cli.config import RunConfig
    from etgl_cli.experiments.stats import Backend


UNRECORDED = "unrecorded"
LABEL_KEYS_NOT_METHOD = {"seed", "protocol", "study"}

# --------------------------------------------------------------------------- reading runs


@dataclass(frozen=True)
class Evaluation:
    frames: int
    success: float | None
    coverage: float | None
    tree_steps: int = 0  # env steps real-time trees walked beyond the frames (not stored)

    def at_axis(self, axis: str) -> int:
        """Where the evaluation lies on an x-axis: ``frames`` (stored steps, the thesis's) or
        ``env-steps`` (every step the env took: frames + tree steps)."""
        return self.frames + self.tree_steps if axis == "env-steps" else self.frames


@dataclass
class RunRecord:
    """One run as its folder says now."""

    run_dir: Path
    env: str
    method: str
    seed: int
    protocol: str
    status: str  # finished, interrupted, failed, running, pending
    config: RunConfig
    evals: list[Evaluation] = field(default_factory=list)
    sweep: Path | None = None
    command: str | None = None  # the sweep's command line, as recorded in sweep.json
    problems: list[str] = field(default_factory=list)  # damaged files, each named

    @property
    def planned_frames(self) -> int:
        return self.config.schedule.frames

    @property
    def eval_every(self) -> int:
        return self.config.schedule.eval_every

    @property
    def frames_done(self) -> int:
        return self.evals[-1].frames if self.evals else 0

    @property
    def finished(self) -> bool:
        return self.status == "finished" and bool(self.evals)

    def successes(self) -> list[float]:
        return [e.success for e in self.evals if e.success is not None]

    def coverages(self) -> list[float]:
        return [e.coverage for e in self.evals if e.coverage is not None]

    def at(self, x: int, axis: str = "frames") -> Evaluation | None:
        """The first evaluation at or after ``x`` on ``axis`` (frames, or env-steps: frames +
        tree steps), with a success value."""
        for e in self.evals:
            if e.at_axis(axis) >= x and e.success is not None:
                return e
        return None

    @property
    def missing_evaluations(self) -> int:
        """Evaluations its episodes called for up to its last one (``evaluations_due``: one at
        each boundary that reached the next multiple of eval_every) that metrics.csv lacks."""
        from etgl_cli.trial_state import evaluations_due

        ends = [f for f in episode_ends(self.run_dir / "episodes.csv") if f <= self.frames_done]
        if ends:
            expected = evaluations_due(ends, self.eval_every)
        else:  # no episodes.csv: one per eval_every frames
            expected = self.frames_done // self.eval_every
        return max(0, expected - len(self.successes()))


def episode_ends(episodes_csv: Path) -> list[int]:
    """The frames at which each episode of an ``episodes.csv`` ended ([] if unreadable)."""
    try:
        with episodes_csv.open(newline="") as f:
            return [int(row["frames"]) for row in csv.DictReader(f)]
    except (OSError, UnicodeDecodeError, KeyError, TypeError, ValueError, csv.Error):
        return []


def _number(text: Any) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def read_evaluations(metrics_csv: Path, problems: list[str] | None = None) -> list[Evaluation]:
    """Every evaluation row of a ``metrics.csv``. A half-written last line (a kill mid-write)
    and rows that are not evaluations are skipped, and said in ``problems`` when given."""
    if not metrics_csv.is_file():
        return []
    out = []
    try:
        text = metrics_csv.read_text()
    except (OSError, UnicodeDecodeError) as err:
        if problems is not None:
            problems.append(f"{metrics_csv} cannot be read ({err})")
        return []
    if text and not text.endswith("\n"):  # a row cut by a kill mid-write: not an evaluation
        text = text[: text.rfind("\n") + 1]
        if problems is not None:
            problems.append(f"{metrics_csv}: its last line is cut short (skipped)")
    junk = 0
    with io.StringIO(text, newline="") as handle:
        for row in csv.DictReader(handle):
            frames = _number(row.get("frames"))
            success = _number(row.get("eval_success"))
            unreadable = success is None and (row.get("eval_success") or "").strip() != ""
            if frames is None or frames != int(frames) or unreadable:
                junk += 1
                continue
            tree_steps = _number(row.get("tree_steps")) or 0.0
            out.append(
                Evaluation(int(frames), success, _number(row.get("coverage")), int(tree_steps))
            )
    if junk and problems is not None:
        problems.append(f"{metrics_csv}: skipped {plural(junk, 'row')} (not evaluations)")
    return out


def _checked_status(folder: Path, status: str, evals: list[Evaluation], problems: list[str]) -> str:
    """A finished run whose metrics.csv stops short of its summary is not shown as finished."""
    if status != "finished":
        return status
    try:
        total = int(json.loads((folder / "summary.json").read_text())["frames"])
    except (OSError, ValueError, KeyError, TypeError):
        problems.append(f"{folder / 'summary.json'} is missing or not etgl's summary")
        return "interrupted"
    if not evals or evals[-1].frames != total:
        last = f"{evals[-1].frames:,} frames" if evals else "no evaluation"
        problems.append(
            f"{folder / 'metrics.csv'} ends at {last} but the run finished at {total:,} "
            "frames: it was cut or changed, so the run is shown as interrupted"
        )
        return "interrupted"
    return status


def _option_text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return "[" + ",".join(_option_text(v) for v in value) + "]"
    return str(value)


def strategy_label(section: str, options: Mapping[str, Any]) -> str:
    """``et-greedy:env``: a strategy's name, with the value of the option that names its
    variant where the strategy declares one (``protocols.HasVariants``)."""
    from etgl_cli import registry
    from etgl_cli.config import SECTIONS
    from etgl_cli.protocols import HasVariants

    name = str(options.get("name"))
    try:
        strategy = registry.get(SECTIONS[section], name).obj
    except (KeyError, UserError):
        return name
    key = strategy.variant_option if isinstance(strategy, HasVariants) else None
    return f"{name}:{options[key]}" if key in options else name


def _differences(config: RunConfig, base: RunConfig) -> list[str]:
    """What ``config`` sets apart from ``base``: switched strategies, then options."""
    from etgl_cli.config import flatten
    from etgl_cli.config.identity import METHOD_APART_FROM

    changed = []
    for section in ("algo", "explorer", "buffer", "returns", "relabel"):
        mine, theirs = getattr(config, section), getattr(base, section)
        label = strategy_label(section, mine)
        if label != strategy_label(section, theirs):  # another strategy, or another variant
            changed.append(f"{section}={label}")
            continue
        ours, preset = flatten({section: mine}), flatten({section: theirs})
        changed += [
            f"{key}={_option_text(value)}"
            for key, value in ours.items()
            if key in preset and preset[key] != value
        ]
    # Runs that differ only in their length and how they are recorded are the same method
    # (the report notes different lengths and eval grids).
    ours = flatten({"schedule": config.schedule.model_dump()})
    preset = flatten({"schedule": base.schedule.model_dump()})
    changed += [
        f"{key}={_option_text(value)}"
        for key, value in ours.items()
        if key not in METHOD_APART_FROM and preset.get(key) != value
    ]
    return changed


def run_method(config: RunConfig) -> str:
    """A lone run's method: its preset, with the strategies it switched from the preset's and
    the options it set (``etgl-model[buffer.beta_retention=reservoir]``), so that runs set
    apart by ``--set`` are never pooled under one label. It is read against the preset value
    set (``preset_values``) it is closest to, so a run of the thesis text's values made before
    value sets were recorded reads ``etgl-model[preset_values=thesis-text]`` too."""
    from etgl_cli import config as cfg
    from etgl_cli import registry

    flags = {"env": config.env}
    try:
        default = cfg.resolve(file_data={"preset": config.preset}, flag_data=flags)
        offered = registry.get("presets", config.preset).obj()
    except UserError:
        return config.preset
    value_sets: tuple[str | None, ...] = cfg.preset_value_sets(offered) or (None,)
    recorded = config.preset_values or value_sets[0]
    candidates: list[tuple[int, int, list[str]]] = []
    for rank, value_set in enumerate(value_sets):
        base = default
        if value_set is not None and value_set != default.preset_values:
            base = cfg.resolve(
                file_data={"preset": config.preset, "preset_values": value_set}, flag_data=flags
            )
        changed = _differences(config, base)
        if value_set != default.preset_values:
            changed.insert(0, f"preset_values={value_set}")
        # Fewest differences wins; on a tie the recorded value set, then the preset's order.
        candidates.append((len(changed), 0 if value_set == recorded else 1 + rank, changed))
    changed = min(candidates, key=lambda c: (c[0], c[1]))[2]
    return f"{config.preset}[{','.join(changed)}]" if changed else config.preset


def _sweep_method(labels: dict[str, Any], ident: str) -> str:
    """A trial's ``method`` label; else its other labels (``et-greedy:env budget=5``)."""
    if "method" in labels:
        return str(labels["method"])
    parts = [(k, v) for k, v in labels.items() if k not in LABEL_KEYS_NOT_METHOD]
    if not parts:
        return ident
    return " ".join([str(parts[0][1]), *(f"{k}={v}" for k, v in parts[1:])])


def _read_sweep(folder: Path) -> list[RunRecord]:
    from etgl_cli.experiments.sweep import load_sweep
    from etgl_cli.runfolder.run_config import load_run_config

    plan, outcomes = load_sweep(folder)
    command = shlex.join(plan.command) if plan.command else None
    records = []
    for spec, outcome in zip(plan.trials, outcomes, strict=True):
        labels = spec.labels or {}
        config = spec.config
        if (Path(outcome.run_dir) / "config.toml").is_file():
            # The trial's own config: an extended run (--resume --frames) says its new length.
            with contextlib.suppress(UserError):
                config = load_run_config(Path(outcome.run_dir))
        problems: list[str] = []
        evals = read_evaluations(Path(outcome.run_dir) / "metrics.csv", problems)
        status = _checked_status(Path(outcome.run_dir), outcome.status, evals, problems)
        records.append(
            RunRecord(
                run_dir=Path(outcome.run_dir),
                env=str(config.env["name"]),
                method=_sweep_method(labels, spec.id),
                seed=int(labels.get("seed", config.seed)),
                protocol=str(labels.get("protocol", UNRECORDED)),
                status=status,
                config=config,
                evals=evals,
                sweep=folder,
                command=command,
                problems=problems,
            )
        )
    return records


def _read_run(folder: Path) -> RunRecord:
    from etgl_cli.runfolder.run_config import load_run_config
    from etgl_cli.runfolder.status import inspect_run

    config = load_run_config(folder)
    problems: list[str] = []
    found = inspect_run(folder)
    recorded = found.recorded
    metrics_problems: list[str] = []
    evals = read_evaluations(folder / "metrics.csv", metrics_problems)
    if recorded is None and (folder / "run.json").exists():
        # Said as it is listed: a run with evaluations ran, whatever its status file says.
        shown = (
            f"the run is shown as interrupted at its last evaluation ({evals[-1].frames:,} frames)"
            if evals
            else "the run is shown as pending (metrics.csv has no evaluation)"
        )
        problems.append(
            f"{folder / 'run.json'} is not readable JSON, so its status is unknown; {shown}"
        )
    problems += metrics_problems
    status = recorded or "pending"
    if status == "finished" and not (folder / "summary.json").is_file():
        status = "interrupted"
    # "running" with nobody holding the folder's lock: its process died (a kill, a reboot)
    # without writing its end, as a sweep reads its trials.
    if status == "running" and found.holder is None:
        status = "interrupted"
    if recorded is None and problems and evals:  # it ran, whatever its status file says
        status = "interrupted"
    return RunRecord(
        run_dir=folder,
        env=str(config.env["name"]),
        method=run_method(config),
        seed=config.seed,
        protocol=UNRECORDED,
        status=_checked_status(folder, status, evals, problems),
        config=config,
        evals=evals,
        problems=problems,
    )


def folder_kind(folder: Path) -> str | None:
    """ "sweep" (it holds sweep.json), "run" (run files), or None (neither: maybe a folder
    of runs)."""
    from etgl_cli.experiments.sweep import PLAN_FILE
    from etgl_cli.runfolder.files import holds_run

    if (folder / PLAN_FILE).is_file():
        return "sweep"
    if holds_run(folder):
        return "run"
    return None


def _children(folder: Path) -> list[tuple[Path, str]]:
    found = []
    for child in sorted(p for p in folder.iterdir() if p.is_dir()):
        kind = folder_kind(child)
        if kind is not None:
            found.append((child, kind))
    return found


def check_inputs(dirs: list[Path]) -> list[tuple[Path, str]]:
    """Each input as (folder, "sweep" | "run"); a missing folder or one holding no runs is a
    ``UserError``."""
    if not dirs:
        raise UserError("Give one or more run or sweep folders (e.g. runs/compare-umaze-1a2b3c4d).")
    found: list[tuple[Path, str]] = []
    for folder in dirs:
        if not folder.exists():
            raise UserError(f"'{folder}' does not exist; give a run folder or a sweep folder.")
        if not folder.is_dir():
            raise UserError(f"'{folder}' is a file; give a run folder or a sweep folder.")
        kind = folder_kind(folder)
        if kind is not None:
            found.append((folder, kind))
            continue
        inside = _children(folder)
        if not inside:
            raise UserError(
                f"'{folder}' holds no etgl runs: no sweep.json, no run files (config.toml, "
                "metrics.csv...) and no run or sweep folder inside it. Give the folder a run or "
                "a sweep was written to."
            )
        found += inside
    return found


def collect_runs(dirs: list[Path]) -> list[RunRecord]:
    """Every run under ``dirs`` (each read once, even if given twice)."""
    records: list[RunRecord] = []
    seen: set[Path] = set()
    for folder, kind in check_inputs(dirs):
        batch = _read_sweep(folder) if kind == "sweep" else [_read_run(folder)]
        for record in batch:
            key = record.run_dir.resolve()
            if key not in seen:
                seen.add(key)
                records.append(record)
    return records


def output_folder(dirs: list[Path], out: Path | None, command: str) -> Path:
    """``--out``, or the one folder given when it is a sweep folder or a folder of runs."""
    from etgl_cli.output_paths import check_output_folder

    if out is not None:
        return check_output_folder(out, "--out")
    if len(dirs) == 1 and folder_kind(dirs[0]) != "run":
        return check_output_folder(dirs[0], "The folder given")
    raise UserError(
        f"etgl {command} writes its files into the folder given when that is one sweep folder "
        "(or a folder of runs); for run folders or several folders, say where with --out DIR."
    )


def warn_damaged(runs: list[RunRecord]) -> None:
    """Each damaged file on stderr, by name (the report's notes say it too)."""
    from rich.console import Console

    err = Console(stderr=True)
    for run in runs:
        for problem in run.problems:
            err.print(f"warning: {problem}", highlight=False, markup=False, soft_wrap=True)


def parse_backend(text: str | None) -> Backend | None:
    from etgl_cli.experiments.stats import _rliable

    if text is None:
        return None
    if text not in ("rliable", "numpy"):
        raise UserError(f"--backend '{text}' is not a statistics backend; use rliable or numpy.")
    if text == "rliable" and _rliable()[0] is None:
        raise UserError(f"--backend rliable: {_rliable()[2]}; or use --backend numpy.")
    return text  # type: ignore[return-value]
