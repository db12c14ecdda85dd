"""etgl train --seeds: K seeds of one config in one process, each member the single run of its
seed up to float reduction order, each with a run folder of its own that resumes alone."""

from __future__ import annotations

import csv
import signal
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from etgl_cli.cli import app
from etgl_cli.config import parse_set, resolve
from etgl_cli.errors import UserError
from etgl_cli.options import parse_seeds
from etgl_cli.population import Population
from etgl_cli.runfolder.checkpoints import load_checkpoint
from etgl_cli.runfolder.status import read_status

runner = CliRunner()
SETS = [
    "schedule.warmup=500",
    "schedule.eval_every=1000",
    "schedule.eval_episodes=2",
    "schedule.checkpoint_every=1000",
    "algo.hidden=[32, 32]",
]
ARGS = ["--env", "wallmaze", "--preset", "ddpg", "--frames", "3000", "--quiet"]
ARGS += [arg for s in SETS for arg in ("--set", s)]


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_each_member_is_the_single_run_of_its_seed_up_to_float_order(tmp_path: Path) -> None:
    pop = runner.invoke(app, ["train", *ARGS, "--seeds", "0..2", "--out", str(tmp_path / "pop")])
    assert pop.exit_code == 0, pop.output
    single = runner.invoke(app, ["train", *ARGS, "--seed", "1", "--out", str(tmp_path / "one")])
    assert single.exit_code == 0, single.output
    for seed in (0, 1, 2):  # a run folder each, as a single run leaves it
        member = tmp_path / "pop" / f"s{seed}"
        assert (read_status(member) or {})["status"] == "finished"
        assert (member / "summary.json").is_file() and (member / "checkpoint.pt").is_file()
    ours, theirs = (
        rows(tmp_path / "pop" / "s1" / "episodes.csv"),
        rows(tmp_path / "one" / "episodes.csv"),
    )
    assert len(ours) == len(theirs) == 30
    for a, b in zip(ours[:5], theirs[:5], strict=True):  # warm-up: no update yet, bit for bit
        assert a == b
    for a, b in zip(ours[5:12], theirs[5:12], strict=True):  # then float order only
        assert a["frames"] == b["frames"] and a["success"] == b["success"]
        assert float(a["final_x"]) == pytest.approx(float(b["final_x"]), abs=1e-3)
        assert float(a["final_y"]) == pytest.approx(float(b["final_y"]), abs=1e-3)
    first_ours = rows(tmp_path / "pop" / "s1" / "metrics.csv")[0]
    first_theirs = rows(tmp_path / "one" / "metrics.csv")[0]
    assert first_ours["updates"] == first_theirs["updates"] == "120"
    loss_ours, loss_theirs = float(first_ours["critic_loss"]), float(first_theirs["critic_loss"])
    assert loss_ours == pytest.approx(loss_theirs, rel=1e-4)
    # A member's folder is a single run's: it resumes alone, Adam state and all.
    more = runner.invoke(
        app, ["train", "--resume", str(tmp_path / "pop" / "s2"), "--frames", "3500", "--quiet"]
    )
    assert more.exit_code == 0, more.output
    assert int(rows(tmp_path / "pop" / "s2" / "metrics.csv")[-1]["frames"]) >= 3500


CLOCK_COLUMNS = {"wall_s", "fps"}  # what a run's CSVs measure of the machine, not the run


def run_numbers(run_dir: Path) -> dict[str, list[dict[str, str]]]:
    """Every number a run wrote (episodes, metrics), the clock's left out."""
    return {
        name: [
            {k: v for k, v in row.items() if k not in CLOCK_COLUMNS} for row in rows(run_dir / name)
        ]
        for name in ("episodes.csv", "metrics.csv")
    }


