"""The trial: the thesis's loop, one resumable object. ``Trial.start(...)`` or
``Trial.from_checkpoint(...)``, then ``run()`` (design.md section 1).

``run()`` reads as the loop and nothing else: Algorithm 2 (act until success or the time limit)
then Algorithm 3 (store the episode, then C updates), an evaluation every ``eval_every`` frames
and a checkpoint every ``checkpoint_every`` frames, both at episode boundaries. Only this module
steps the real environment. The run folder it writes (lock, run.json, sinks, checkpoint files,
faults and signals) is a ``RunFolder`` (``runfolder/folder.py``).

``etgl train``, ``--resume`` and the sweep executors all go through ``run_or_resume``: nothing a
trial needs lives outside its config and its run folder. A checkpoint holds every component's
state, the loop's counters and how many CSV rows were written, so a run killed at any moment and
resumed from it gives the same numbers as a run never stopped (every column but ``fps`` and
``wall_s``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import torch

from etgl_cli import numerics, tracking
from etgl_cli.build import Components, build_components
from etgl_cli.config import (
    RunConfig,
    differences_text,
    refuse_misfit_schedule,
    schedule_misfits,
    trial_differences,
)
from etgl_cli.coverage import VisitGrid, effective_threshold, points_of
from etgl_cli.episodes import EpisodeSuccess, end_point, greedy_episode
from etgl_cli.errors import UserError
from etgl_cli.protocols import CountsOtherSteps, Transition
from etgl_cli.records import (
    EPISODE_COLUMNS,
    METRIC_COLUMNS,
    ShowsExplorer,
    Sink,
    TensorBoardSink,
)
from etgl_cli.runfolder.checkpoints import CHECKPOINT, PREVIOUS
from etgl_cli.runfolder.files import VIDEOS, clear_run_files
from etgl_cli.runfolder.folder import RunFolder
from etgl_cli.runfolder.lock import RunLock, in_use
from etgl_cli.runfolder.run_config import load_run_config, with_frames
from etgl_cli.runfolder.status import RunFolderState, inspect_run
from etgl_cli.seeding import component_seed
from etgl_cli.storage import EpisodeBuilder
from etgl_cli.trial_stops import NonFiniteError

__all__ = [
    "Trial",
    "TrialResult",
    "check_config",
    "open_trial",
    "refuse_lost_checkpoints",
    "restart_trial",
    "restore_checkpoint",
    "run_or_resume",
    "run_trial",
]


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
    best_success: float | None = None  # the best evaluation so far (best.pt holds its agent)


def evaluate(
    comps: Components,
    episodes: int,
    seed: int | None,
    actor: str = "online",
    stop: Callable[[], bool] = lambda: False,
) -> tuple[float, float, int] | None:
    """Success rate, mean return and steps of the deterministic policy on the evaluation env
    (``actor``: the online actor, or the target one: ``schedule.eval_actor``). None when
    ``stop()`` turns true first (checked every step): the env's stream is then put back as it
    was, so the evaluation can run again, whole, from a checkpoint taken now."""
    env = comps.eval_env
    stream = env.unwrapped.np_random.bit_generator.state
    policy = comps.algo.target_policy() if actor == "target" else comps.algo.policy()
    successes = steps = 0
    total_return = 0.0
    for i in range(episodes):
        episode = greedy_episode(env, policy, seed if i == 0 else None, stop=stop)
        if episode is None:
            env.unwrapped.np_random.bit_generator.state = stream
            return None
        total_return = episode.add_return(total_return)
        steps += episode.length
        successes += episode.success
    return successes / episodes, total_return / episodes, steps


def check_video_settings(config: RunConfig, comps: Components) -> None:
    """``schedule.video_every`` refused where no video can be made, before a frame runs."""
    from etgl_cli.video import in_process_view, mp4_writer_missing

    if in_process_view(comps.eval_env) is None:
        raise UserError(
            f"schedule.video_every: the env '{comps.ctx.env_name}' neither draws a layout nor "
            "renders itself in this process (MuJoCo envs do where MUJOCO_GL=egl or osmesa is "
            "set before etgl starts, as `etgl train --video-every` does), so no video can be "
            "recorded; leave schedule.video_every unset."
        )
    if config.schedule.video_format == "mp4" and mp4_writer_missing():
        raise UserError(
            'schedule.video_format = "mp4" needs imageio and imageio-ffmpeg: pip install '
            "-e '.[video]', or use \"gif\"."
        )


def check_config(config: RunConfig, *, new_run: bool = True) -> Components:
    """Everything a new trial checks about its config before it writes a folder: numerics,
    a schedule that fits its frames (not for a restart, which goes on as it was made), the
    components (env, strategies, capabilities), the optional sinks' packages, the trackers
    and their servers, the video settings. ``--print-config`` runs the same checks."""
    numerics.require(config.numerics)
    comps = build_components(config)  # first: a bad env or strategy is the likelier mistake
    if new_run and schedule_misfits(config.schedule):
        comps.env.close()
        comps.eval_env.close()
        refuse_misfit_schedule(config.schedule)
    if config.tensorboard:
        TensorBoardSink.check_available()
    tracking.check_trackers(config.track)
    if config.schedule.video_every:
        check_video_settings(config, comps)
    return comps


class Trial:
    """One agent trained from ``config`` into its run folder: the thesis's loop. Build it with
    ``start`` or ``from_checkpoint``, then ``run()``; the folder (``RunFolder``) owns the lock,
    the files and what a fault or a signal leaves in them."""

    def __init__(
        self,
        config: RunConfig,
        comps: Components,
        state: LoopState,
        folder: RunFolder,
        sinks: Sequence[Sink],
        resume_rows: dict[str, int] | None,
    ) -> None:
        self.config, self.comps, self.state, self.folder = config, comps, state, folder
        ctx = comps.ctx
        self.explorer_keys = sorted(comps.explorer.stats())
        for sink in sinks:  # a live line shows the columns the explorer declares
            if isinstance(sink, ShowsExplorer):
                sink.show_explorer(comps.explorer)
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
        folder.open_sinks(
            [*EPISODE_COLUMNS, *self.explorer_keys],
            [*METRIC_COLUMNS, *coverage_columns, *self.explorer_keys],
            resume_rows,
            sinks,
            tensorboard=config.tensorboard,
            track=config.track,
            config=config.model_dump(mode="json"),
        )
        self.builder = EpisodeBuilder(ctx.obs_dim, ctx.goal_dim, ctx.act_dim, ctx.horizon)
        self.env_seed = component_seed(config.seed, "env")
        self.eval_seed = component_seed(config.seed, "eval_env")
        self._video_env: Any = None
        if config.schedule.video_every:
            check_video_settings(config, comps)

    @property
    def run_dir(self) -> Path:
        return self.folder.path

    @property
    def lock(self) -> RunLock:
        return self.folder.lock

    @property
    def passed_over(self) -> list[str]:
        """Damaged checkpoints ``from_checkpoint`` skipped (each says why)."""
        return self.folder.passed_over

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
            RunFolder.check_new(run_dir)
        comps = check_config(config, new_run=lock is None)
        folder = RunFolder.create(config, run_dir, unique=unique, lock=lock)
        state = LoopState(
            next_eval=config.schedule.eval_every,
            next_checkpoint=config.schedule.checkpoint_every,
        )
        try:
            return cls(config, comps, state, folder, sinks, resume_rows=None)
        except BaseException:  # a tracker that failed to start, say
            folder.discard()
            raise

    @classmethod
    def from_checkpoint(
        cls,
        run_dir: Path,
        sinks: Sequence[Sink] = (),
        frames: int | None = None,
        track: Sequence[str] | None = None,
    ) -> Trial:
        """Continue the run in ``run_dir`` from its last checkpoint (``frames``: a new total;
        ``track``: the trackers from now on, saved in its config.toml). A tracker whose
        package is missing here is left out, with a warning: trackers never stop a resume."""
        config = load_run_config(run_dir)
        numerics.require(config.numerics)
        folder, config, saved = RunFolder.reopen(run_dir, config, frames, track)
        config = config.model_copy(update={"track": tracking.usable_on_resume(config.track)})
        try:
            state = LoopState(**saved["loop"])
            torch.set_num_threads(config.torch_threads)
            comps = build_components(config)
            restore_checkpoint(comps, saved)
            folder.begin(state.frames)
            trial = cls(config, comps, state, folder, sinks, resume_rows=state.csv_rows)
            if trial.visits is not None:
                if "visits" in saved:
                    trial.visits.load_state_dict(saved["visits"])
                else:  # a checkpoint from before coverage: leave the column blank, not wrong
                    trial.visits = None
            return trial
        except BaseException:
            folder.release()
            raise

    # ----------------------------------------------------------------- the loop

    def run(self, stop_at: int | None = None) -> TrialResult:
        """Train to ``schedule.frames``; checkpoints on the way and at the end.

        ``stop_at``: pause at the first episode boundary at or past this many frames instead
        (checkpointed, ``interrupted``; ``--resume`` continues it): the part run is exactly
        that part of the whole schedule, and so is its continuation.
        """
        s, schedule, folder = self.state, self.config.schedule, self.folder
        end = schedule.frames if stop_at is None else min(stop_at, schedule.frames)
        self._session_start, self._wall_before = time.perf_counter(), s.wall_s
        folder.status.data.pop("population", None)  # this session trains alone
        with folder.writing(lambda: s.frames):
            if s.frames >= s.next_eval:  # an evaluation a signal cut short: it runs first
                self.after_episode()
            while s.frames < end:
                length = self.run_episode()  # Algorithm 2
                self.update_phase(length)  # Algorithm 3
                self.after_episode()
            return self.end_run()

    def after_episode(self) -> None:
        """At an episode boundary: the evaluation and the checkpoint that are due; a signal
        checkpoints and stops."""
        s, schedule, folder = self.state, self.config.schedule, self.folder
        if s.frames >= s.next_eval:  # one evaluation per boundary, however long
            self.record_eval()  # the episode was against eval_every
            while s.next_eval <= s.frames:
                s.next_eval += schedule.eval_every
        if folder.stop_signal is not None:
            self.stop_for_signal()
        if s.frames >= s.next_checkpoint:
            while s.next_checkpoint <= s.frames:  # saved: the next one to take
                s.next_checkpoint += schedule.checkpoint_every
            self.checkpoint()

    def stop_for_signal(self) -> NoReturn:
        """SIGINT/SIGTERM at an episode boundary (before or after its evaluation): checkpoint
        everything a continuation needs, then stop."""
        self.checkpoint()
        raise self.folder.interrupted(self.state.frames, checkpointed=True)

    def end_run(self) -> TrialResult:
        """After the last episode: finished (a final evaluation and checkpoint), or paused
        short of ``schedule.frames`` (``stop_at``)."""
        s, schedule, folder = self.state, self.config.schedule, self.folder
        if s.frames < schedule.frames:  # paused at stop_at: no extra evaluation, so
            if not s.evals:  # (unless none was due yet: a result needs one)
                self.record_eval()
            self.checkpoint()  # the continuation equals the whole run
            folder.pause(s.frames)
            return self.result()
        if s.last_eval_frames != s.frames:
            self.record_eval()
        self.checkpoint()
        result = self.result()
        folder.finish(result.as_dict(), s.frames)
        return result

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
        verdict = EpisodeSuccess(env)
        episode_return = 0.0
        actor_steps = 0  # warm-up steps the explorer was not asked for
        while True:
            if s.frames < schedule.warmup and schedule.warmup_acting == "actor":
                action, stored, exploratory = policy(obs), True, False
                actor_steps += 1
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
            success = verdict.step(terminated, info)  # the env's rule, as evaluation's
            if terminated or truncated:
                break
            obs = next_obs
        if actor_steps and isinstance(explorer, CountsOtherSteps):
            explorer.other_steps(actor_steps)
        s.episodes += 1
        length = builder.length
        if length:
            episode = builder.finish(truncated=not terminated, success=success)
            if self.visits is not None:
                self.visits.add_batch(points_of(self.visits.spec, episode))
            comps.buffer.add_episode(episode)
        row = {
            "episode": s.episodes,
            "frames": s.frames,
            "return": episode_return,
            "length": builder.length,
            "success": int(success),
            **end_point(next_obs["achieved_goal"]),
            **explorer.stats(),
        }
        self.folder.episode(row)
        return length

    def update_phase(self, episode_length: int) -> None:
        """Algorithm 3: C updates after an episode of ``episode_length`` stored frames, once
        warm-up is over."""
        comps = self.comps
        samples = self.due_batches(episode_length)
        if not samples:
            return
        started, signals = time.perf_counter(), self.folder.signals
        for done, sample in enumerate(samples):
            if signals.give_up(started, done, len(samples)):
                # Half a phase cannot be checkpointed (the buffer's draws for it are under
                # way): stop now, from the last checkpoint, which resumes exactly.
                raise self.folder.interrupted(self.state.frames, checkpointed=False)
            sample = comps.relabel.relabel(sample)
            stats = comps.algo.update(comps.returns.targets(sample))
            self.updated(sample, stats)
        comps.algo.sync_inference()
        self._check_losses()

    def due_batches(self, episode_length: int) -> Sequence[Any]:
        """The mini-batches this update phase takes (none during warm-up), read in order: a
        buffer may draw each when it is read (``LazyBatches``: PER)."""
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
            return []
        progress = min(s.frames / schedule.frames, 1.0)
        return buffer.sample_batches(count, schedule.batch_size, progress)

    def updated(self, sample: Any, stats: dict[str, Any]) -> None:
        """After one update on ``sample``: the buffer's feedback and the loss bookkeeping."""
        s = self.state
        self.comps.buffer.feedback(sample, stats.get("td_error"))
        for key in ("critic_loss", "actor_loss"):
            if key in stats:
                s.loss_sums[key] = s.loss_sums.get(key, 0.0) + stats[key]
        s.loss_count += 1
        s.updates += 1

    def record_eval(self) -> None:
        comps, s, schedule = self.comps, self.state, self.config.schedule
        outcome = evaluate(
            comps,
            schedule.eval_episodes,
            self.eval_seed if not s.evals else None,
            schedule.eval_actor,
            stop=lambda: self.folder.stop_signal is not None,
        )
        if outcome is None:  # a signal: nothing of this evaluation stays, it runs on resume
            self.stop_for_signal()
        success, mean_return, steps = outcome
        if isinstance(comps.explorer, CountsOtherSteps):
            comps.explorer.other_steps(steps)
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
        self.folder.evaluation(row)
        every = schedule.video_every
        if every and s.frames // every > max(s.last_eval_frames, 0) // every:
            self.record_video()
        s.loss_sums, s.loss_count, s.last_eval_frames = {}, 0, s.frames
        if s.best_success is None or success >= s.best_success:  # ties: the later agent
            s.best_success = success
            best = {"algo": comps.algo.state_dict(), "frames": s.frames, "success": success}
            best["config"] = self.config.model_dump(mode="json")  # as checkpoints: load checks
            self.folder.save_best(best, s.frames, success)

    def record_video(self) -> None:
        """One greedy episode into videos/f<frames>.<format>: on an env of its own, seeded
        on its own stream, so no other stream (and no number of the run) moves."""
        from etgl_cli.build import make_env
        from etgl_cli.video import record_episode

        config, algo = self.config, self.comps.algo
        if self._video_env is None:
            self._video_env = make_env(config)
        target = config.schedule.eval_actor == "target"
        policy = algo.target_policy() if target else algo.policy()
        name = f"f{self.state.frames}.{config.schedule.video_format}"
        seed = component_seed(config.seed, "video_env")
        record_episode(self._video_env, policy, seed, self.run_dir / VIDEOS / name)

    # ----------------------------------------------------------------- checkpoints

    def checkpoint(self) -> None:
        """Hand the folder everything a continuation needs; the CSVs reach the disk first."""
        self._check_parameters()
        s = self.state
        s.csv_rows = self.folder.flush_rows()
        s.wall_s = self.wall_s()  # what a resumed run starts counting from
        state = checkpoint_state(self.comps, asdict(s))
        state["config"] = self.config.model_dump(mode="json")  # a resume refuses another one
        visits = None
        if self.visits is not None:
            state["visits"] = self.visits.state_dict()
            visits = self.visits.counts
        self.folder.save_checkpoint(state, s.frames, visits)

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

    # ----------------------------------------------------------------- faults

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
            f"stopped. {self.folder.kept()} Lower the learning rates (algo.actor_lr, "
            "algo.critic_lr) or check the reward scale, then start a new run."
        )

    def _check_parameters(self) -> None:
        for name, tensor in _tensors(self.comps.algo.state_dict()):
            if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
                raise NonFiniteError(
                    f"The network parameter '{name}' became non-finite (NaN or inf) by frame "
                    f"{self.state.frames:,}, so the run stopped. {self.folder.kept()} Lower the "
                    "learning rates (algo.actor_lr, algo.critic_lr), then start a new run."
                )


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
    opened = open_trial(config, run_dir, sinks, frames)
    return opened if isinstance(opened, TrialResult) else opened.run()


