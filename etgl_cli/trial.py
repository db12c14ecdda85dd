"""One trial, one resumable object: ``Trial.start(...)`` or ``Trial.from_checkpoint(...)``, then
``run()`` (design.md section 1).

``etgl train``, ``--resume`` and the sweep executors all go through ``run_or_resume``: nothing a
trial needs lives outside its config and its run folder. ``run()`` reads as the thesis's loop:
Algorithm 2 (act until success or the time limit) then Algorithm 3 (store the episode, then C
updates), an evaluation every ``eval_every`` frames and a checkpoint every ``checkpoint_every``
frames, both at episode boundaries. Only this module steps the real environment.

A checkpoint holds every component's state, the loop's counters and how many CSV rows were
written, so a run killed at any moment and resumed from it gives the same numbers as a run never
stopped (every column but ``fps`` and ``wall_s``).
"""

from __future__ import annotations

import json
import math
import shutil
import signal
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch

from etgl_cli import numerics
from etgl_cli.build import Components, build_components
from etgl_cli.checkpoints import CHECKPOINT, has_checkpoint, load_checkpoint, write_checkpoint
from etgl_cli.config import RunConfig, dump_for_file
from etgl_cli.coverage import VisitGrid, effective_threshold
from etgl_cli.errors import UserError
from etgl_cli.protocols import Transition
from etgl_cli.records import EPISODE_COLUMNS, METRIC_COLUMNS, CsvSink, Sink, TensorBoardSink
from etgl_cli.rundir import (
    RUN_FILES,
    RunLock,
    RunStatus,
    atomic_write,
    atomic_write_with,
    check_new_run_dir,
    create_run_dir,
    holds_run,
    lock_holder,
    read_status,
    remove_stale_temporaries,
)
from etgl_cli.seeding import component_seed
from etgl_cli.storage import EpisodeBuilder

__all__ = [
    "Trial",
    "TrialFailed",
    "TrialInterrupted",
    "TrialResult",
    "check_run_dir",
    "default_run_dir",
    "read_status",
    "restart_trial",
    "restore_checkpoint",
    "run_or_resume",
    "run_trial",
]


class TrialFailed(Exception):
    """The trial stopped at run time (a non-finite loss, a full disk...): ``run.json`` says
    ``failed`` with this message, and the last good checkpoint is kept."""


class NonFiniteError(Exception):
    """A loss or a network parameter became NaN or inf (turned into ``TrialFailed``)."""


class TrialInterrupted(Exception):
    """SIGINT or SIGTERM: the trial checkpointed (unless a second signal stopped it at once)
    and marked itself ``interrupted``; ``exit_code`` is 130 or 143."""

    def __init__(self, signum: int, run_dir: Path, frames: int, checkpointed: bool) -> None:
        self.signum, self.run_dir, self.frames, self.checkpointed = (
            signum,
            run_dir,
            frames,
            checkpointed,
        )
        self.exit_code = 128 + signum
        where = f"at {frames:,} frames" if checkpointed else "at once, from its last checkpoint"
        super().__init__(
            f"interrupted ({signal.Signals(signum).name}); resume {where} with: "
            f"etgl train --resume {run_dir}"
        )


@dataclass
class TrialResult:
    run_dir: Path
    frames: int
    episodes: int
    final_success: float
    best_success: float
    final_return: float
    tree_steps: int
    updates: int
    wall_s: float
    fps: float
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k not in ("run_dir", "extra")}
        out["run_dir"] = str(self.run_dir)
        out.update(self.extra)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrialResult:
        known = {f for f in cls.__dataclass_fields__ if f not in ("run_dir", "extra")}
        return cls(
            run_dir=Path(data["run_dir"]),
            **{k: data[k] for k in known},
            extra={k: v for k, v in data.items() if k not in known and k != "run_dir"},
        )