def test_a_member_whose_losses_go_non_finite_stops_alone(tmp_path: Path) -> None:
    """A real NaN in member 1's stacked critic: its losses go NaN and it stops (failed),
    while members 0 and 2 write the numbers of a population without the NaN, bit for bit
    (nothing of member 1's crosses into theirs: not through the batched matmuls, the summed
    loss, the masked Adam step nor the masked soft update once member 1 is stopped)."""
    config = resolve(
        set_data=parse_set([*SETS, "schedule.frames=2000"]), flag_data={"preset": "ddpg"}
    )
    clean_dirs = [tmp_path / "clean" / f"s{seed}" for seed in (0, 1, 2)]
    Population.start(config, [0, 1, 2], clean_dirs).run()
    dirs = [tmp_path / "nan" / f"s{seed}" for seed in (0, 1, 2)]
    population = Population.start(config, [0, 1, 2], dirs)
    critic = population.stacked.stacks.critic
    with torch.no_grad():  # member 1's rows of the critic's output layer
        critic.weights[-1][critic.member_rows(1)] = float("nan")
    results = population.run()
    assert [r.run_dir for r in results] == [dirs[0], dirs[2]]  # the others went on
    status = read_status(dirs[1]) or {}
    assert status["status"] == "failed" and "non-finite" in status["error"], status
    assert list(population.failed) == [dirs[1]]
    for run_dir, clean in ((dirs[0], clean_dirs[0]), (dirs[2], clean_dirs[2])):
        assert (read_status(run_dir) or {})["status"] == "finished"
        assert run_numbers(run_dir) == run_numbers(clean)
    # member 1 stopped in its first update phase, after its warm-up's episodes
    warmup = run_numbers(dirs[1])["episodes.csv"]
    assert warmup and warmup == run_numbers(clean_dirs[1])["episodes.csv"][: len(warmup)]


def test_bad_populations_are_refused_with_one_paragraph(tmp_path: Path, monkeypatch) -> None:
    for args, words in (
        (["--seeds", "0..2", "--seed", "1"], "give one of them"),
        (["--seeds", "two"], "is not a list of seeds"),
        (["--seeds", "0,0"], "a seed is given twice"),
        (["--device", "cuda"], "a single run's update stays on the CPU"),
        (["--seeds", "0,1", "--device", "tpu"], "give one of cpu, cuda"),
        *(
            [(["--seeds", "0,1", "--device", "cuda"], "sees no CUDA GPU on this machine")]
            if not torch.cuda.is_available()
            else []
        ),
    ):
        result = runner.invoke(app, ["train", *ARGS, *args, "--out", str(tmp_path / "p")])
        assert result.exit_code == 2, (args, result.output)
        assert words in " ".join(result.output.split()), (args, result.output)
        assert not (tmp_path / "p").exists()
    assert parse_seeds("0..3") == [0, 1, 2, 3] and parse_seeds("0,3,5") == [0, 3, 5]
    assert parse_seeds("7") == [7]  # one number: that one seed, as in every command
    # An algorithm (a plugin's, say) without a stacked update is refused before anything.
    from etgl_cli import population, registry

    class OwnAlgorithm:
        pass

    config = resolve(set_data=parse_set(SETS), flag_data={"preset": "ddpg"})
    monkeypatch.setattr(
        registry, "get", lambda kind, name: registry.Entry(kind, name, OwnAlgorithm)
    )
    with pytest.raises(UserError, match="exists for DDPG, SAC, TD3"):
        population.check_population(config, [0, 1])
    with pytest.raises(UserError):
        parse_seeds("-1..2")