def open_trial(
    config: RunConfig | None,
    run_dir: Path,
    sinks: Sequence[Sink] = (),
    frames: int | None = None,
    track: Sequence[str] | None = None,
) -> Trial | TrialResult:
    """``run_or_resume``'s trial before it runs: new, restarted in place or from its checkpoint,
    or the finished run's result. ``etgl train --resume``, the sweeps and a population's
    members all open a trial here (``track``: a continued run's trackers from now on; None:
    its own)."""
    folder = inspect_run(run_dir)
    if not folder.holds_run:
        if config is None:
            raise UserError(
                f"'{run_dir}' holds no etgl run to resume (no config.toml, metrics.csv or "
                "checkpoint.pt); give the folder a run was written to."
            )
        return Trial.start(config, run_dir, sinks)
    saved = load_run_config(run_dir)
    changed = trial_differences(saved, config) if config is not None else []
    if changed:
        raise UserError(
            f"'{run_dir}' holds a run of a different config ({differences_text(changed)}); "
            "etgl never mixes two configs in one folder, and a run continues only the config "
            "it was started with. Use another folder, or resume it with its own config."
        )
    if folder.holder is not None:
        raise in_use(run_dir, folder.holder)
    if folder.summary is not None and (frames is None or frames <= folder.summary["frames"]):
        return TrialResult.from_dict(folder.summary)
    if not folder.has_checkpoint:
        refuse_lost_checkpoints(folder)
        config = config or saved
        if track is not None:
            config = config.model_copy(update={"track": list(track)})
        return restart_trial(config, run_dir, sinks, frames=frames)
    return Trial.from_checkpoint(run_dir, sinks, frames=frames, track=track)