@dataclass
class LoopState:
    """The loop's counters: with the components' states, all a continuation needs."""

    frames: int = 0
    episodes: int = 0
    tree_steps: int = 0
    updates: int = 0
    next_eval: int = 0
    next_checkpoint: int = 0
    update_credit: float = 0.0  # updates earned by stored frames, not yet run
    last_eval_frames: int = -1
    evals: list[tuple[float, float]] = field(default_factory=list)
    loss_sums: dict[str, Any] = field(default_factory=dict)  # tensors: no sync per update
    loss_count: int = 0
    wall_s: float = 0.0  # wall time of the sessions before this one
    coverage_threshold: float | None = None  # K, fixed at the start (envs with coverage)
    csv_rows: dict[str, int] = field(default_factory=dict)


def default_run_dir(config: RunConfig, root: Path = Path("runs")) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    env = config.env["name"].replace(":", "-").replace("/", "-")
    return root / f"{env}-{config.preset}-s{config.seed}-{stamp}"


check_run_dir = check_new_run_dir


def evaluate(
    comps: Components, episodes: int, seed: int | None, actor: str = "online"
) -> tuple[float, float]:
    """Success rate and mean return of the deterministic policy on the evaluation env
    (``actor``: the online actor, or the target one: ``schedule.eval_actor``)."""
    env = comps.eval_env
    policy = comps.algo.target_policy() if actor == "target" else comps.algo.policy()
    successes = 0
    total_return = 0.0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed if i == 0 else None)
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total_return += float(reward)
            if terminated or truncated:
                successes += bool(info.get("is_success", terminated))
                break
    return successes / episodes, total_return / episodes


