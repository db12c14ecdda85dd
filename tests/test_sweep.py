"""The sweep engine: the plan comes first, reruns do only what is missing, a failing or killed
trial never stops the others, a killed sweep resumes to the numbers of one never stopped, and
the Ray executor gives the local pool's numbers."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import typer
from rich.console import Console
from typer.testing import CliRunner

from etgl_cli import trial_open
from etgl_cli.config import RunConfig, parse_set, resolve
from etgl_cli.errors import UserError
from etgl_cli.experiments import local_pool
from etgl_cli.experiments.jobs import Job
from etgl_cli.experiments.sweep import SweepOptions, load_sweep, run_sweep, sweep_options, trial_id
from etgl_cli.experiments.sweep_progress import report_outcome
from etgl_cli.experiments.sweep_trials import TrialSpec
from etgl_cli.options import (
    ExecutorOpt,
    NoLiveOpt,
    OutOpt,
    RayAddressOpt,
    WorkersOpt,
)
from etgl_cli.runfolder.lock import lock_holder
from etgl_cli.runfolder.status import read_status

# Tiny but real Wall-maze trials (about a second each), with checkpoints along the way.
TINY = [
    "schedule.frames=1200",
    "schedule.warmup=200",
    "schedule.eval_every=400",
    "schedule.eval_episodes=2",
    "schedule.checkpoint_every=400",
    "schedule.updates_per_episode=5",
    "schedule.batch_size=32",
    "algo.hidden=[32, 32]",
]
# Learning rates this large make the losses non-finite in the first update phase: the trial
# fails at run time (TrialFailed), after its config validated.
EXPLODES = ["algo.actor_lr=1e300", "algo.critic_lr=1e300"]
TIMING = ("fps", "wall_s")


def tiny_trial(seed: int, *extra: str, name: str = "ddpg") -> TrialSpec:
    config = resolve(
        set_data=parse_set([*TINY, *extra]), flag_data={"preset": "ddpg", "seed": seed}
    )
    return TrialSpec(trial_id(name, f"s{seed}"), config, {"method": name, "seed": seed})


def quiet() -> Console:
    return Console(file=io.StringIO(), width=200)


def output(console: Console) -> str:
    return console.file.getvalue()  # type: ignore[attr-defined]


def csv_rows(path: Path, drop: tuple[str, ...] = ()) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(f)]


def numbers(run_dir: Path) -> dict[str, Any]:
    """Everything a trial produced that must not depend on how or where it ran."""
    summary = json.loads((run_dir / "summary.json").read_text())
    return {
        "summary": {k: v for k, v in summary.items() if k not in (*TIMING, "run_dir")},
        "metrics": csv_rows(run_dir / "metrics.csv", TIMING),
        "episodes": csv_rows(run_dir / "episodes.csv"),
    }


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A finished 3-trial sweep (in-process), and the plan as it was when trial 1 started."""
    out = tmp_path_factory.mktemp("sweep") / "finished"
    trials = [tiny_trial(seed) for seed in range(3)]
    seen: dict[str, Any] = {}
    real = trial_open.run_or_resume

    def spying(config: RunConfig, run_dir: Path, *args: Any, **kwargs: Any) -> Any:
        if not seen:
            seen["plan"] = json.loads((out / "sweep.json").read_text())
            seen["folders"] = sorted(p.name for p in (out / "trials").glob("*"))
        return real(config, run_dir, *args, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(trial_open, "run_or_resume", spying)
        result = run_sweep(
            "test", trials, out, SweepOptions(workers=1), quiet(), command=["etgl", "test"]
        )
    return {"out": out, "trials": trials, "result": result, **seen}


# --------------------------------------------------------------------------- the plan


def test_the_plan_is_written_before_any_trial_starts(finished: dict[str, Any]) -> None:
    plan, trials = finished["plan"], finished["trials"]
    assert finished["folders"] == []  # no trial folder existed yet
    assert plan["kind"] == "test"
    assert plan["command"] == ["etgl", "test"]
    assert plan["created"]
    assert [t["id"] for t in plan["trials"]] == ["ddpg_s0", "ddpg_s1", "ddpg_s2"]
    for saved, spec in zip(plan["trials"], trials, strict=True):
        assert saved["config"] == spec.config.model_dump(mode="json")
        assert saved["labels"] == spec.labels
    # Human-readable: indented JSON, as a person would open it.
    assert (finished["out"] / "sweep.json").read_text().startswith('{\n  "format": 1,')
    result = finished["result"]
    assert [o.status for o in result.outcomes] == ["finished"] * 3
    assert result.exit_code == 0
    assert all(o.summary and o.summary["frames"] == 1200 for o in result.outcomes)


def test_trial_ids_are_readable_and_filesystem_safe() -> None:
    assert trial_id("et-greedy:env", 20, "s0") == "et-greedy-env_20_s0"
    assert trial_id("ez greedy/max", "N5", 1) == "ez-greedy-max_N5_1"
    assert trial_id("a_b", "c") == "a-b_c"


def test_a_rerun_of_a_finished_sweep_does_no_work(
    finished: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = finished["out"]

    def stamps() -> dict[Path, int]:  # .lock: the sweep's own lock, rewritten by each sweep
        return {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.name != ".lock"}

    before = stamps()

    def no_work(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("a finished trial was run again")

    monkeypatch.setattr(trial_open, "run_or_resume", no_work)
    monkeypatch.setattr(local_pool, "process_context", no_work)  # no trial process either
    console = quiet()
    result = run_sweep("test", finished["trials"], out, SweepOptions(workers=2), console)
    assert [(o.status, o.reused) for o in result.outcomes] == [("finished", True)] * 3
    assert [o.summary for o in result.outcomes] == [o.summary for o in finished["result"].outcomes]
    assert "0 to run, 3 finished before" in output(console)
    assert stamps() == before  # nothing rewritten, not even the plan


def test_a_changed_plan_is_refused_and_nothing_is_written(finished: dict[str, Any]) -> None:
    out = finished["out"]
    plan_text = (out / "sweep.json").read_text()
    s0, s1, _ = finished["trials"]
    longer = tiny_trial(1, "schedule.frames=2400")
    changed = [s0, longer, tiny_trial(7)]  # s1 changed, s2 removed, s7 added
    with pytest.raises(UserError) as err:
        run_sweep("test", changed, out, SweepOptions(workers=1), quiet())
    message = str(err.value)
    assert "trials added: ddpg_s7" in message
    assert "trials removed: ddpg_s2" in message
    assert "ddpg_s1: schedule.frames (was 1200, now 2400)" in message
    assert "etgl test" in message  # the command that made the folder
    with pytest.raises(UserError, match="'test' sweep, not 'coverage'"):
        run_sweep("coverage", [s0, s1, finished["trials"][2]], out, SweepOptions(), quiet())
    assert (out / "sweep.json").read_text() == plan_text
    assert not (out / "trials" / "ddpg_s7").exists()


def test_bad_options_and_folders_are_refused_before_anything_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    trials = [tiny_trial(0)]
    out = tmp_path / "new"
    with pytest.raises(UserError, match="add --executor ray"):
        run_sweep("test", trials, out, SweepOptions(ray_address="10.0.0.5:6379"), quiet())
    with pytest.raises(UserError, match="--workers 0"):
        run_sweep("test", trials, out, SweepOptions(workers=0), quiet())
    with pytest.raises(UserError, match="share the id 'ddpg_s0'"):
        run_sweep("test", [trials[0], trials[0]], out, SweepOptions(), quiet())
    with pytest.raises(UserError, match="cannot name a folder"):
        run_sweep("test", [TrialSpec("../up", trials[0].config)], out, SweepOptions(), quiet())
    import importlib.util

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name: None if name == "ray" else real_find_spec(name)
    )
    with pytest.raises(UserError, match=r"pip install -e '\.\[ray\]'"):
        run_sweep("test", trials, out, SweepOptions(executor="ray"), quiet())
    assert not out.exists()
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match=r"not empty and holds no sweep\.json"):
        run_sweep("test", trials, other, SweepOptions(), quiet())
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    # The shared flags: --ray-address alone means Ray.
    assert sweep_options(ray_address="auto").executor == "ray"
    assert sweep_options(no_live=True) == SweepOptions(executor="local", live=False)


# --------------------------------------------------------------------------- failures


def test_a_trial_that_raises_does_not_stop_the_sweep(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = trial_open.run_or_resume

    def breaks_first(config: RunConfig, run_dir: Path, *args: Any, **kwargs: Any) -> Any:
        if run_dir.name == "ddpg_s0":
            raise RuntimeError("boom in the trial")
        return real(config, run_dir, *args, **kwargs)

    monkeypatch.setattr(trial_open, "run_or_resume", breaks_first)
    out = tmp_path / "sweep"
    console = quiet()
    result = run_sweep(
        "test", [tiny_trial(0), tiny_trial(1)], out, SweepOptions(workers=1), console
    )
    failed, done = result.outcomes
    assert (failed.status, done.status) == ("failed", "finished")
    assert failed.error_line == "RuntimeError: boom in the trial"
    saved = (out / "errors" / "ddpg_s0.txt").read_text()
    assert saved.startswith("RuntimeError: boom in the trial") and "Traceback" in saved
    assert report_outcome(result, console) == 1
    footer = " ".join(output(console).split())
    assert "failed trials (1 of 2)" in footer
    # What rerunning does (trial_open.open_trial), agreeing with an unresumable trial's error.
    assert "reruns the failed trials" not in footer
    assert "resumes each failed one from its last good checkpoint" in footer
    assert "a trial whose error says to remove its folder starts over once" in footer


def _command_app(trials: list[TrialSpec]) -> typer.Typer:
    """An experiment command as a real one is written: the shared flags, run_sweep, exit."""
    app = typer.Typer()

    @app.command()
    def demo(
        out: OutOpt = None,
        workers: WorkersOpt = None,
        executor: ExecutorOpt = None,
        ray_address: RayAddressOpt = None,
        no_live: NoLiveOpt = False,
    ) -> None:
        console = Console(width=200)
        options = sweep_options(workers, executor, ray_address, no_live)
        command = ["etgl", "test"]
        result = run_sweep("test", trials, out or Path("unused"), options, console, command=command)
        code = report_outcome(result, console)
        if code:
            raise typer.Exit(code)

    return app


def test_a_failing_trial_in_a_worker_is_recorded_and_the_command_exits_1(
    tmp_path: Path, finished: dict[str, Any]
) -> None:
    out = tmp_path / "sweep"
    app = _command_app([tiny_trial(0), tiny_trial(0, *EXPLODES, name="exploding")])
    run = CliRunner().invoke(app, ["--out", str(out), "--workers", "2", "--no-live"])
    assert run.exit_code == 1, run.output
    assert "failed trials (1 of 2)" in run.output
    assert "exploding_s0" in run.output and "non-finite" in run.output
    assert "became non-finite" in (out / "errors" / "exploding_s0.txt").read_text()
    # The other finished, with the numbers the in-process sweep got for the same config.
    assert numbers(out / "trials" / "ddpg_s0") == numbers(finished["out"] / "trials" / "ddpg_s0")
    _, outcomes = load_sweep(out)
    assert [(o.id, o.status) for o in outcomes] == [
        ("ddpg_s0", "finished"),
        ("exploding_s0", "failed"),
    ]
    assert "became non-finite" in (outcomes[1].error or "")


def test_a_killed_trial_process_is_recorded_failed_and_the_others_finish(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    long = tiny_trial(0, "schedule.frames=100000", name="long")
    short = tiny_trial(1)
    killed: list[int] = []

    def kill_the_long_trial() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not killed:
            status = read_status(out / "trials" / long.id) or {}
            if status.get("status") == "running" and status.get("pid"):
                os.kill(status["pid"], signal.SIGKILL)
                killed.append(status["pid"])
            time.sleep(0.05)

    killer = threading.Thread(target=kill_the_long_trial)
    killer.start()
    result = run_sweep("test", [long, short], out, SweepOptions(workers=2), quiet())
    killer.join()
    assert killed, "the long trial never started"
    died, done = result.outcomes
    assert died.status == "failed" and "killed by SIGKILL" in died.error_line
    assert done.status == "finished" and done.summary and done.summary["frames"] == 1200
    assert result.exit_code == 1


def test_a_trial_killed_after_the_forkserver_died_is_failed_at_once_and_the_other_finishes(
    tmp_path: Path,
) -> None:
    """The forkserver reports its trials' exit codes; once it is gone (a signal to the sweep's
    process group kills it) none comes, yet the sweep still sees each trial end: the one
    SIGKILLed is failed, saying so, within seconds; the other goes on and finishes."""
    from multiprocessing import forkserver

    out = tmp_path / "sweep"
    long = tiny_trial(0, "schedule.frames=100000", name="long")
    other = tiny_trial(1, "schedule.frames=2400")
    killed: list[float] = []

    def kill_the_forkserver_then_the_long_trial() -> None:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not killed:
            status = read_status(out / "trials" / long.id) or {}
            others = read_status(out / "trials" / other.id) or {}
            if status.get("status") == "running" and others.get("checkpoint_frames"):
                server = forkserver._forkserver._forkserver_pid  # type: ignore[attr-defined]
                os.kill(server, signal.SIGKILL)
                os.kill(status["pid"], signal.SIGKILL)
                killed.append(time.monotonic())
            time.sleep(0.01)

    results: list[Any] = []
    sweep = threading.Thread(  # a daemon thread: a sweep that hangs fails the test, not the run
        target=lambda: results.append(
            run_sweep("test", [long, other], out, SweepOptions(workers=2), quiet())
        ),
        daemon=True,
    )
    killer = threading.Thread(target=kill_the_forkserver_then_the_long_trial)
    sweep.start()
    killer.start()
    killer.join()
    assert killed, "the two trials never ran at once"
    sweep.join(timeout=60)
    assert results, "the sweep did not end after its trials did"
    died, done = results[0].outcomes
    assert died.status == "failed", died
    assert "process died" in died.error_line and "forkserver" in died.error_line, died.error_line
    assert "exit code 255" not in died.error_line
    assert done.status == "finished" and done.summary and done.summary["frames"] == 2400, done


# --------------------------------------------------------------------------- killed sweeps

DRIVER = """
import json, sys
from pathlib import Path
from rich.console import Console
from etgl_cli.config import RunConfig
from etgl_cli.experiments.sweep import SweepOptions, run_sweep
from etgl_cli.experiments.sweep_progress import report_outcome
from etgl_cli.experiments.sweep_trials import TrialSpec

if __name__ == "__main__":
    plan = json.loads(Path(sys.argv[1]).read_text())
    trials = [TrialSpec(t["id"], RunConfig.model_validate(t["config"]), t["labels"])
              for t in plan]
    executor = sys.argv[4] if len(sys.argv) > 4 else "local"
    population = int(sys.argv[5]) if len(sys.argv) > 5 else 1
    options = SweepOptions(workers=int(sys.argv[3]), live=False, executor=executor,
                           population=population)
    console = Console()
    result = run_sweep("test", trials, Path(sys.argv[2]), options, console,
                       command=["etgl", "test"])
    sys.exit(report_outcome(result, console))
"""


def _start_driver(
    tmp_path: Path,
    trials: list[TrialSpec],
    out: Path,
    workers: int,
    executor: str = "local",
    population: int = 1,
    **popen: Any,
) -> subprocess.Popen[str]:
    specs = tmp_path / "trials.json"
    plan = [
        {"id": t.id, "labels": t.labels, "config": t.config.model_dump(mode="json")} for t in trials
    ]
    specs.write_text(json.dumps(plan))
    script = tmp_path / "driver.py"
    script.write_text(DRIVER)
    return subprocess.Popen(
        [
            sys.executable,
            str(script),
            str(specs),
            str(out),
            str(workers),
            executor,
            str(population),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **popen,
    )


def _wait_for_checkpoint(run_dir: Path, process: subprocess.Popen[str] | None = None) -> None:
    """Until the trial runs with a checkpoint behind it (and before it finishes)."""
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        status = read_status(run_dir) or {}
        if status.get("status") == "running" and status.get("checkpoint_frames"):
            return
        assert status.get("status") != "finished", f"{run_dir.name} finished too soon"
        assert process is None or process.poll() is None, process.communicate()[0]
        time.sleep(0.005)
    raise AssertionError(f"{run_dir.name} reached no checkpoint")


def test_a_killed_sweep_rerun_finishes_only_the_missing_trials_identically(
    tmp_path: Path, finished: dict[str, Any]
) -> None:
    out = tmp_path / "sweep"
    trials = finished["trials"]
    driver = _start_driver(tmp_path, trials, out, workers=1)  # the trials run inside it
    _wait_for_checkpoint(out / "trials" / "ddpg_s1", driver)
    driver.kill()  # SIGKILL in the middle of the second trial: nothing gets to clean up
    driver.wait()
    first_summary = (out / "trials" / "ddpg_s0" / "summary.json").stat().st_mtime_ns
    assert (read_status(out / "trials" / "ddpg_s1") or {}).get("status") == "running"
    assert not (out / "trials" / "ddpg_s2").exists()
    result = run_sweep("test", trials, out, SweepOptions(workers=2), quiet())
    assert [(o.status, o.reused) for o in result.outcomes] == [
        ("finished", True),
        ("finished", False),
        ("finished", False),
    ]
    assert (out / "trials" / "ddpg_s0" / "summary.json").stat().st_mtime_ns == first_summary
    resumed = [(read_status(out / "trials" / t.id) or {}).get("resumed", 0) for t in trials]
    assert resumed == [0, 1, 0]  # s1 continued from its checkpoint; s2 started fresh
    for spec in trials:
        assert numbers(out / "trials" / spec.id) == numbers(finished["out"] / "trials" / spec.id)


def test_ctrl_c_checkpoints_the_running_trials_and_exits_130(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    long = "schedule.frames=100000"
    trials = [tiny_trial(0, long), tiny_trial(1, long), tiny_trial(2)]

    problems: list[AssertionError] = []

    def ctrl_c_after_a_checkpoint() -> None:
        try:  # both workers' trials: on a loaded machine the second may start seconds later
            for spec in trials[:2]:
                _wait_for_checkpoint(out / "trials" / spec.id)
        except AssertionError as err:
            problems.append(err)
        finally:  # as the terminal does; the sweep's handler has it
            os.kill(os.getpid(), signal.SIGINT)

    presser = threading.Thread(target=ctrl_c_after_a_checkpoint)
    presser.start()
    args = ["--out", str(out), "--workers", "2", "--no-live"]
    run = CliRunner().invoke(_command_app(trials), args)
    presser.join()
    assert not problems, problems
    assert run.exit_code == 130, run.output
    assert "stopping: 2 running trial(s) checkpoint at their next episode boundary" in run.output
    assert f"rerun the same command to resume: etgl test --out {out}" in run.output
    _, outcomes = load_sweep(out)
    assert [o.status for o in outcomes] == ["interrupted", "interrupted", "pending"]
    for spec in trials[:2]:
        status = read_status(out / "trials" / spec.id) or {}
        # It checkpointed at the episode where it stopped: nothing it recorded is lost.
        last_episode = csv_rows(out / "trials" / spec.id / "episodes.csv")[-1]
        assert status["checkpoint_frames"] == status["frames"] == int(last_episode["frames"])
        assert status["signal"] == "SIGINT"


def test_the_sweep_counts_a_repeated_sigterm_once_and_every_ctrl_c(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A SIGTERM twice within ``REPEAT_WINDOW_S`` is one request (make and timeout deliver
    one SIGTERM twice); a Ctrl-C right after it is a second, forwarded at once; the third
    request is SIGKILL."""
    sent: list[tuple[int, int]] = []
    monkeypatch.setattr(local_pool.os, "kill", lambda pid, sig: sent.append((pid, sig)))
    pool = local_pool.LocalPoolExecutor(2)
    # Only its pid matters to the forwarding.
    trial = local_pool._TrialProcess(Job("t", {}, "unused"), SimpleNamespace(pid=4321), None)
    pool.running["t"] = trial
    pool.stops(signal.SIGTERM, None)
    pool.stops(signal.SIGTERM, None)  # the same one again, a millisecond later
    assert pool.stops.count == 1 and sent == [(4321, signal.SIGINT)]
    pool.stops(signal.SIGINT, None)  # Ctrl-C right after it: a second request
    assert pool.stops.count == 2 and sent == [(4321, signal.SIGINT)] * 2
    pool.stops(signal.SIGINT, None)
    assert sent == [(4321, signal.SIGINT)] * 2 + [(4321, signal.SIGKILL)]


def test_a_trial_process_stops_with_a_checkpoint_when_its_sweep_dies(tmp_path: Path) -> None:
    spec = tiny_trial(0, "schedule.frames=400000")
    run_dir = tmp_path / "trials" / spec.id
    ctx = local_pool.process_context()
    sweep_alive, sweep_end = ctx.Pipe(duplex=False)
    job = local_pool.start_trial_process(
        ctx, Job(spec.id, spec.config.model_dump(mode="json"), str(run_dir)), sweep_alive
    )
    try:
        _wait_for_checkpoint(run_dir)
        sweep_end.close()  # what the kernel does when the sweep process is SIGKILLed
        job.process.join(timeout=30)
        assert job.process.exitcode == 0
    finally:
        if job.process.is_alive():
            job.process.kill()
    status = read_status(run_dir) or {}
    assert status["status"] == "interrupted" and status["signal"] == "SIGTERM"
    assert status["checkpoint_frames"] == status["frames"] > 0
    assert lock_holder(run_dir) is None


# --------------------------------------------------------------------------- Ray


def test_the_ray_executor_runs_a_sweep_on_a_local_instance(
    tmp_path: Path, finished: dict[str, Any]
) -> None:
    import ray

    out = tmp_path / "sweep"
    trials = finished["trials"][:2]
    console = quiet()
    result = run_sweep("test", trials, out, SweepOptions(workers=2, executor="ray"), console)
    assert [o.status for o in result.outcomes] == ["finished", "finished"]
    assert "a local Ray instance" in output(console)
    assert not ray.is_initialized()  # the instance it started is shut down
    for spec in trials:
        assert numbers(out / "trials" / spec.id) == numbers(finished["out"] / "trials" / spec.id)


def test_ctrl_c_ends_a_ray_sweep_within_seconds_with_ray_quiet_on_the_terminal(
    tmp_path: Path,
) -> None:
    out = tmp_path / "sweep"
    trials = [tiny_trial(seed, "schedule.frames=400000") for seed in (0, 1)]
    # Its own process group, which the test's SIGINT reaches whole, as a terminal's Ctrl-C
    # reaches the sweep and the Ray processes it started. A home without ~/.ray: Ray's core
    # then logs that it made an authentication token, straight to file descriptor 2.
    home = {**os.environ, "HOME": str(tmp_path)}
    driver = _start_driver(tmp_path, trials, out, 2, "ray", start_new_session=True, env=home)
    try:
        for spec in trials:
            _wait_for_checkpoint(out / "trials" / spec.id, driver)
        pressed = time.monotonic()
        os.killpg(driver.pid, signal.SIGINT)
        text, _ = driver.communicate(timeout=60)
        took = time.monotonic() - pressed
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.communicate()
    assert driver.returncode == 130, text
    assert took < 15, f"{took:.1f} s from Ctrl-C to exit"  # measured 3.0-3.7 s on 2 cores
    for spec in trials:  # each checkpointed where it stopped
        status = read_status(out / "trials" / spec.id) or {}
        assert status["status"] == "interrupted" and status["signal"] == "SIGINT", status
        assert status["checkpoint_frames"] == status["frames"] > 0
    # Ray's own lines ("[2026-12-17 23:36:25,009 I 2879 2879] ...") stay in ray.log.
    assert not [line for line in text.splitlines() if line.startswith("[20")], text
    assert text.startswith("sweep test: 2 trials (2 to run) on a local Ray instance"), text
    assert "authentication token" in (out / "ray.log").read_text()


@pytest.mark.parametrize("deliveries", [1, 2], ids=["once", "twice-as-under-make"])
def test_sigterm_to_the_sweeps_process_group_interrupts_its_trials_not_fails_them(
    tmp_path: Path, deliveries: int
) -> None:
    """``timeout`` and batch schedulers signal the whole process group: the forkserver dies
    with it, and multiprocessing then reads each trial as ended (exit code 255) while it is
    still checkpointing. The sweep waits for the trials' own outcomes: interrupted. Under
    ``make`` the sweep gets the SIGTERM twice (make passes its own on): one request still, so
    each trial checkpoints where it stops (long update phases: a second request would stop
    them in one, from the checkpoint before)."""
    out = tmp_path / "sweep"
    long = ["schedule.frames=400000", "schedule.updates_per_episode=100"]
    trials = [tiny_trial(seed, *long) for seed in (0, 1)]
    driver = _start_driver(tmp_path, trials, out, 2, start_new_session=True)
    try:
        for spec in trials:
            _wait_for_checkpoint(out / "trials" / spec.id, driver)
        for delivery in range(deliveries):
            time.sleep(0.01 if delivery else 0)
            os.killpg(driver.pid, signal.SIGTERM)
        text, _ = driver.communicate(timeout=90)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.communicate()
    assert driver.returncode == 143, text  # 128 + SIGTERM, as etgl train exits on it
    assert "died" not in text and "failed" not in text, text
    assert not (out / "errors").exists() or not list((out / "errors").iterdir()), text
    for spec in trials:
        status = read_status(out / "trials" / spec.id) or {}
        assert status["status"] == "interrupted", status  # by the SIGINT the sweep forwards
        last_episode = csv_rows(out / "trials" / spec.id / "episodes.csv")[-1]
        assert status["checkpoint_frames"] == status["frames"] == int(last_episode["frames"]), (
            status
        )


def test_sigterm_to_a_sweep_running_its_trial_in_process_exits_143(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    trials = [tiny_trial(0, "schedule.frames=400000"), tiny_trial(1)]
    driver = _start_driver(tmp_path, trials, out, 1)  # --workers 1: the trial runs inside it
    try:
        _wait_for_checkpoint(out / "trials" / trials[0].id, driver)
        driver.send_signal(signal.SIGTERM)
        text, _ = driver.communicate(timeout=60)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.communicate()
    assert driver.returncode == 143, text
    assert "rerun the same command to resume: etgl test" in text, text
    status = read_status(out / "trials" / trials[0].id) or {}
    assert status["status"] == "interrupted" and status["signal"] == "SIGTERM", status


def test_a_ray_address_nobody_answers_is_refused_at_once_naming_it(tmp_path: Path) -> None:
    import time

    out = tmp_path / "sweep"
    options = SweepOptions(executor="ray", ray_address="127.0.0.1:1")  # loopback: refused
    start = time.perf_counter()
    with pytest.raises(UserError, match=r"Nothing answers at the Ray address 127\.0\.0\.1:1"):
        run_sweep("test", [tiny_trial(0)], out, options, quiet())
    assert time.perf_counter() - start < 30  # it hung for 9.5 minutes before
    assert not out.exists()


def test_a_sweep_folder_in_use_is_called_a_sweep_folder(tmp_path: Path) -> None:
    from etgl_cli.runfolder.lock import RunLock

    out = tmp_path / "sweep"
    out.mkdir()
    held = RunLock(out).acquire()  # another sweep, say
    try:
        with pytest.raises(UserError, match=r"The sweep folder '.*' is in use .* one sweep folder"):
            run_sweep("test", [tiny_trial(0)], out, SweepOptions(workers=1), quiet())
    finally:
        held.release()


# --------------------------------------------------------------------------- populations


def same_up_to_float_order(ours: Path, theirs: Path) -> None:
    """One trial run in a population and alone: the same episodes through warm-up (bit for
    bit) and the same update counts, the losses equal but for float reduction order."""
    a, b = numbers(ours), numbers(theirs)
    assert len(a["episodes"]) == len(b["episodes"])
    assert a["episodes"][:2] == b["episodes"][:2]  # 200 warm-up frames: no update yet
    for x, y in zip(a["metrics"], b["metrics"], strict=True):
        assert (x["frames"], x["updates"]) == (y["frames"], y["updates"])
        assert float(x["critic_loss"]) == pytest.approx(float(y["critic_loss"]), rel=1e-3)


@pytest.mark.parametrize(("workers", "population"), [(1, 3), (2, 2)])
def test_a_population_sweep_trains_each_trial_as_its_single_run(
    tmp_path: Path, finished: dict[str, Any], workers: int, population: int
) -> None:
    out = tmp_path / "sweep"
    trials = finished["trials"]
    options = SweepOptions(workers=workers, population=population)
    result = run_sweep("test", trials, out, options, quiet(), command=["etgl", "test"])
    assert [o.status for o in result.outcomes] == ["finished"] * 3
    stacked = [(read_status(out / "trials" / t.id) or {}).get("population") for t in trials]
    if population == 3:
        assert stacked == [["ddpg_s0", "ddpg_s1", "ddpg_s2"]] * 3
    else:  # 2 workers: s0 and s1 as one population, s2 alone
        assert stacked == [["ddpg_s0", "ddpg_s1"], ["ddpg_s0", "ddpg_s1"], None]
    for spec in trials:
        same_up_to_float_order(out / "trials" / spec.id, finished["out"] / "trials" / spec.id)
    # The plan is that of a sweep of single trials: any executor, any --population resumes it.
    assert json.loads((out / "sweep.json").read_text())["trials"] == finished["plan"]["trials"]
    again = run_sweep("test", trials, out, SweepOptions(workers=1), quiet())
    assert all(o.reused for o in again.outcomes)


def test_a_killed_population_sweep_rerun_resumes_its_members(
    tmp_path: Path, finished: dict[str, Any]
) -> None:
    out = tmp_path / "sweep"
    trials = [tiny_trial(seed, "schedule.frames=6000") for seed in range(2)]
    driver = _start_driver(tmp_path, trials, out, workers=1, population=2)
    _wait_for_checkpoint(out / "trials" / "ddpg_s1", driver)
    driver.kill()  # SIGKILL: both members stop wherever they are
    driver.wait()
    result = run_sweep("test", trials, out, SweepOptions(workers=1, population=2), quiet())
    assert [o.status for o in result.outcomes] == ["finished", "finished"]
    statuses = [read_status(out / "trials" / t.id) or {} for t in trials]
    assert [s.get("resumed", 0) for s in statuses] == [1, 1]  # from their checkpoints,
    assert [s.get("population") for s in statuses] == [["ddpg_s0", "ddpg_s1"]] * 2  # as one
    straight = tmp_path / "straight"
    run_sweep("test", trials, straight, SweepOptions(workers=1), quiet())
    for spec in trials:
        same_up_to_float_order(out / "trials" / spec.id, straight / "trials" / spec.id)


def test_a_population_the_algorithm_cannot_stack_is_refused_before_anything(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from etgl_cli import registry

    class OwnAlgorithm:
        pass

    trials = [tiny_trial(seed) for seed in range(2)]
    out = tmp_path / "sweep"
    with pytest.raises(UserError, match="--population 0: give 1"):
        run_sweep("test", trials, out, SweepOptions(workers=1, population=0), quiet())
    real_get = registry.get
    monkeypatch.setattr(
        registry,
        "get",
        lambda kind, name: (
            registry.Entry(kind, name, OwnAlgorithm)
            if kind == "algorithms"
            else real_get(kind, name)
        ),
    )
    with pytest.raises(UserError, match="Trial ddpg_s0 cannot; use --population 1"):
        run_sweep("test", trials, out, SweepOptions(workers=1, population=2), quiet())
    assert not out.exists()


def test_the_ray_executor_runs_a_population_as_one_task(
    tmp_path: Path, finished: dict[str, Any]
) -> None:
    out = tmp_path / "sweep"
    trials = finished["trials"][:2]
    options = SweepOptions(workers=2, executor="ray", population=2)
    result = run_sweep("test", trials, out, options, quiet())
    assert [o.status for o in result.outcomes] == ["finished", "finished"]
    assert (read_status(out / "trials" / trials[1].id) or {})["population"] == [
        "ddpg_s0",
        "ddpg_s1",
    ]
    for spec in trials:
        same_up_to_float_order(out / "trials" / spec.id, finished["out"] / "trials" / spec.id)


# --------------------------------------------------------------------------- the live view


def test_the_live_view_counts_what_it_lists_and_prints_no_markup(tmp_path: Path) -> None:
    """Every trial the header counts as running has its row (one started a moment after the
    last poll too), and the view reads the same when a line is printed with markup off while
    it is live (rich renders the live view inside that print)."""
    from etgl_cli.experiments.sweep_progress import SweepProgress

    trials = [tiny_trial(seed) for seed in range(3)]
    progress = SweepProgress("coverage", tmp_path / "sweep", trials, quiet(), live=False)
    progress.started("ddpg_s0")
    progress.render()  # polls: ddpg_s0 alone
    progress.started("ddpg_s1")  # within the poll interval
    console = Console(file=io.StringIO(), width=200, force_terminal=True, color_system=None)
    console.print(progress.render(), markup=False)
    shown = output(console)
    assert "[bold]" not in shown and "[/]" not in shown
    assert "sweep coverage: 0 done, 2 running, 0 failed, 1 left" in shown
    rows = [line.split()[0] for line in shown.splitlines()[2:] if line.strip()]
    assert rows == ["ddpg_s0", "ddpg_s1"]


def test_the_eta_counts_from_the_first_progress_not_from_the_workers_start_up(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A minute of start-up (forkserver, imports, envs) before the first frame: the ETA is
    the frames left over the rate since the first progress seen, not over the minute."""
    from etgl_cli.experiments import sweep_progress
    from etgl_cli.experiments.sweep_progress import SweepProgress

    trials = [tiny_trial(0)]  # 1,200 frames
    progress = SweepProgress("compare", tmp_path / "sweep", trials, quiet(), live=False)
    progress.started("ddpg_s0")
    progress.clock -= 60.0  # the sweep began a minute ago
    frames = {"now": 200}
    monkeypatch.setattr(sweep_progress, "_status_of", lambda run_dir: {"frames": frames["now"]})
    assert progress.eta_s() is None  # one sighting of progress: no rate yet
    time.sleep(1.0)  # past the poll interval
    frames["now"] = 400
    eta = progress.eta_s()
    # 200 frames in about a second, 800 left: about 4 s (from the sweep's start: 800 / (400 /
    # 61 s) = 122 s)
    assert eta is not None and 2.0 < eta < 8.0, eta