def refuse_lost_checkpoints(folder: RunFolderState) -> None:
    """A folder with no checkpoint restarts from scratch, unless it had one (finished, or
    run.json names one): then its checkpoints were deleted, and a restart would train over
    results it cannot give back."""
    if folder.recorded != "finished" and not folder.checkpoint_frames:
        return
    path, frames = folder.path, max(folder.frames, folder.checkpoint_frames)
    what = (
        f"a finished run of {frames:,} frames"
        if folder.recorded == "finished"
        else f"a run checkpointed at {folder.checkpoint_frames:,} frames"
    )
    raise UserError(
        f"'{path}' holds {what} (its metrics.csv and episodes.csv), but its checkpoint files "
        f"({CHECKPOINT}, {PREVIOUS}) are gone, so it cannot be continued: starting it over "
        "in place would train over those results. To train longer, start a new run with its "
        f"config (the same config and seed give the same first frames): etgl train --config "
        f"{path / 'config.toml'} --frames N --out NEW_FOLDER. To train it again in place, "
        "remove the folder first (in a sweep: remove the trial's folder and rerun the sweep "
        "command)."
    )


def restart_trial(
    config: RunConfig, run_dir: Path, sinks: Sequence[Sink] = (), frames: int | None = None
) -> Trial:
    """A run folder with no checkpoint yet has nothing to continue: start it again, in place."""
    if frames is not None:
        config = with_frames(config, frames)
    lock = RunLock(run_dir).acquire()  # before anything is deleted: one writer only
    try:
        clear_run_files(run_dir)
        return Trial.start(config, run_dir, sinks, lock=lock)
    except BaseException:
        lock.release()
        raise