class Trial:
    """One agent trained from ``config`` into ``run_dir``; build with ``start`` or
    ``from_checkpoint``, then ``run()``."""

    def __init__(
        self,
        config: RunConfig,
        run_dir: Path,
        comps: Components,
        state: LoopState,
        status: RunStatus,
        lock: RunLock,
        sinks: Sequence[Sink],
        resume_rows: dict[str, int] | None,
    ) -> None:
        self.config, self.run_dir, self.comps, self.state = config, run_dir, comps, state
        self.status, self.lock = status, lock
        ctx = comps.ctx
        self.explorer_keys = sorted(comps.explorer.stats())
        # Coverage (thesis 5.3): visits of real stored steps, on envs with a coverage spec.
        self.visits: VisitGrid | None = None
        coverage_columns: list[str] = []
        if ctx.coverage is not None:
            self.visits = VisitGrid(ctx.coverage)
            # Fixed when the run starts: extending a run must not move K mid-curve.
            if state.coverage_threshold is None:
                state.coverage_threshold = effective_threshold(config, ctx.env_name)
            self.coverage_threshold = state.coverage_threshold
            coverage_columns = ["coverage"]
        self.csv = CsvSink(
            run_dir,
            [*EPISODE_COLUMNS, *self.explorer_keys],
            [*METRIC_COLUMNS, *coverage_columns, *self.explorer_keys],
            resume_rows=resume_rows,
        )
        self.checkpoint_frames = state.frames if resume_rows is not None else None
        self.sinks: list[Sink] = [self.csv, *sinks]
        if config.tensorboard:
            self.sinks.append(TensorBoardSink(run_dir, self.checkpoint_frames))
        self.builder = EpisodeBuilder(ctx.obs_dim, ctx.goal_dim, ctx.act_dim, ctx.horizon)
        self.env_seed = component_seed(config.seed, "env")
        self.eval_seed = component_seed(config.seed, "eval_env")
        self._signal: int | None = None
        self.passed_over: list[str] = []  # damaged checkpoints a resume skipped (said why)

    # ----------------------------------------------------------------- construction

    @classmethod
    def start(
        cls,
        config: RunConfig,
        run_dir: Path,
        sinks: Sequence[Sink] = (),
        *,
        unique: bool = False,
        lock: RunLock | None = None,
    ) -> Trial:
        """A fresh trial. Every check (names, values, capabilities, the folder) happens before
        anything is written, so a mistake never leaves a half-made run folder behind.
        ``lock``: the folder's lock, already held (a restart in place)."""
        numerics.require(config.numerics)
        torch.set_num_threads(config.torch_threads)
        if not unique:
            check_new_run_dir(run_dir)
        comps = build_components(config)
        if config.tensorboard:
            TensorBoardSink.check_available()
        run_dir = create_run_dir(run_dir, unique=unique)
        lock = lock or RunLock(run_dir).acquire()
        try:
            atomic_write(run_dir / "config.toml", dump_for_file(config))
            status = RunStatus(run_dir, config.schedule.frames)
            status.data["machine"] = numerics.machine()
            status.update("running")
            state = LoopState(
                next_eval=config.schedule.eval_every,
                next_checkpoint=config.schedule.checkpoint_every,
            )
            return cls(config, run_dir, comps, state, status, lock, sinks, resume_rows=None)
        except BaseException:
            lock.release()
            raise

    @classmethod
    def from_checkpoint(
        cls, run_dir: Path, sinks: Sequence[Sink] = (), frames: int | None = None
    ) -> Trial:
        """Continue the run in ``run_dir`` from its last checkpoint (``frames``: a new total)."""
        config = load_run_config(run_dir)
        numerics.require(config.numerics)
        lock = RunLock(run_dir).acquire()
        try:
            remove_stale_temporaries(run_dir)
            loaded = load_checkpoint(run_dir)
            saved = loaded.state
            _check_unchanged(run_dir, config, saved.get("config"))
            state = LoopState(**saved["loop"])
            if frames is not None:
                if frames <= state.frames:
                    raise UserError(
                        f"--frames {frames:,} is not above the {state.frames:,} frames the "
                        f"checkpoint in '{run_dir}' already has; give a larger total."
                    )
                config = _with_frames(config, frames)
                atomic_write(run_dir / "config.toml", dump_for_file(config))
            torch.set_num_threads(config.torch_threads)
            comps = build_components(config)
            restore_checkpoint(comps, saved)
            previous = read_status(run_dir) or {}
            status = RunStatus(run_dir, config.schedule.frames, started=previous.get("started"))
            status.data["resumed"] = previous.get("resumed", 0) + 1
            status.data["machine"] = numerics.machine()  # this session's: it may be another
            status.data["resumed_from"] = loaded.name
            if loaded.passed_over:
                status.data["passed_over"] = loaded.passed_over
            status.update("running", frames=state.frames)
            trial = cls(
                config, run_dir, comps, state, status, lock, sinks, resume_rows=state.csv_rows
            )
            trial.passed_over = loaded.passed_over
            if trial.visits is not None:
                if "visits" in saved:
                    trial.visits.load_state_dict(saved["visits"])
                else:  # a checkpoint from before coverage: leave the column blank, not wrong
                    trial.visits = None
            return trial
        except BaseException:
            lock.release()
            raise

    # ----------------------------------------------------------------- the loop

    def run(self, stop_at: int | None = None) -> TrialResult:
        """Train to ``schedule.frames``; checkpoints on the way and at the end.

        ``stop_at``: pause at the first episode boundary at or past this many frames instead
        (checkpointed, ``interrupted``; ``--resume`` continues it): the part run is exactly
        that part of the whole schedule, and so is its continuation.
        """
        s, schedule = self.state, self.config.schedule
        end = schedule.frames if stop_at is None else min(stop_at, schedule.frames)
        self._session_start, self._wall_before = time.perf_counter(), s.wall_s
        try:
            with self._signals():
                while s.frames < end:
                    length = self.run_episode()  # Algorithm 2
                    self.update_phase(length)  # Algorithm 3
                    if s.frames >= s.next_eval:  # one evaluation per boundary, however long
                        self.record_eval()  # the episode was against eval_every
                        while s.next_eval <= s.frames:
                            s.next_eval += schedule.eval_every
                    if self._signal is not None:
                        raise self._interrupted(checkpoint=True)
                    if s.frames >= s.next_checkpoint:
                        while s.next_checkpoint <= s.frames:  # saved: the next one to take
                            s.next_checkpoint += schedule.checkpoint_every
                        self.checkpoint()
                if s.frames < schedule.frames:  # paused at stop_at: no extra evaluation, so
                    if not s.evals:  # (unless none was due yet: a result needs one)
                        self.record_eval()
                    self.checkpoint()  # the continuation equals the whole run
                    self.status.update("interrupted", frames=s.frames)
                    return self.result()
                if s.last_eval_frames != s.frames:
                    self.record_eval()
                self.checkpoint()
                result = self.result()
                atomic_write(self.run_dir / "summary.json", json.dumps(result.as_dict(), indent=2))
                self.status.update("finished", frames=s.frames)
                return result
        except TrialInterrupted:
            raise
        except KeyboardInterrupt:  # a second Ctrl-C: stop at once, keep the last checkpoint
            raise self._interrupted(checkpoint=False) from None
        except NonFiniteError as err:
            self.status.try_update("failed", error=str(err))
            raise TrialFailed(str(err)) from None
        except OSError as err:
            message = (
                f"Writing to the run folder '{self.run_dir}' failed: {err.strerror or err} "
                f"({getattr(err, 'filename', None) or 'a run file'}). {self._kept()}"
            )
            self.status.try_update("failed", error=message)
            raise TrialFailed(message) from None
        except BaseException as err:
            self.status.try_update("failed", error=f"{type(err).__name__}: {err}")
            raise
        finally:
            for sink in self.sinks:
                with suppress(OSError):
                    sink.close()
            self.lock.release()

    def run_episode(self) -> int:
        """Algorithm 2: act until success or the time limit; store the episode. Returns its
        stored length (the frames it added)."""
        comps, s, builder = self.comps, self.state, self.builder
        env, explorer, algo = comps.env, comps.explorer, comps.algo
        schedule = self.config.schedule
        obs, info = env.reset(seed=self.env_seed if s.episodes == 0 else None)
        explorer.begin_episode(obs)
        builder.reset()
        policy = algo.policy()
        behaviour = getattr(algo, "behaviour_policy", algo.policy)()
        episode_return = 0.0
        while True:
            if s.frames < schedule.warmup and schedule.warmup_acting == "actor":
                action, stored, exploratory = policy(obs), True, False
            else:
                choice = explorer.act(obs, behaviour)
                action, stored, exploratory = choice.action, choice.stored, choice.exploratory
            next_obs, reward, terminated, truncated, info = env.step(action)
            # A traversal step that reaches the goal is stored: success must reach the buffer.
            stored = stored or terminated
            if stored:
                builder.append(obs, action, reward, next_obs, terminated, exploratory)
                s.frames += 1
                episode_return += float(reward)
            else:
                s.tree_steps += 1
                builder.cut()  # no return window may run across an unstored step
            explorer.observe(
                Transition(obs, action, float(reward), next_obs, terminated, truncated), stored
            )
            if terminated or truncated:
                break
            obs = next_obs
        success = bool(info.get("is_success", terminated))
        s.episodes += 1
        length = builder.length
        if length:
            episode = builder.finish(truncated=not terminated, success=success)
            if self.visits is not None:
                self.visits.add_batch(episode.next_achieved)
            comps.buffer.add_episode(episode)
        final = next_obs["achieved_goal"]
        row = {
            "episode": s.episodes,
            "frames": s.frames,
            "return": episode_return,
            "length": builder.length,
            "success": int(success),
            "final_x": float(final[0]),
            "final_y": float(final[1]) if len(final) > 1 else "",
            **explorer.stats(),
        }
        for sink in self.sinks:
            sink.on_episode(row)
        return length

    def update_phase(self, episode_length: int) -> None:
        """Algorithm 3: C updates after an episode of ``episode_length`` stored frames, once
        warm-up is over."""
        comps, s, schedule = self.comps, self.state, self.config.schedule
        buffer = comps.buffer
        count = 0
        if s.frames >= schedule.warmup and len(buffer):
            if schedule.update_every is not None:
                s.update_credit += episode_length / schedule.update_every
                count = int(s.update_credit)
                s.update_credit -= count
            elif schedule.update_scale == "frames":
                s.update_credit += schedule.updates_per_episode * episode_length / comps.ctx.horizon
                count = int(s.update_credit)
                s.update_credit -= count
            else:
                count = schedule.updates_per_episode
        if not count:
            return
        progress = min(s.frames / schedule.frames, 1.0)
        for sample in buffer.sample_batches(count, schedule.batch_size, progress):
            sample = comps.relabel.relabel(sample)
            stats = comps.algo.update(comps.returns.targets(sample))
            buffer.feedback(sample, stats.get("td_error"))
            for key in ("critic_loss", "actor_loss"):
                if key in stats:
                    s.loss_sums[key] = s.loss_sums.get(key, 0.0) + stats[key]
            s.loss_count += 1
            s.updates += 1
        comps.algo.sync_inference()
        self._check_losses()

    def record_eval(self) -> None:
        comps, s, schedule = self.comps, self.state, self.config.schedule
        success, mean_return = evaluate(
            comps,
            schedule.eval_episodes,
            self.eval_seed if not s.evals else None,
            schedule.eval_actor,
        )
        s.evals.append((success, mean_return))
        wall = self.wall_s()
        losses = (
            {k: float(v) / s.loss_count for k, v in s.loss_sums.items()} if s.loss_count else {}
        )
        row = {
            "frames": s.frames,
            "episodes": s.episodes,
            "eval_success": success,
            "eval_return": mean_return,
            "critic_loss": losses.get("critic_loss", ""),
            "actor_loss": losses.get("actor_loss", ""),
            "updates": s.updates,
            "tree_steps": s.tree_steps,
            "fps": s.frames / max(wall, 1e-9),
            "wall_s": wall,
            **comps.explorer.stats(),
        }
        if self.visits is not None:
            row["coverage"] = self.visits.coverage(self.coverage_threshold)
        for sink in self.sinks:
            sink.on_eval(row)
        s.loss_sums, s.loss_count, s.last_eval_frames = {}, 0, s.frames
        self.status.update(frames=s.frames, eval_success=success)

    # ----------------------------------------------------------------- checkpoints

    def checkpoint(self) -> None:
        """Write everything a continuation needs, atomically; CSVs reach the disk first."""
        self._check_parameters()
        s = self.state
        self.csv.flush(durable=True)
        s.csv_rows = dict(self.csv.rows)
        s.wall_s = self.wall_s()  # what a resumed run starts counting from
        state = checkpoint_state(self.comps, asdict(s))
        state["config"] = self.config.model_dump(mode="json")  # a resume refuses another one
        if self.visits is not None:
            state["visits"] = self.visits.state_dict()
            atomic_write_with(self.run_dir / "visits.npy", lambda f: np.save(f, self.visits.counts))
        write_checkpoint(self.run_dir, state)
        self.checkpoint_frames = s.frames
        self.status.update(frames=s.frames, checkpoint_frames=s.frames)

    def wall_s(self) -> float:
        return self._wall_before + time.perf_counter() - self._session_start

    def result(self) -> TrialResult:
        s = self.state
        wall = self.wall_s()
        final_success, final_return = s.evals[-1]
        return TrialResult(
            run_dir=self.run_dir,
            frames=s.frames,
            episodes=s.episodes,
            final_success=final_success,
            best_success=max(v for v, _ in s.evals),
            final_return=final_return,
            tree_steps=s.tree_steps,
            updates=s.updates,
            wall_s=wall,
            fps=s.frames / max(wall, 1e-9),
            extra=(
                {"final_coverage": self.visits.coverage(self.coverage_threshold)}
                if self.visits is not None
                else {}
            ),
        )

    # ----------------------------------------------------------------- faults and signals

    def _check_losses(self) -> None:
        """One sync per episode (not per update): a NaN or inf anywhere makes the sum non-finite."""
        sums = self.state.loss_sums
        if not sums:
            return
        values = torch.stack([torch.as_tensor(v, dtype=torch.float64) for v in sums.values()])
        if bool(torch.isfinite(values).all()):
            return
        bad = [k for k, v in sums.items() if not math.isfinite(float(v))]
        raise NonFiniteError(
            f"The {' and '.join(bad)} became non-finite (NaN or inf) in the updates after "
            f"episode {self.state.episodes:,}, at frame {self.state.frames:,}, so the run "
            f"stopped. {self._kept()} Lower the learning rates (algo.actor_lr, "
            "algo.critic_lr) or check the reward scale, then start a new run."
        )

    def _check_parameters(self) -> None:
        for name, tensor in _tensors(self.comps.algo.state_dict()):
            if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
                raise NonFiniteError(
                    f"The network parameter '{name}' became non-finite (NaN or inf) by frame "
                    f"{self.state.frames:,}, so the run stopped. {self._kept()} Lower the "
                    "learning rates (algo.actor_lr, algo.critic_lr), then start a new run."
                )

    def _kept(self) -> str:
        if self.checkpoint_frames is None:
            return "No checkpoint had been written yet."
        return (
            f"The last good checkpoint ({self.checkpoint_frames:,} frames) is kept in "
            f"'{self.run_dir / CHECKPOINT}'."
        )

    @contextmanager
    def _signals(self) -> Iterator[None]:
        """SIGINT/SIGTERM ask for a checkpoint at the next episode boundary; a second one
        stops at once. Handlers can only be set in the main thread (elsewhere: none)."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def handle(signum: int, frame: Any) -> None:
            if self._signal is not None:
                raise KeyboardInterrupt
            self._signal = signum

        previous = {sig: signal.signal(sig, handle) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, old in previous.items():
                signal.signal(sig, old)

    def _interrupted(self, checkpoint: bool) -> TrialInterrupted:
        signum = self._signal or signal.SIGINT
        if checkpoint:
            self.checkpoint()
        self.status.try_update("interrupted", signal=signal.Signals(signum).name)
        return TrialInterrupted(signum, self.run_dir, self.state.frames, checkpoint)


def _tensors(state: Any, prefix: str = "") -> Iterator[tuple[str, torch.Tensor]]:
    if isinstance(state, torch.Tensor):
        yield prefix, state
    elif isinstance(state, dict):
        for key, value in state.items():
            yield from _tensors(value, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(state, list | tuple):
        for i, value in enumerate(state):
            yield from _tensors(value, f"{prefix}[{i}]")


# --------------------------------------------------------------------------- checkpoints


def checkpoint_state(comps: Components, loop: dict[str, Any]) -> dict[str, Any]:
    """Everything needed to continue: every component's state, the env streams, counters."""
    return {
        "loop": loop,
        "algo": comps.algo.state_dict(),
        "explorer": comps.explorer.state_dict(),
        "buffer": comps.buffer.state_dict(),
        "returns": getattr(comps.returns, "state_dict", dict)(),
        "relabel": comps.relabel.state_dict(),
        "env_rng": comps.env.unwrapped.np_random.bit_generator.state,
        "eval_env_rng": comps.eval_env.unwrapped.np_random.bit_generator.state,
        "env_state": _env_state(comps.env),
    }


