"""The trial: the thesis's loop, one resumable object. ``Trial.start(...)`` or
``Trial.from_checkpoint(...)``, then ``run()`` (design.md section 1).

``run()`` reads as the loop and nothing else: Algorithm 2 (act until success or the time limit)
then Algorithm 3 (store the episode, then C updates), an evaluation every ``eval_every`` frames
and a checkpoint every ``checkpoint_every`` frames, both at episode boundaries. Only this module
steps the real environment. What the loop leans on lives beside it, one module per concept:
the counters and the result (``trial_state.py``), the checks before a trial starts
(``trial_checks.py``), the update phase's count and batches (``update_phase.py``), the
evaluation (``evaluation.py``), what a checkpoint holds of the components
(``component_state.py``), the run folder it writes (lock, run.json, sinks, checkpoint files,
faults and signals: ``RunFolder``, ``runfolder/folder.py``), and how a folder is opened as a
trial (``trial_open.py``).

A checkpoint holds every component's state, the loop's counters and how many CSV rows were
written, so a run killed at any moment and resumed from it gives the same numbers as a run
never stopped (every column but ``fps`` and ``wall_s``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any, NoReturn

import torch

from etgl_cli import numerics, tracking
from etgl_cli.build import Components, build_components
from etgl_cli.component_state import check_parameters, checkpoint_state, restore_checkpoint
from etgl_cli.config import RunConfig
from etgl_cli.coverage import VisitGrid, effective_threshold, points_of
from etgl_cli.episodes import EpisodeSuccess, end_point
from etgl_cli.evaluation import evaluate, metrics_row, video_due
from etgl_cli.protocols import CountsOtherSteps, Transition
from etgl_cli.records import EPISODE_COLUMNS, METRIC_COLUMNS, ShowsExplorer, Sink
from etgl_cli.runfolder.files import VIDEOS
from etgl_cli.runfolder.folder import RunFolder
from etgl_cli.runfolder.lock import RunLock
from etgl_cli.runfolder.run_config import load_run_config
from etgl_cli.seeding import component_seed
from etgl_cli.storage import EpisodeBuilder
from etgl_cli.trial_checks import check_config, check_video_settings
from etgl_cli.trial_state import LoopState, TrialResult, next_due
from etgl_cli.update_phase import check_losses, due_batches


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
            s.next_eval = next_due(s.next_eval, s.frames, schedule.eval_every)
        if folder.stop_signal is not None:
            self.stop_for_signal()
        if s.frames >= s.next_checkpoint:  # saved: the next one to take
            s.next_checkpoint = next_due(s.next_checkpoint, s.frames, schedule.checkpoint_every)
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
        samples = due_batches(comps, self.state, self.config.schedule, episode_length)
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
        check_losses(self.state, self.folder.kept)

    def updated(self, sample: Any, stats: dict[str, Any]) -> None:
        """After one update on ``sample``: the buffer's feedback and the loss bookkeeping."""
        self.comps.buffer.feedback(sample, stats.get("td_error"))
        self.state.count_update(stats)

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
        row = metrics_row(s, success, mean_return, self.wall_s(), comps.explorer.stats())
        if self.visits is not None:
            row["coverage"] = self.visits.coverage(self.coverage_threshold)
        self.folder.evaluation(row)
        if video_due(s, schedule.video_every):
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
        s = self.state
        check_parameters(self.comps, s.frames, self.folder.kept)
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
        extra = {}
        if self.visits is not None:
            extra["final_coverage"] = self.visits.coverage(self.coverage_threshold)
        return TrialResult.of(self.run_dir, self.state, self.wall_s(), extra)
