"""Schedule options of the loop: updates per frames (SAC's 'every 12 steps') and who acts
during warm-up."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from etgl_cli.config import parse_set, resolve
from etgl_cli.trial import Trial


def _config(*settings: str, preset: str = "etgl-model"):
    base = ["schedule.eval_episodes=1", "buffer.beta_capacity=5000", "buffer.e_capacity=1000"]
    if preset == "ddpg":
        base = ["schedule.eval_episodes=1", "buffer.capacity=5000"]
    return resolve(set_data=parse_set([*base, *settings]), flag_data={"preset": preset})


def test_update_every_runs_one_update_per_that_many_stored_frames(tmp_path):
    # Wall-maze episodes of an untrained agent run to the 100-step limit: after episode E,
    # floor(100 E / 12) updates in all (the remainder carries over): 6 episodes -> 50.
    config = _config(
        "schedule.frames=600",
        "schedule.warmup=0",
        "schedule.update_every=12",
        "schedule.eval_every=600",
        preset="ddpg",
    )
    result = Trial.start(config, tmp_path / "run").run()
    assert result.episodes == 6 and result.frames == 600
    assert result.updates == 50


def _episodes(run_dir):
    with (run_dir / "episodes.csv").open() as f:
        return list(csv.DictReader(f))


def test_warmup_acting_actor_takes_the_noiseless_actor_and_never_asks_the_explorer(tmp_path):
    settings = ["schedule.frames=500", "schedule.warmup=600", "schedule.eval_every=500"]
    settings.append("schedule.updates_per_episode=0")  # warm-up only, on purpose
    actor = Trial.start(
        _config(*settings, "schedule.warmup_acting=actor"), tmp_path / "actor"
    ).run()
    explorer = Trial.start(_config(*settings), tmp_path / "explorer").run()
    assert actor.updates == explorer.updates == 0
    by_actor, by_explorer = _episodes(tmp_path / "actor"), _episodes(tmp_path / "explorer")
    # No decision was asked of epsilon_t-greedy: epsilon never decayed.
    assert {row["epsilon"] for row in by_actor} == {"1.0"}
    assert float(by_explorer[-1]["epsilon"]) < 1.0
    # The same deterministic actor from Wall-maze's start (jittered by a few hundredths):
    # every episode ends at nearly the same place; the explorer's episodes spread out.
    assert _spread(by_actor) < 0.05
    assert _spread(by_explorer) > 0.5


def _spread(rows) -> float:
    xy = np.array([[float(r["final_x"]), float(r["final_y"])] for r in rows])
    return float(np.linalg.norm(xy - xy.mean(axis=0), axis=1).max())


def test_an_eval_interval_shorter_than_an_episode_evaluates_once_per_boundary(tmp_path):
    # Wall-maze episodes of an untrained agent run to the 100-step limit: with an evaluation
    # due every 30 frames, each boundary is one evaluation (at 100, 200, ... frames), not 3-4.
    config = _config(
        "schedule.frames=600",
        "schedule.warmup=600",
        "schedule.updates_per_episode=0",  # no update: evaluations alone
        "schedule.eval_every=30",
        preset="ddpg",
    )
    result = Trial.start(config, tmp_path / "run").run()
    assert result.episodes == 6
    with (tmp_path / "run" / "metrics.csv").open() as f:
        frames = [int(r["frames"]) for r in csv.DictReader(f)]
    assert frames == [100, 200, 300, 400, 500, 600]


def test_eval_actor_target_evaluates_the_averaged_actor_and_leaves_training_alone(tmp_path):
    runs, calls = {}, {}
    for actor in ("online", "target"):
        config = _config(
            "schedule.frames=1500",
            "schedule.warmup=300",
            "schedule.eval_every=500",
            "schedule.eval_episodes=2",
            f"schedule.eval_actor={actor}",
            preset="ddpg",
        )
        trial = Trial.start(config, tmp_path / actor)
        algo, calls[actor] = trial.comps.algo, []
        real = algo.target_policy
        algo.target_policy = lambda real=real, seen=calls[actor]: seen.append(1) or real()
        trial.run()
        runs[actor] = tmp_path / actor
    assert _episodes(runs["online"]) == _episodes(runs["target"])  # training is the same
    assert len(calls["online"]) == 0 and len(calls["target"]) == 3  # one per evaluation


def test_target_policy_acts_with_the_target_actor(tmp_path):
    import torch

    config = _config(
        "schedule.frames=300", "schedule.warmup=100", "schedule.eval_every=300", preset="ddpg"
    )
    trial = Trial.start(config, tmp_path / "run")
    algo = trial.comps.algo
    obs, _ = trial.comps.eval_env.reset(seed=0)
    with torch.no_grad():
        for p in algo.actor.parameters():
            p.add_(0.5)  # the online actor moves away; the target stays where it was
    x = torch.from_numpy(np.concatenate([obs["observation"], obs["desired_goal"]]))[None]
    expected = algo.actor_target(x.float())[0].detach().numpy()
    assert np.allclose(algo.target_policy()(obs), expected, atol=1e-6)
    assert not np.allclose(algo.target_policy()(obs), algo.actor(x.float())[0].detach().numpy())
    trial.lock.release()


def test_eval_actor_target_is_refused_where_there_is_no_target_actor(tmp_path):
    from etgl_cli.errors import UserError

    config = resolve(
        set_data=parse_set(["schedule.eval_actor=target", "buffer.capacity=5000"]),
        flag_data={"preset": "sac"},
    )
    with pytest.raises(UserError, match="needs an algorithm with a target actor"):
        Trial.start(config, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_decay_on_every_step_also_decays_epsilon_on_actor_warm_up_and_evaluation_steps(
    tmp_path, monkeypatch
):
    """The authors' get_action decays epsilon on every call: warm-up and evaluation steps too."""
    import etgl_cli.trial as trial_module
    from etgl_cli import evaluation
    from etgl_plugins.explorers.options import OptionExplorer

    told: list[int] = []
    evaluated: list[int] = []
    real_other_steps, real_evaluate = OptionExplorer.other_steps, evaluation.evaluate

    def other_steps(self, steps):
        told.append(steps)
        real_other_steps(self, steps)

    def evaluate(*args, **kwargs):
        result = real_evaluate(*args, **kwargs)
        evaluated.append(result[2])
        return result

    monkeypatch.setattr(OptionExplorer, "other_steps", other_steps)
    monkeypatch.setattr(trial_module, "evaluate", evaluate)
    settings = [
        "schedule.frames=400",
        "schedule.warmup=150",
        "schedule.warmup_acting=actor",
        "schedule.eval_every=200",
        "explorer.decay=0.99",
    ]
    for decay_on in ("every-step", "decisions"):
        told.clear()
        evaluated.clear()
        trial = Trial.start(
            _config(*settings, f"explorer.decay_on={decay_on}"), tmp_path / decay_on
        )
        trial.run()
        explorer = trial.comps.explorer
        # 150 warm-up steps by the actor (the first episode's 100, then 50), then each evaluation
        assert told[:2] == [100, 50] and told[2:] == evaluated and len(evaluated) == 2
        steps = explorer.decisions + (sum(told) if decay_on == "every-step" else 0)
        expected = 1.0
        for _ in range(steps):
            expected = max(expected * 0.99, 0.01)
        assert explorer.epsilon == expected