def test_ctrl_c_checkpoints_every_member_and_each_resumes(tmp_path: Path) -> None:
    import os
    import signal
    import threading
    import time

    from etgl_cli.trial_stops import TrialInterrupted

    sets = [*SETS, "schedule.frames=200000", "schedule.checkpoint_every=600"]
    config = resolve(set_data=parse_set(sets), flag_data={"preset": "ddpg"})
    dirs = [tmp_path / "pop" / f"s{seed}" for seed in (0, 1)]
    population = Population.start(config, [0, 1], dirs)

    def press_ctrl_c_after_a_checkpoint() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if all((read_status(d) or {}).get("checkpoint_frames") for d in dirs):
                break
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGINT)

    presser = threading.Thread(target=press_ctrl_c_after_a_checkpoint)
    presser.start()
    with pytest.raises(TrialInterrupted) as stop:
        population.run()
    presser.join()
    assert stop.value.exit_code == 130
    for run_dir in dirs:  # every member stopped where it was, with a checkpoint there
        status = read_status(run_dir) or {}
        assert status["status"] == "interrupted" and status["signal"] == "SIGINT", status
        assert status["checkpoint_frames"] == status["frames"] > 0
        last = rows(run_dir / "episodes.csv")[-1]
        assert int(last["frames"]) == status["frames"]
    # The population folder resumes as one population; a member's folder resumes alone.
    both = runner.invoke(app, ["train", "--resume", str(tmp_path / "pop"), "--frames", "3000"])
    assert both.exit_code == 0, both.output
    assert "a population of 2 seeds" in both.output
    table = rows(tmp_path / "pop" / "population.csv")  # the printed table, saved
    assert [(r["seed"], int(r["frames"]) >= 3000) for r in table] == [("0", True), ("1", True)]
    for run_dir in dirs:
        status = read_status(run_dir) or {}
        assert status["status"] == "finished" and status["frames"] >= 3000
        assert status["resumed"] == 1 and status["population"] == ["s0", "s1"]
    more = runner.invoke(app, ["train", "--resume", str(dirs[0]), "--frames", "3500", "--quiet"])
    assert more.exit_code == 0, more.output
    assert "population" not in (read_status(dirs[0]) or {})


def test_a_folder_of_runs_of_different_configs_is_not_resumed_as_a_population(
    tmp_path: Path,
) -> None:
    from etgl_cli.trial import Trial

    for name, extra in (("s0", "algo.tau=0.01"), ("s1", "algo.tau=0.5")):
        config = resolve(set_data=parse_set([*SETS, extra]), flag_data={"preset": "ddpg"})
        Trial.start(config, tmp_path / "runs" / name).folder.release()
    result = runner.invoke(app, ["train", "--resume", str(tmp_path / "runs")])
    assert result.exit_code == 2, result.output
    assert "hold runs of different configs" in " ".join(result.output.split())


def test_a_member_whose_folder_cannot_be_written_stops_alone_and_the_cli_exits_1(
    tmp_path: Path, monkeypatch
) -> None:
    import errno

    import etgl_cli.runfolder.folder as run_folder

    real_write = run_folder.write_checkpoint
    broken = tmp_path / "pop" / "s1"

    def full_for_s1(run_dir, state):
        if Path(run_dir) == broken:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(run_dir, state)

    monkeypatch.setattr(run_folder, "write_checkpoint", full_for_s1)
    result = runner.invoke(app, ["train", *ARGS, "--seeds", "0..2", "--out", str(tmp_path / "pop")])
    assert result.exit_code == 1, result.output
    text = " ".join(result.output.split())
    assert "No space left on device" in text and "Traceback" not in result.output
    status = read_status(broken) or {}
    assert status["status"] == "failed" and str(broken) in status["error"]
    for seed in (0, 2):  # the others finished, their own folders named nowhere in an error
        member = tmp_path / "pop" / f"s{seed}"
        assert (read_status(member) or {})["status"] == "finished"
        assert (member / "summary.json").is_file()