def restore_checkpoint(comps: Components, state: dict[str, Any]) -> dict[str, Any]:
    """Load a checkpoint state into freshly built components; returns the loop counters."""
    comps.algo.load_state_dict(state["algo"])
    comps.explorer.load_state_dict(state["explorer"])
    comps.buffer.load_state_dict(state["buffer"])
    if hasattr(comps.returns, "load_state_dict"):
        comps.returns.load_state_dict(state["returns"])
    comps.relabel.load_state_dict(state["relabel"])
    comps.env.unwrapped.np_random.bit_generator.state = state["env_rng"]
    comps.eval_env.unwrapped.np_random.bit_generator.state = state["eval_env_rng"]
    if state.get("env_state") is not None:
        comps.env.unwrapped.set_state(state["env_state"])
    return state["loop"]


def _env_state(env: Any) -> np.ndarray | None:
    base = env.unwrapped
    return base.get_state() if hasattr(base, "get_state") else None


def load_run_config(run_dir: Path) -> RunConfig:
    """The config a run folder was started with (its ``config.toml``)."""
    from etgl_cli.config import load_config_file

    path = run_dir / "config.toml"
    if not path.is_file():
        raise UserError(f"'{run_dir}' holds no config.toml, so it is not an etgl run folder.")
    try:
        return RunConfig.model_validate(load_config_file(path))
    except Exception as err:  # pydantic's error, or a strategy that is no longer installed
        if isinstance(err, UserError):
            raise
        raise UserError(f"'{path}' no longer validates: {err}") from None