# --------------------------------------------------------------------------- a schedule that fits


def test_a_run_shorter_than_its_warm_up_or_evaluation_interval_is_refused(tmp_path):
    """The main job's config at 5,000 frames (warm-up 20k, evaluation every 25k) would make no
    update and evaluate once: exit 2, one paragraph with the numbers and the flags that fix
    it, no run folder."""
    from typer.testing import CliRunner

    from etgl_cli.cli import app

    out = tmp_path / "run"
    args = ["train", "--config", "examples/configs/quickstart-umaze.toml", "--frames", "5000"]
    result = CliRunner().invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert "Traceback" not in text and "\n\n" not in result.output.strip()
    for fact in ("5,000 frames", "schedule.warmup = 20,000", "train nothing", "25,000"):
        assert fact in text, fact
    for fix in ("--frames 50000", "--set schedule.warmup=500", "--set schedule.eval_every=500"):
        assert fix in text, fix
    assert not out.exists()
    # The flags it names make the same run fit: it starts (checked, not trained, here).
    fixed = _config("schedule.frames=5000", "schedule.warmup=500", "schedule.eval_every=500")
    Trial.start(fixed, tmp_path / "fixed").lock.release()


@pytest.mark.parametrize(
    ("warmup", "eval_every", "updates", "refused"),
    [
        (500, 500, "schedule.updates_per_episode=10", ["warm-up"]),
        (499, 500, "schedule.updates_per_episode=10", []),
        (100, 501, "schedule.updates_per_episode=10", ["evaluation"]),
        (900, 900, "schedule.update_every=10", ["warm-up", "evaluation"]),
        # Exploration alone (etgl coverage --pure): no update is asked for, none is missed.
        (500, 500, "schedule.updates_per_episode=0", []),
    ],
)
def test_which_schedules_fit_their_frames(warmup, eval_every, updates, refused):
    from etgl_cli.config import schedule_misfits

    settings = [f"schedule.warmup={warmup}", f"schedule.eval_every={eval_every}", updates]
    schedule = _config("schedule.frames=500", *settings).schedule
    found = " ".join(text for text, _ in schedule_misfits(schedule))
    assert [w for w in ("warm-up", "evaluation") if w in found] == refused


def test_a_sweep_whose_trials_would_train_nothing_is_refused_and_quick_fits_it():
    from etgl_cli.errors import UserError
    from etgl_cli.experiments import plan as cmp
    from etgl_cli.experiments.methods import parse_methods

    def plan(quick: bool) -> cmp.ExperimentPlan:
        methods = parse_methods("ddpg", {})
        return cmp.ExperimentPlan("compare", "wallmaze", methods, 1, 3000, quick)

    with pytest.raises(UserError) as err:
        cmp.build_trials(plan(quick=False))  # the thesis's 200k warm-up at 3,000 frames
    text = str(err.value)
    assert "Method 'ddpg' on wallmaze" in text and "--quick" in text and "200,000" in text
    (trial,) = cmp.build_trials(plan(quick=True))
    assert trial.config.schedule.warmup == 300 and trial.config.schedule.eval_every == 100