def test_a_member_that_fails_to_start_leaves_no_half_made_folder(
    tmp_path: Path, monkeypatch
) -> None:
    import etgl_cli.trial_checks as trial_checks

    real_build = trial_checks.build_components
    calls = {"n": 0}

    def second_fails(config):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("a build that fails on the second member")
        return real_build(config)

    monkeypatch.setattr(trial_checks, "build_components", second_fails)
    config = resolve(set_data=parse_set(SETS), flag_data={"preset": "ddpg"})
    dirs = [tmp_path / f"s{seed}" for seed in (0, 1, 2)]
    with pytest.raises(RuntimeError, match="second member"):
        Population.start(config, [0, 1, 2], dirs)
    left = [p.name for p in tmp_path.rglob("*") if p.is_file()]
    assert set(left) <= {".lock"}, left  # no config.toml, run.json: no half-made run
    monkeypatch.setattr(trial_checks, "build_components", real_build)
    again = Population.start(config, [0, 1, 2], dirs)  # the folders are free again
    assert [t.run_dir for t in again.trials] == dirs
    for trial in again.trials:
        trial.folder.discard()


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_a_td3_or_sac_population_member_is_the_single_run_of_its_seed(
    tmp_path: Path, algo: str
) -> None:
    args = [*ARGS, "--algo", algo]
    pop = runner.invoke(app, ["train", *args, "--seeds", "0,1", "--out", str(tmp_path / "pop")])
    assert pop.exit_code == 0, pop.output
    single = runner.invoke(app, ["train", *args, "--seed", "1", "--out", str(tmp_path / "one")])
    assert single.exit_code == 0, single.output
    ours = rows(tmp_path / "pop" / "s1" / "episodes.csv")
    theirs = rows(tmp_path / "one" / "episodes.csv")
    assert len(ours) == len(theirs) == 30
    assert ours[:5] == theirs[:5]  # warm-up: bit for bit
    for a, b in zip(ours[5:12], theirs[5:12], strict=True):  # then float order only
        assert a["frames"] == b["frames"] and a["success"] == b["success"]
        assert float(a["final_x"]) == pytest.approx(float(b["final_x"]), abs=1e-3)
    first_ours = rows(tmp_path / "pop" / "s1" / "metrics.csv")[0]
    first_theirs = rows(tmp_path / "one" / "metrics.csv")[0]
    assert first_ours["updates"] == first_theirs["updates"] == "120"
    for loss in ("critic_loss", "actor_loss"):
        assert float(first_ours[loss]) == pytest.approx(float(first_theirs[loss]), rel=1e-4)


POP_SETS = [*SETS, "schedule.frames=2000", "schedule.eval_episodes=3"]


def _same_members(a: Path, b: Path) -> None:
    from test_durable import rows as untimed_rows

    for seed in (0, 1):
        for name in ("episodes.csv", "metrics.csv"):
            assert untimed_rows(a / f"s{seed}" / name) == untimed_rows(b / f"s{seed}" / name)