# --------------------------------------------------------------------------- entry points


def run_trial(config: RunConfig, run_dir: Path, sinks: Sequence[Sink] = ()) -> TrialResult:
    """Train one fresh agent from ``config`` into ``run_dir`` (which must hold no run)."""
    return Trial.start(config, run_dir, sinks).run()


def run_or_resume(
    config: RunConfig | None,
    run_dir: Path,
    sinks: Sequence[Sink] = (),
    frames: int | None = None,
) -> TrialResult:
    """Whatever the folder needs: start it, resume it from its checkpoint, or return its result.

    ``config`` None means the folder's own config (``etgl train --resume``); otherwise it must
    equal the folder's, so a sweep never mixes two plans in one folder. ``frames`` above a
    finished run's total extends it.
    """
    if not holds_run(run_dir):
        if config is None:
            raise UserError(f"'{run_dir}' holds no etgl run to resume.")
        return run_trial(config, run_dir, sinks)
    saved = load_run_config(run_dir)
    if config is not None and _comparable(config) != _comparable(saved):
        raise UserError(
            f"'{run_dir}' holds a run of a different config; etgl never mixes two configs in "
            "one folder. Use another folder, or resume it with its own config."
        )
    holder = lock_holder(run_dir)
    if holder is not None:
        raise UserError(
            f"The run folder '{run_dir}' is in use by a live etgl process (pid "
            f"{holder['pid']} on {holder['host']}); one run folder has one writer."
        )
    status = read_status(run_dir) or {}
    if status.get("status") == "finished" and (run_dir / "summary.json").is_file():
        summary = json.loads((run_dir / "summary.json").read_text())
        if frames is None or frames <= summary["frames"]:
            return TrialResult.from_dict(summary)
    if not has_checkpoint(run_dir):
        return restart_trial(config or saved, run_dir, sinks, frames=frames).run()
    return Trial.from_checkpoint(run_dir, sinks, frames=frames).run()