@pytest.fixture(scope="module")
def straight_population(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("straight-population")
    config = resolve(set_data=parse_set(POP_SETS), flag_data={"preset": "ddpg"})
    Population.start(config, [0, 1], [out / "s0", out / "s1"]).run()
    return out


def _resume_population(out: Path) -> None:
    from etgl_cli.population import run_or_resume_population
    from etgl_cli.runfolder.run_config import load_run_config

    members = [(load_run_config(out / f"s{seed}"), out / f"s{seed}") for seed in (0, 1)]
    outcomes, stopped = run_or_resume_population(members)
    assert stopped is None and len(outcomes) == 2


def test_a_signal_in_one_members_evaluation_checkpoints_every_member(
    straight_population: Path, tmp_path: Path
) -> None:
    from test_durable import _signal_on

    from etgl_cli.trial_stops import TrialInterrupted

    config = resolve(set_data=parse_set(POP_SETS), flag_data={"preset": "ddpg"})
    dirs = [tmp_path / "s0", tmp_path / "s1"]
    population = Population.start(config, [0, 1], dirs)
    second = population.trials[1]  # its first evaluation is cut 20 steps in
    _signal_on(second.comps.eval_env, "step", lambda: True, 20, signal.SIGTERM, second.folder)
    with pytest.raises(TrialInterrupted) as stop:
        population.run()
    assert stop.value.exit_code == 143
    for run_dir in dirs:  # each checkpointed at the boundary: s0 after its evaluation, s1 before
        status = read_status(run_dir) or {}
        assert status["status"] == "interrupted" and status["signal"] == "SIGTERM", status
        assert status["checkpoint_frames"] == status["frames"] > 0
    assert len(rows(dirs[0] / "metrics.csv")) == 1 and not rows(dirs[1] / "metrics.csv")
    _resume_population(tmp_path)
    _same_members(straight_population, tmp_path)


def test_a_signal_in_a_long_stacked_update_stops_every_member_at_once(
    straight_population: Path, tmp_path: Path, monkeypatch
) -> None:
    from etgl_cli import signals
    from etgl_cli.trial_stops import TrialInterrupted

    monkeypatch.setattr(signals, "STOP_GRACE_S", 0.0)  # any rest of a phase is too long
    config = resolve(set_data=parse_set(POP_SETS), flag_data={"preset": "ddpg"})
    dirs = [tmp_path / "s0", tmp_path / "s1"]
    population = Population.start(config, [0, 1], dirs)
    update, calls = population.stacked.update, [0]

    def signal_in_the_phase_after_the_first_checkpoint(targets):
        calls[0] += 1
        if population.trials[0].folder.checkpoint_frames and population.signals.received is None:
            population.signals.received, population.signals.at = signal.SIGINT, 0.0
        return update(targets)

    population.stacked.update = signal_in_the_phase_after_the_first_checkpoint
    with pytest.raises(TrialInterrupted) as stop:
        population.run()
    assert stop.value.exit_code == 130 and not stop.value.checkpointed
    for run_dir in dirs:  # none checkpointed mid-phase: each resumes from its last one
        status = read_status(run_dir) or {}
        assert status["status"] == "interrupted" and status["signal"] == "SIGINT", status
        loop = load_checkpoint(run_dir).state["loop"]
        assert loop["frames"] == status["checkpoint_frames"] > 0
        assert len(rows(run_dir / "episodes.csv")) > loop["csv_rows"]["episodes.csv"]
    _resume_population(tmp_path)
    _same_members(straight_population, tmp_path)


def test_a_members_budget_is_its_single_runs(tmp_path: Path) -> None:
    """--frames N: a run ends at the first episode boundary at or past N, a member as its single
    run of that seed. Seed 3 here succeeds in episode 29 (33 frames, 2,800 -> 2,833)."""
    args = ["--env", "wallmaze", "--preset", "ddpg", "--frames", "2810", "--quiet"]
    for setting in ("env.goal=[1.5, 1.5]", "schedule.warmup=1000", *SETS[1:]):
        args += ["--set", setting]
    pop = runner.invoke(app, ["train", *args, "--seeds", "3,4", "--out", str(tmp_path / "pop")])
    assert pop.exit_code == 0, pop.output
    single = runner.invoke(app, ["train", *args, "--seed", "3", "--out", str(tmp_path / "one")])
    assert single.exit_code == 0, single.output
    member, alone = tmp_path / "pop" / "s3", tmp_path / "one"
    frames = [int(rows(d / "episodes.csv")[-1]["frames"]) for d in (member, alone)]
    assert frames == [2833, 2833]  # past 2,810: the episode under way ends
    assert (read_status(member) or {})["frames"] == (read_status(alone) or {})["frames"] == 2833
    table = {r["seed"]: int(r["frames"]) for r in rows(tmp_path / "pop" / "population.csv")}
    assert table["3"] == 2833 and table["4"] >= 2810


def test_one_handler_for_all_sessions_and_signals_after_the_second_are_ignored() -> None:
    from etgl_cli.signals import StopSignal

    stop, before = StopSignal(), signal.getsignal(signal.SIGINT)
    with stop.catching():
        handler = signal.getsignal(signal.SIGINT)
        with stop.catching():  # a member's session inside the population's: the same handler
            assert signal.getsignal(signal.SIGINT) == handler
        assert signal.getsignal(signal.SIGINT) == handler  # still set for the other members
        handler(signal.SIGTERM, None)  # the first: the work stops at its next safe point
        assert stop.received == signal.SIGTERM and not stop.stopping_at_once
        with pytest.raises(KeyboardInterrupt):  # the second: at once
            handler(signal.SIGINT, None)
        handler(signal.SIGINT, None)  # any later one: the stop under way is not cut short
        assert stop.received == signal.SIGINT and stop.stopping_at_once
    assert signal.getsignal(signal.SIGINT) == before  # in-process: the handlers come back


def _press_ctrl_c(proc, presses: int | None) -> None:
    """SIGINT ``presses`` times in quick succession (None: every few ms until it ends)."""
    import time

    sent, deadline = 0, time.monotonic() + 30
    while proc.poll() is None and (presses is None or sent < presses):
        proc.send_signal(signal.SIGINT)
        sent += 1
        time.sleep(0.005)
        assert time.monotonic() < deadline, "Ctrl-C did not stop the population"


def test_a_population_into_a_pipe_prints_plain_progress_lines_and_quiet_none(
    tmp_path: Path,
) -> None:
    """A real population process with its output to a pipe: a plain population line after
    each evaluation round (the members' frames together, their eval success), none with
    --quiet."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith(("FORCE_COLOR", "TTY_"))}
    tiny = ["--env", "wallmaze", "--preset", "ddpg", "--frames", "600", "--eval-every", "300"]
    tiny += ["--set", "schedule.warmup=100", "--set", "algo.hidden=[32, 32]", "--seeds", "0..1"]
    command = [sys.executable, "-m", "etgl_cli", "train", *tiny]
    piped = subprocess.run(
        [*command, "--out", str(tmp_path / "a")], capture_output=True, text=True, env=env
    )
    assert piped.returncode == 0, piped.stderr
    lines = [line for line in piped.stdout.splitlines() if line.startswith("population ")]
    assert [line.split(", ")[:2] for line in lines] == [
        ["population 600/1,200 frames (50.0%)", "2 members (2 running)"],
        ["population 1,200/1,200 frames (100.0%)", "2 members (0 running)"],
    ], piped.stdout
    assert "frames/s, eval success mean 0.00 (min 0.00, max 0.00)" in lines[0]
    quiet = subprocess.run(
        [*command, "--out", str(tmp_path / "b"), "--quiet"], capture_output=True, text=True, env=env
    )
    assert quiet.returncode == 0, quiet.stderr
    assert "frames (" not in quiet.stdout + quiet.stderr and "members (" not in quiet.stdout


@pytest.mark.parametrize("presses", [2, None], ids=["twice", "until-it-ends"])
def test_every_member_says_interrupted_after_any_number_of_ctrl_c(
    tmp_path: Path, presses: int | None
) -> None:
    """A real population process: every member's run.json says interrupted however many times
    Ctrl-C is pressed (none is left "running"), and the process exits 130 with no traceback."""
    import subprocess
    import sys
    import time

    out = tmp_path / "pop"
    dirs = [out / f"s{seed}" for seed in (0, 1, 2)]
    cmd = [sys.executable, "-m", "etgl_cli.cli", "train", *ARGS, "--frames", "200000"]
    cmd += ["--seeds", "0..2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120  # every member some episodes in
        while proc.poll() is None and time.monotonic() < deadline:
            files = [d / "episodes.csv" for d in dirs]
            if all(f.is_file() and len(f.read_text().splitlines()) > 3 for f in files):
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()[1]
        _press_ctrl_c(proc, presses)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    statuses = {d.name: (read_status(d) or {}).get("status") for d in dirs}
    assert statuses == dict.fromkeys(statuses, "interrupted"), statuses
    assert proc.returncode == 130 and "Traceback" not in err, err


@pytest.mark.parametrize(
    ("checkpointed", "expected"),
    [
        (True, "interrupted (SIGINT), every member checkpointed (s0 at 23,000 frames); resume"),
        (False, "interrupted (SIGTERM) at once, before the next checkpoint: each member resumes "),
    ],
)
def test_an_interrupted_population_says_what_a_resume_keeps(
    tmp_path: Path, checkpointed: bool, expected: str
) -> None:
    """The population's line keeps what the member's stop says a resume keeps (it was cut at
    the first ';', dropping "resume from its last checkpoint")."""
    import io
    import signal as signals

    from rich.console import Console

    from etgl_cli.population_stops import say_interrupted
    from etgl_cli.trial_stops import TrialInterrupted

    signum = signals.SIGINT if checkpointed else signals.SIGTERM
    stop = TrialInterrupted(signum, tmp_path / "s0", 23_000, checkpointed, 20_000)
    buffer = io.StringIO()
    code = say_interrupted(stop, tmp_path, Console(file=buffer, width=400), [tmp_path / "s0"])
    text = " ".join(buffer.getvalue().split())
    assert code == 128 + signum
    assert text.startswith(expected), text
    assert text.endswith(f"resume the population with: etgl train --resume {tmp_path}"), text