def restart_trial(
    config: RunConfig, run_dir: Path, sinks: Sequence[Sink] = (), frames: int | None = None
) -> Trial:
    """A run folder with no checkpoint yet has nothing to continue: start it again, in place."""
    if frames is not None:
        config = _with_frames(config, frames)
    lock = RunLock(run_dir).acquire()  # before anything is deleted: one writer only
    try:
        _clear_run_files(run_dir)
        return Trial.start(config, run_dir, sinks, lock=lock)
    except BaseException:
        lock.release()
        raise


def _with_frames(config: RunConfig, frames: int) -> RunConfig:
    schedule = config.schedule.model_copy(update={"frames": frames})
    return config.model_copy(update={"schedule": schedule})


# What a resume may change in config.toml: --frames rewrites it (docs/concepts.md).
CHANGEABLE_ON_RESUME = ("schedule.frames",)


def _check_unchanged(run_dir: Path, config: RunConfig, saved: dict[str, Any] | None) -> None:
    """Refuse a config.toml edited since the checkpoint (checkpoints from before this check
    carry no config: nothing to compare). Keys only one side has are new or retired options."""
    from etgl_cli.describe import flatten

    if saved is None:
        return
    now, then = flatten(config.model_dump(mode="json")), flatten(saved)
    changed = [
        f"{key} (was {then[key]!r}, now {now[key]!r})"
        for key in sorted(now.keys() & then.keys())
        if now[key] != then[key] and key not in CHANGEABLE_ON_RESUME
    ]
    if changed:
        shown = "; ".join(changed[:5]) + (
            f"; and {len(changed) - 5} more" if len(changed) > 5 else ""
        )
        raise UserError(
            f"'{run_dir / 'config.toml'}' was changed since the run's last checkpoint: {shown}. "
            "A resumed run continues the run it was, so it refuses another config (only "
            "--frames may change on resume). Undo the edit, or start a new run with the new "
            f"settings: etgl train --config {run_dir / 'config.toml'} --out NEW_FOLDER."
        )


def _comparable(config: RunConfig) -> dict[str, Any]:
    data = config.model_dump(mode="json")
    data["schedule"].pop("frames")  # a longer run of the same config is the same trial
    data["schedule"].pop("checkpoint_every")
    return data


def _clear_run_files(run_dir: Path) -> None:
    for name in RUN_FILES:
        path = run_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
