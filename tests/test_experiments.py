"""etgl ablate / compare / report / plot: statistics by hand, the quick protocol, the plans,
end-to-end runs on tiny budgets, and bad input (exit 2, one paragraph, nothing written)."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from etgl_cli import config as cfg
from etgl_cli.cli import app
from etgl_cli.errors import UserError
from etgl_cli.experiments import cost as cost_
from etgl_cli.experiments import curves as curves_
from etgl_cli.experiments import methods as methods_
from etgl_cli.experiments import plan as cmp
from etgl_cli.experiments import plot as plt_
from etgl_cli.experiments import report as rep
from etgl_cli.experiments import runs as runs_
from etgl_cli.experiments import stats
from etgl_cli.experiments.methods import registered_studies
from etgl_cli.runfolder.run_config import load_run_config

HAS_RLIABLE = stats.default_backend() == "rliable"
BACKENDS = [
    "numpy",
    pytest.param("rliable", marks=pytest.mark.skipif(not HAS_RLIABLE, reason="no rliable")),
]
# Tiny budgets: a few evaluations of one episode each.
TINY = ["--quick", "--frames", "1500", "--seeds", "0..1", "--workers", "1", "--no-live"]
TINY += ["--set", "schedule.eval_episodes=1"]


def invoke(args: list[str]):
    return CliRunner().invoke(app, args)


def one_paragraph(output: str) -> str:
    text = output.strip()
    assert "Traceback" not in text
    assert "\n\n" not in text, text  # one paragraph
    return " ".join(text.split())


@pytest.fixture(autouse=True)
def few_resamples(monkeypatch):
    """The tables' bootstraps with 200 resamples (2,000 by default): same code, less time."""
    monkeypatch.setattr(stats, "BOOTSTRAP_REPS", 200)


# --------------------------------------------------------------------------- statistics


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        # n = 10: drop int(2.5) = 2 at each end -> mean(0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
        ([0, 0.2, 0.4, 0.6, 0.8, 1.0, 0.1, 0.3, 0.5, 0.7], 0.45),
        # n = 8: drop 2 at each end of 0, .1, .2, .4, .6, .8, .9, 1 -> mean(.2, .4, .6, .8)
        ([0, 0.2, 0.4, 0.6, 0.8, 1.0, 0.1, 0.9], 0.5),
        ([0.0, 0.0, 1.0], 1 / 3),  # n = 3: int(0.75) = 0 dropped: the mean
        ([0.3], 0.3),
    ],
)
@pytest.mark.parametrize("backend", BACKENDS)
def test_iqm_by_hand(values, expected, backend) -> None:
    assert stats.iqm(values) == pytest.approx(expected)
    interval = stats.iqm_intervals(np.array(values)[:, None], reps=200, backend=backend)[0]
    assert interval.point == pytest.approx(expected)
    assert interval.low <= interval.point <= interval.high


@pytest.mark.parametrize("backend", BACKENDS)
def test_equal_scores_give_a_zero_width_interval(backend) -> None:
    scores = np.full((5, 3), 0.4)
    for interval in stats.iqm_intervals(scores, reps=300, backend=backend):
        assert (interval.point, interval.low, interval.high) == pytest.approx((0.4, 0.4, 0.4))


@pytest.mark.parametrize("backend", BACKENDS)
def test_two_runs_interval_is_the_whole_range(backend) -> None:
    # Resamples of (0, 1): IQM (= mean for n = 2) 0 with p 1/4, 0.5 with p 1/2, 1 with p 1/4;
    # the 2.5% and 97.5% percentiles are 0 and 1.
    interval = stats.iqm_intervals([[0.0], [1.0]], reps=2000, backend=backend)[0]
    assert (interval.point, interval.low, interval.high) == pytest.approx((0.5, 0.0, 1.0))


@pytest.mark.parametrize("backend", BACKENDS)
def test_intervals_are_reproducible_and_leave_numpys_global_state_alone(backend) -> None:
    scores = np.random.default_rng(7).random((9, 2))
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    first = stats.iqm_intervals(scores, reps=300, seed=4, backend=backend)
    assert np.array_equal(np.random.get_state()[1], before)
    assert stats.iqm_intervals(scores, reps=300, seed=4, backend=backend) == first
    for column, interval in enumerate(first):
        assert interval.point == pytest.approx(stats.iqm(scores[:, column]))
        assert interval.low < interval.point < interval.high


@pytest.mark.skipif(not HAS_RLIABLE, reason="no rliable")
def test_the_two_backends_agree_up_to_monte_carlo_error() -> None:
    scores = np.random.default_rng(3).random((10, 3))
    a = stats.iqm_intervals(scores, reps=2000, backend="rliable")
    b = stats.iqm_intervals(scores, reps=2000, backend="numpy")
    for x, y in zip(a, b, strict=True):
        assert x.point == y.point
        assert abs(x.low - y.low) < 0.05 and abs(x.high - y.high) < 0.05


def test_probability_of_improvement_by_hand() -> None:
    # pairs (x, y): 0.8 beats 0.5 twice, loses to 0.9; 0.2 loses three times -> 2 / 6
    assert stats.probability_of_improvement([0.2, 0.8], [0.5, 0.5, 0.9]) == pytest.approx(1 / 3)
    # a tie counts one half: (0.5 vs 0.5) 0.5 + (1 vs 0.5) 1 -> 1.5 / 2
    assert stats.probability_of_improvement([0.5, 1.0], [0.5]) == pytest.approx(0.75)
    x, y = [0.1, 0.4, 0.4, 0.9], [0.4, 0.2, 0.7]
    assert stats.probability_of_improvement(x, y) + stats.probability_of_improvement(
        y, x
    ) == pytest.approx(1.0)
    if HAS_RLIABLE:
        from rliable import metrics

        rl = metrics.probability_of_improvement(np.array(x)[:, None], np.array(y)[:, None])
        assert stats.probability_of_improvement(x, y) == pytest.approx(rl)


@pytest.mark.parametrize("backend", BACKENDS)
def test_improvement_interval_of_separated_methods_is_certain(backend) -> None:
    interval = stats.improvement_interval([0.8, 0.9, 1.0], [0.0, 0.1], reps=300, backend=backend)
    assert (interval.point, interval.low, interval.high) == pytest.approx((1.0, 1.0, 1.0))


# --------------------------------------------------------------------------- quick protocol


def arm(method: methods_.Method) -> cmp.Arm:
    """A compare plan's arm of ``method`` (its trials: <name>_s<seed>)."""
    return cmp.Arm(method, (method.name,), {"method": method.name})


def plan_of(methods: str = "etgl-model", env: str = "wallmaze", **kw) -> cmp.ExperimentPlan:
    args = {"kind": "compare", "env": env, "seeds": 2, "frames": 300_000, "quick": True} | kw
    return cmp.ExperimentPlan(methods=methods_.parse_methods(methods, {}), **args)


def test_quick_protocol_rescales_what_is_tied_to_the_frame_budget() -> None:
    plan = plan_of("etgl-model,ddpg-ez,ddpg")
    etgl, ez, ddpg = (cmp.trial_config(plan, arm(m), 0, {}) for m in plan.methods)
    assert etgl.explorer["decay"] == pytest.approx(0.9999988**20)  # 6M / 300k = 20
    assert ez.explorer["decay"] == pytest.approx(0.9999988**20)
    assert etgl.schedule.warmup == 5_000  # 20k x 300k / 6M = 1k -> the 5k floor
    assert ddpg.schedule.warmup == 10_000  # 200k x 300k / 6M
    assert etgl.schedule.eval_every == 10_000  # 300k / 30
    assert etgl.schedule.frames == 300_000
    assert etgl.buffer["beta_capacity"] == 50_000  # 1e6 x 0.05
    assert etgl.buffer["e_capacity"] == 5_000  # 5e4 x 0.05 = 2,500 -> the floor
    assert ddpg.buffer["capacity"] == 50_000  # 1e6 x 0.05
    assert "decay" not in ddpg.explorer  # Gaussian noise has no schedule
    assert etgl.coverage.scale_threshold and ddpg.coverage.scale_threshold
    # Untouched: learning, the tree budget, epsilon's floor.
    assert etgl.schedule.updates_per_episode == 10 and etgl.explorer["budget"] == 20
    assert etgl.explorer["floor"] == 0.01
    # Epsilon after half the decisions is the thesis's after half of its decisions (the
    # explorer declares how its decay scales: protocols.ScalesWithFrames).
    from etgl_plugins.explorers.ez_greedy import EpsilonZGreedy

    thesis_decisions, quick_decisions = 6_000_000, 300_000
    decay = EpsilonZGreedy.rescaled_settings({"decay": 0.9999988}, 20.0)["decay"]
    assert decay == etgl.explorer["decay"] == ez.explorer["decay"]
    assert decay ** (quick_decisions / 2) == pytest.approx(0.9999988 ** (thesis_decisions / 2))


def test_quick_warmup_has_a_floor_and_set_has_the_last_word() -> None:
    plan = plan_of(frames=3_000)
    method = plan.methods[0]
    assert cmp.trial_config(plan, arm(method), 0, {}).schedule.warmup == 300  # floor: frames / 10
    sets = cmp.parse_sets(["schedule.warmup=123", "explorer.decay=0.9"], "compare")
    config = cmp.trial_config(plan, arm(method), 0, sets)
    assert config.schedule.warmup == 123 and config.explorer["decay"] == 0.9
    assert config.schedule.eval_every == 100  # still rescaled


def test_set_may_switch_a_strategy_and_set_env_options_but_not_the_commands_keys() -> None:
    plan = plan_of()
    sets = cmp.parse_sets(["explorer=ez-greedy"], "compare")
    config = cmp.trial_config(plan, arm(plan.methods[0]), 0, sets)
    assert config.explorer["name"] == "ez-greedy"
    assert config.explorer["decay"] == pytest.approx(0.9999988**20)  # still rescaled
    assert cmp.parse_sets(["env.max_steps=50"], "compare") == {"env": {"max_steps": 50}}
    for item in ("env=umaze", "env.name=umaze", "preset=ddpg"):
        with pytest.raises(UserError):
            cmp.parse_sets([item], "compare")


def test_thesis_protocol_is_the_default() -> None:
    assert cmp.resolve_counts(False, None, None) == (10, 6_000_000)
    assert cmp.resolve_counts(True, None, None) == (3, 300_000)
    plan = plan_of(quick=False, frames=6_000_000)
    config = cmp.trial_config(plan, arm(plan.methods[0]), 3, {})
    assert config.schedule.eval_every == 100_000 and config.schedule.warmup == 20_000
    assert config.explorer["decay"] == 0.9999988 and config.seed == 3
    assert not config.coverage.scale_threshold


# --------------------------------------------------------------------------- ablation plans


def test_components_study_is_ddpg_plus_one_and_etgl_minus_one() -> None:
    methods = registered_studies()["components"].methods
    plan = cmp.ExperimentPlan("ablate", "umaze", methods, 1, 6_000_000, False, study="components")
    got = {m.name: cmp.trial_config(plan, arm(m), 0, {}) for m in methods}
    names = {
        n: (c.explorer["name"], c.explorer.get("model"), c.buffer["name"], c.returns["name"])
        for n, c in got.items()
    }
    assert names == {
        "ddpg": ("gaussian", None, "fifo", "one-step"),
        "ddpg+et-greedy:env": ("et-greedy", "env", "fifo", "one-step"),
        "ddpg+et-greedy:buffer": ("et-greedy", "buffer", "fifo", "one-step"),
        "ddpg+gdrb": ("gaussian", None, "gdrb", "one-step"),
        "ddpg+longest": ("gaussian", None, "fifo", "longest"),
        "etgl-model": ("et-greedy", "env", "gdrb", "longest"),
        "etgl-without-et-greedy": ("gaussian", None, "gdrb", "longest"),
        "etgl-without-gdrb": ("et-greedy", "env", "fifo", "longest"),
        "etgl-without-longest": ("et-greedy", "env", "gdrb", "one-step"),
    }
    # A component switched in takes the base preset's U-maze values (Tables 5.2-5.3) ...
    assert got["ddpg+et-greedy:env"].explorer["budget"] == 40
    assert got["ddpg+et-greedy:buffer"].explorer["delta"] == 0.2
    assert got["etgl-without-et-greedy"].explorer["sigma"] == [0.3, 0.05]
    assert got["etgl-without-gdrb"].buffer["capacity"] == 1_000_000
    # ... and the rest stays the base's: DDPG's 20 updates per episode, ETGL's 10.
    assert got["ddpg+gdrb"].schedule.updates_per_episode == 20
    assert got["etgl-without-longest"].schedule.updates_per_episode == 10


def test_returns_and_retention_studies() -> None:
    returns = {m.name: m for m in registered_studies()["returns"].methods}
    retention = {m.name: m for m in registered_studies()["retention"].methods}
    plan = cmp.ExperimentPlan("ablate", "wallmaze", [], 1, 6_000_000, False)
    avg8 = cmp.trial_config(plan, arm(returns["etgl-avg-8"]), 0, {})
    assert avg8.returns == {"name": "avg-n", "n": 8}
    assert avg8.explorer["name"] == "et-greedy" and avg8.buffer["name"] == "gdrb"
    for name, retention_name in (
        ("etgl-model", "fifo"),
        ("etgl-beta-reservoir", "reservoir"),
        ("etgl-beta-random", "random"),
    ):
        config = cmp.trial_config(plan, arm(retention[name]), 0, {})
        assert config.buffer["beta_retention"] == retention_name


def test_a_variants_file_gives_methods_for_compare(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(
        '["etgl-n40"]\npreset = "etgl-model"\ndescription = "N = 40"\nexplorer.budget = 40\n'
        '["her-longest"]\npreset = "ddpg-her"\nreturns = { name = "longest" }\n'
    )
    variants = methods_.load_variants(path, "wallmaze")
    methods = methods_.parse_methods("her-longest,ddpg,etgl-n40,ddpg+gdrb", variants)
    assert [m.name for m in methods] == ["her-longest", "ddpg", "etgl-n40", "ddpg+gdrb"]
    plan = plan_of("ddpg", quick=False, frames=6_000_000)
    n40 = cmp.trial_config(plan, arm(variants["etgl-n40"]), 0, {})
    assert n40.explorer["budget"] == 40 and n40.preset == "etgl-model"
    her = cmp.trial_config(plan, arm(variants["her-longest"]), 0, {})
    assert her.relabel["name"] == "her" and her.returns["name"] == "longest"
    assert variants["etgl-n40"].changes() == "explorer.budget=40"


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("args", "variants", "message"),
    [
        (["compare", "--methods", "etgl-model,nosuch"], None, "'nosuch' is not a method"),
        (["compare", "--methods", "ddpg,ddpg"], None, "names 'ddpg' twice"),
        (["ablate", "--study", "components2"], None, "is not a registered study"),
        (["compare", "--set", "seed=3"], None, "--seeds"),
        (["ablate", "--set", "schedule.frames=9"], None, "--frames"),
        (["compare"], "[mine]\nexplorer.budgett = 3\n", "unknown key 'explorer.budgett'"),
        (["ablate"], "[mine]\nseed = 3\n", "set by the command itself"),
        (["compare"], "[mine]\nlearning_rate = 3\n", "Unknown setting 'learning_rate'"),
        (["compare"], "[ddpg]\nexplorer.sigma = 0.1\n", "already a preset"),
        (["compare"], "mine = 3\n", "a variant is a table of settings"),
        (["compare"], '[mine]\nexplorer.budget = 3\n["MINE"]\n', "differ only in case"),
        (["compare"], '["mine/../x"]\nexplorer.budget = 3\n', "named 'mine-..-x_s0'"),
        (["compare"], '["minev\u00e9"]\nexplorer.budget = 3\n', "named 'minev_s0'"),
    ],
)
def test_bad_input_exits_2_with_one_paragraph_and_writes_nothing(
    tmp_path: Path, args, variants, message
) -> None:
    out = tmp_path / "sweep"
    extra = ["--out", str(out), "--frames", "1000", "--n-seeds", "1"]
    if variants is not None:
        path = tmp_path / "variants.toml"
        path.write_text(variants)
        extra += ["--variants", str(path)]
        if args == ["compare"]:
            extra += ["--methods", "ddpg"]
    result = invoke([*args, *extra])
    assert result.exit_code == 2, result.output
    text = one_paragraph(result.output)
    assert message in text
    if variants is not None:
        assert "variants.toml" in text
        assert "variant 'mine" in text.lower() or "'ddpg'" in text
    assert not out.exists()


SWEEPS = ["coverage", "compare", "ablate"]


@pytest.mark.parametrize("command", SWEEPS)
@pytest.mark.parametrize(
    ("seeds", "message"),
    [
        (["--seeds", "3"], "For 3 seeds (0..2) write --seeds 0..2 or --n-seeds 3"),
        (["--seeds", "1"], "For seed 0 alone write --seeds 0..0 or --n-seeds 1"),
        (["--seeds", "2..4"], "a sweep runs the seeds 0..N-1"),
        (["--seeds", "0..2", "--n-seeds", "3"], "give one of them"),
        (["--seeds", "0-2"], "is not a list of seeds"),
    ],
)
def test_a_sweeps_seeds_that_once_meant_a_count_are_refused_not_reread(
    tmp_path: Path, command: str, seeds: list[str], message: str
) -> None:
    """``--seeds 3`` was a count in a sweep (seeds 0..2): now that --seeds names seeds, a
    bare number is refused rather than silently run as seed 3."""
    out = tmp_path / "sweep"
    result = invoke([command, *seeds, "--frames", "1000", "--out", str(out), "--dry-run"])
    assert result.exit_code == 2, result.output
    assert message in one_paragraph(result.output)
    assert not out.exists()


@pytest.mark.parametrize(("command", "default"), [("coverage", 3), ("compare", 10), ("ablate", 10)])
def test_seeds_as_a_range_a_list_or_a_count_run_the_same_trials(
    monkeypatch, command: str, default: int
) -> None:
    """No seed flag runs the seeds each command ran before (coverage 0..2; compare and ablate
    the thesis's 0..9); ``--seeds 0..N-1``, ``--seeds 0,1,...`` and ``--n-seeds N`` name the
    same plan, and the command line a plan records parses back to it."""
    from etgl_cli.experiments import ablate, compare, plan

    plans: list = []
    for module in (compare, ablate, plan):  # coverage imports plan's when it runs
        monkeypatch.setattr(module, "run_experiment", lambda plan, *a, **k: plans.append(plan))
    base = [command, "--env", "wallmaze", "--frames", "1000"]
    for seeds in ([], ["--seeds", "0..2"], ["--seeds", "0,1,2"], ["--n-seeds", "3"]):
        result = invoke([*base, *seeds])
        assert result.exit_code == 0, result.output
    assert [plan.seeds for plan in plans] == [default, 3, 3, 3]
    recorded = plans[1].command()
    recorded = recorded if isinstance(recorded, list) else recorded.split()
    assert recorded[recorded.index("--seeds") + 1] == "0..2"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["report", "{empty}"], "holds no etgl runs"),
        (["plot", "{empty}"], "holds no etgl runs"),
        (["report", "{missing}"], "does not exist"),
        (["report", "{runs}", "--at", "1x"], "is not a frame count"),
        (["plot", "{runs}", "--format", "gif"], "not a figure format"),
        (["plot", "{runs}", "--stat", "median"], "not a statistic"),
        (["report", "{runs}/ddpg-s0"], "say where with --out"),
        (["report", "{runs}", "--reference", "sac"], "--reference 'sac' is not a method"),
        (["report", "{runs}", "--out", "/proc/rep"], "--out '/proc/rep' cannot be written"),
        (["report", "{runs}", "--out", "/proc/rep", "--html"], "'/proc/rep' cannot be written"),
        (["plot", "{runs}", "--out", "/proc/rep"], "--out '/proc/rep' cannot be written"),
    ],
)
def test_bad_report_and_plot_input_exits_2_and_writes_nothing(
    tmp_path: Path, args, message
) -> None:
    empty, runs = tmp_path / "empty", tmp_path / "runs"
    empty.mkdir()
    write_run(runs / "ddpg-s0", "ddpg", 0, [(1000, 0.5, None)])
    before = sorted(p.name for p in runs.iterdir())
    fill = {"{empty}": str(empty), "{missing}": str(tmp_path / "nope"), "{runs}": str(runs)}
    words = [next((w.replace(k, v) for k, v in fill.items() if k in w), w) for w in args]
    result = invoke([*words, "--backend", "numpy"] if words[0] == "report" else words)
    assert result.exit_code == 2, result.output
    assert message in one_paragraph(result.output)
    assert list(empty.iterdir()) == []
    assert sorted(p.name for p in runs.iterdir()) == before


# --------------------------------------------------------------------------- report, by hand


def write_run(
    folder: Path,
    preset: str,
    seed: int,
    evals: list[tuple[int, float, float | None]],
    *,
    status: str = "finished",
    planned: int = 3000,
    episodes: list[tuple[int, float, float]] | None = None,
    sets: tuple[str, ...] = (),
    env: str = "wallmaze",
    eval_every: int = 1000,
) -> Path:
    """A run folder as etgl train leaves it: config.toml, run.json, metrics.csv (and
    summary.json when finished, episodes.csv when given)."""
    folder.mkdir(parents=True)
    config = cfg.resolve(
        file_data={"preset": preset},
        set_data=cfg.parse_set(list(sets)),
        flag_data={
            "env": {"name": env},
            "seed": seed,
            "schedule": {"frames": planned, "eval_every": eval_every},
        },
    )
    (folder / "config.toml").write_text(config.to_toml())
    (folder / "run.json").write_text(json.dumps({"status": status, "frames": evals[-1][0]}))
    if status == "finished":
        (folder / "summary.json").write_text(json.dumps({"frames": evals[-1][0]}))
    with open(folder / "metrics.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["frames", "episodes", "eval_success", "coverage"])
        for frames, success, coverage in evals:
            writer.writerow([frames, frames // 100, success, "" if coverage is None else coverage])
    if episodes is not None:
        with open(folder / "episodes.csv", "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["episode", "frames", "final_x", "final_y"])
            for i, (frames, x, y) in enumerate(episodes):
                writer.writerow([i + 1, frames, x, y])
    return folder


@pytest.fixture
def hand_runs(tmp_path: Path) -> Path:
    """Two methods on Wall-maze, their numbers chosen so every statistic is easy by hand.

    ddpg (4 finished runs; seed 3 lacks its 2,000-frame evaluation):
        finals 0.4 0.5 0.9 0.0 -> IQM mean(0.4, 0.5) = 0.45; bests .4 .6 .9 .2 -> 0.5;
        success at 1k: 0 .1 0 .2 -> 0.05; final coverage .1 .2 .3 .4 -> 0.25
    etgl-model (2 finished, one at 3,000 and one at 4,000 frames; seed 2 interrupted at 1,000):
        finals 1.0 0.5 -> 0.75; success at 1k: .5 .5 .8 -> 0.6; at 3k: 1.0 .5 (2 of 3) -> 0.75
    P(ddpg > etgl-model) on finals: (0 + 0.5 + 1 + 0) / 8 = 0.1875.
    """
    root = tmp_path / "runs"
    for seed, values, coverage in (
        (0, [0.0, 0.2, 0.4], 0.1),
        (1, [0.1, 0.6, 0.5], 0.2),
        (2, [0.0, 0.3, 0.9], 0.3),
    ):
        evals = [(1000 * (k + 1), v, coverage) for k, v in enumerate(values)]
        episodes = [(100 * (k + 1), 0.5 * k % 9, 1.0) for k in range(30)]
        write_run(root / f"ddpg-s{seed}", "ddpg", seed, evals, episodes=episodes)
    write_run(root / "ddpg-s3", "ddpg", 3, [(1000, 0.2, 0.4), (3000, 0.0, 0.4)])
    write_run(
        root / "etgl-s0", "etgl-model", 0, [(1000, 0.5, None), (2000, 1.0, None), (3000, 1.0, None)]
    )
    write_run(
        root / "etgl-s1",
        "etgl-model",
        1,
        [(1000 * k, 0.5, None) for k in range(1, 5)],
        planned=4000,
        episodes=[(100 * (k + 1), 1.0, 0.5 * k % 9) for k in range(40)],
    )
    write_run(root / "etgl-s2", "etgl-model", 2, [(1000, 0.8, None)], status="interrupted")
    return root


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize("backend", BACKENDS)
def test_report_numbers_match_the_hand_computed_ones(hand_runs: Path, backend) -> None:
    result = invoke(["report", str(hand_runs), "--at", "1k,3k", "--backend", backend])
    assert result.exit_code == 0, result.output
    rows = {r["method"]: r for r in read_rows(hand_runs / "report.csv")}
    assert list(rows) == ["ddpg", "etgl-model"]
    ddpg, etgl = rows["ddpg"], rows["etgl-model"]
    assert (ddpg["runs"], ddpg["finished"], etgl["runs"], etgl["finished"]) == ("4", "4", "3", "2")
    assert ddpg["protocol"] == "unrecorded"
    expected = {
        ("ddpg", "final_success"): 0.45,
        ("ddpg", "best_success"): 0.5,
        ("ddpg", "success_at_1k"): 0.05,
        ("ddpg", "final_coverage"): 0.25,
        ("etgl-model", "final_success"): 0.75,
        ("etgl-model", "success_at_1k"): 0.6,
        ("etgl-model", "success_at_3k"): 0.75,
    }
    for (method, key), value in expected.items():
        assert float(rows[method][f"{key}_iqm"]) == pytest.approx(value), (method, key)
    assert float(ddpg["final_success_mean"]) == pytest.approx(0.45)
    assert float(ddpg["final_success_std"]) == pytest.approx(math.sqrt(0.1025))
    assert etgl["final_coverage_n"] == "0" and etgl["final_coverage_iqm"] == ""
    assert (etgl["success_at_1k_n"], etgl["success_at_3k_n"]) == ("3", "2")
    # Never silently averaged: every irregularity is written beside the numbers.
    assert "1 evaluation missing" in ddpg["notes"]
    notes = ("1 of 3 runs not finished", "seed 2 interrupted, last evaluated at 1,000 frames")
    for note in (*notes, "different lengths", "success@3k: 2 of 3 runs"):
        assert note in etgl["notes"], note
    poi = {(r["method_x"], r["method_y"]): r for r in read_rows(hand_runs / "improvement.csv")}
    assert float(poi[("ddpg", "etgl-model")]["p_x_better"]) == pytest.approx(0.1875)
    assert float(poi[("etgl-model", "ddpg")]["p_x_better"]) == pytest.approx(0.8125)
    low, high = (
        float(poi[("ddpg", "etgl-model")]["low"]),
        float(poi[("ddpg", "etgl-model")]["high"]),
    )
    assert 0.0 <= low <= 0.1875 <= high <= 1.0  # the reference (first method) gets a CI
    md = (hand_runs / "report.md").read_text()
    assert "| ddpg | 4/4 | 3k | 0.45 [" in md
    assert "| etgl-model | 2/3 (1 interrupted) | 3k-4k (mixed) |" in md
    # Lone runs: no sweep recorded a protocol, so their configs' schedule is said.
    own = "the runs' own settings: 3,000 or 4,000 frames, evaluation every 1,000 frames (10 "
    assert own + "episodes)" in md
    for fact in ("interquartile mean", "seed 0", "etgl report"):
        assert fact in md


def test_plot_format_is_read_in_any_case(hand_runs: Path, tmp_path: Path) -> None:
    result = invoke(
        ["plot", str(hand_runs), "--format", "PNG", "--backend", "numpy", "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "success.png").read_bytes().startswith(b"\x89PNG")


def test_plot_env_steps_axis_counts_the_tree_steps(tmp_path: Path) -> None:
    # Two real-time runs, evaluated every 1,000 frames; their trees walked extra env steps.
    root = tmp_path / "runs"
    for seed, rows in (
        (0, [(1000, 0.2, 500), (2000, 0.6, 1500), (3000, 1.0, 2500)]),
        (1, [(1000, 0.4, 0), (2000, 0.4, 100), (3000, 0.8, 4000)]),
    ):
        folder = write_run(
            root / f"rt-s{seed}", "etgl-realtime", seed, [(f, v, None) for f, v, _ in rows]
        )
        with open(folder / "metrics.csv", "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["frames", "episodes", "eval_success", "coverage", "tree_steps"])
            writer.writerows([f, f // 100, v, "", t] for f, v, t in rows)
    runs = rep.collect_runs([root])
    frames_grid, frames_values, _ = curves_.curve_matrix(runs, "success")
    assert frames_grid == [1000, 2000, 3000]
    assert frames_values.tolist() == [[0.2, 0.6, 1.0], [0.4, 0.4, 0.8]]
    # Env steps = frames + tree steps: run 0 at 1.5k, 3.5k, 5.5k; run 1 at 1k, 2.1k, 7k. At
    # grid point x a run shows its first evaluation at or past x; the grid goes on to 7k, the
    # longer run's end, past 5k (the last point both reach) over run 1 alone.
    grid, values, note = curves_.curve_matrix(runs, "success", "env-steps")
    assert grid == [1000, 2000, 3000, 4000, 5000, 6000, 7000]
    nan = math.nan
    assert np.array_equal(
        values,
        [[0.2, 0.6, 0.6, 1.0, 1.0, nan, nan], [0.4, 0.4, 0.8, 0.8, 0.8, 0.8, 0.8]],
        equal_nan=True,
    )
    assert note is not None and "past 5,000 env steps" in note
    fig = plt_.curves_figure(runs, "success", backend="numpy", axis="env-steps")
    (panel,) = [a for a in fig.axes if a.get_label().startswith("panel:")]
    assert panel.get_xlabel() == "environment steps (frames + tree steps)"
    result = invoke(
        ["plot", str(root), "--x", "env-steps", "--backend", "numpy", "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "success.png").read_bytes().startswith(b"\x89PNG")
    bad = invoke(["plot", str(root), "--x", "steps", "--out", str(tmp_path / "no")])
    assert bad.exit_code == 2 and "not an x-axis" in bad.output
    # report: success@3k is 1.0 and 0.8 at 3k frames (IQM of two: 0.9), but at 3k env steps
    # the first evaluations past it are run 0's at 3.5k (0.6) and run 1's at 7k (0.8): 0.7.
    for axis, expected in (("frames", 0.9), ("env-steps", 0.7)):
        folder = tmp_path / f"report-{axis}"
        args = ["report", str(root), "--at", "3k", "--x", axis, "--backend", "numpy"]
        result = invoke([*args, "--out", str(folder)])
        assert result.exit_code == 0, result.output
        (row,) = read_rows(folder / "report.csv")
        assert float(row["success_at_3k_iqm"]) == pytest.approx(expected)
    assert "first evaluation at or after c env steps" in " ".join(
        (tmp_path / "report-env-steps" / "report.md").read_text().split()
    )


def test_plot_draws_every_figure_with_its_panels(hand_runs: Path) -> None:
    result = invoke(["plot", str(hand_runs), "--format", "svg", "--backend", "numpy"])
    assert result.exit_code == 0, result.output
    for name in ("success.svg", "coverage.svg", "terminal-wallmaze.svg"):
        assert (hand_runs / name).read_text().lstrip().startswith("<?xml"), name
    runs = rep.collect_runs([hand_runs])
    by_method = curves_.sections(runs)[("wallmaze", "unrecorded")]
    # etgl-model's curve: its finished runs (3,000 and 4,000 frames) up to 3,000 frames:
    # means (0.5, 0.75, 0.75), one std (0, 0.25, 0.25); then the 4,000-frame run alone.
    curve = curves_.make_curve(
        "etgl-model", by_method["etgl-model"], "success", "mean", 10, 0, "numpy"
    )
    assert curve is not None and curve.frames == [1000, 2000, 3000, 4000]
    assert curve.centre == pytest.approx([0.5, 0.75, 0.75, 0.5])
    assert curve.low == pytest.approx([0.5, 0.5, 0.5, 0.5])
    assert curve.high == pytest.approx([0.5, 1, 1, 0.5])
    assert curve.counts == [2, 2, 2, 1] and curve.full == 3
    assert curve.cut is not None and "past 3,000 frames" in curve.cut
    fig = plt_.curves_figure(runs, "success", backend="numpy")
    panels = [a for a in fig.axes if a.get_label().startswith("panel:")]
    (legend,) = [panels[0].get_legend()]
    assert len(panels) == 1 and len(legend.get_texts()) == 2  # a curve per method
    styles = [(line.get_linestyle(), list(line.get_xdata())) for line in panels[0].get_lines()]
    assert ("--", [3000, 4000]) in styles  # past the shorter run: dashed, to the longer's end
    coverage = plt_.curves_figure(runs, "coverage", backend="numpy")
    assert [len(a.get_lines()) for a in coverage.axes] == [1]  # only ddpg has coverage
    terminal = plt_.terminal_figure("wallmaze", "unrecorded", by_method, max_points=10)
    labels = sorted(a.get_label() for a in terminal.axes)
    assert labels == ["colorbar", "panel:ddpg", "panel:etgl-model"]
    # at most 10 points a panel, spread over the runs with episodes: 3 x 3 and 1 x 10
    scatter = [c for a in terminal.axes for c in a.collections if c.get_gid() == "final-positions"]
    assert sorted(len(c.get_offsets()) for c in scatter) == [9, 10]


def _legend_texts(ax) -> list[str]:
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend is not None else []


def _footnote_text(fig) -> str:
    return " ".join(" ".join(t.get_text() for t in fig.texts).split())


def test_plot_of_lone_runs_keeps_labels_short_and_draws_each_curve_to_its_end(
    tmp_path: Path,
) -> None:
    """Lone runs: the legend label is short (the settings both curves share said once in the
    notes, a label still too long cut, its method in full in the notes); a run of one
    evaluation before the grid's first point is named, never dropped without a word."""
    root = tmp_path / "runs"
    shared = ("explorer.decay=0.99", "schedule.warmup=700", "schedule.updates_per_episode=3")
    long = (*shared, "buffer.beta_capacity=12345", "buffer.e_capacity=2345", "algo.actor_lr=0.0005")
    write_run(root / "a", "etgl-model", 0, [(1000, 0.2, None), (2000, 0.4, None)], sets=shared)
    write_run(
        root / "b", "etgl-model", 0, [(1000 * k, 0.1 * k, None) for k in range(1, 7)], sets=long
    )
    lone = write_run(root / "once", "ddpg", 0, [(500, 0.3, None)], planned=500, eval_every=900)
    runs = rep.collect_runs([root])
    fig = plt_.curves_figure(runs, "success", backend="numpy")
    (panel,) = [a for a in fig.axes if a.get_label().startswith("panel:")]
    labels = _legend_texts(panel)
    assert len(labels) == 2 and all(len(t) <= curves_.LABEL_CHARS + len(" (1)") for t in labels)
    assert labels[0] == "etgl-model[...] (1)"
    notes = _footnote_text(fig)
    full_b = runs_.run_method(load_run_config(root / "b"))
    assert "every curve of the panel sets it" in notes and "explorer.decay=0.99" in notes
    assert f"{labels[1].removesuffix(' (1)')}:{full_b}" in "".join(notes.split())
    # Each curve to its own end: b's six evaluations, not a's two.
    ends = [max(line.get_xdata()) for line in panel.get_lines()]
    assert max(ends) == 6000 and panel.get_xlim()[1] >= 6000
    assert f"{lone}notdrawn" in "".join(notes.split()) and "at 500 before" in notes
    result = invoke(["plot", str(root), "--backend", "numpy", "--out", str(tmp_path / "f")])
    assert result.exit_code == 0, result.output
    said = " ".join(result.output.split())
    assert "not drawn in the success curves" in said and "once" in said


def test_a_run_whose_runs_end_at_one_point_draws_that_point(tmp_path: Path) -> None:
    """Two runs of one method, one of them a single evaluation on the grid: the curve goes on
    to the longer run's end (not a lone point at 1,000 on an axis of 960-1,040)."""
    root = tmp_path / "runs"
    write_run(root / "short", "ddpg", 0, [(1000, 0.5, None)], planned=1000)
    write_run(root / "long", "ddpg", 1, [(1000 * k, 0.2, None) for k in range(1, 5)], planned=4000)
    fig = plt_.curves_figure(rep.collect_runs([root]), "success", backend="numpy")
    (panel,) = [a for a in fig.axes if a.get_label().startswith("panel:")]
    assert panel.get_xlim()[0] == 0 and panel.get_xlim()[1] >= 4000
    assert {x for line in panel.get_lines() for x in line.get_xdata()} == {1000, 2000, 3000, 4000}


def test_a_mixed_set_of_quick_and_other_runs_is_not_titled_quick(hand_runs: Path) -> None:
    import dataclasses

    runs = rep.collect_runs([hand_runs])
    quick = [dataclasses.replace(r, protocol="quick") for r in runs]
    assert "quick protocol" in plt_.curves_figure(quick, "success")._suptitle.get_text()
    # One quick trial among lone runs whose curves cannot be drawn (one evaluation each):
    mixed = [*quick[:1], *runs[1:]]
    assert "quick protocol:" not in plt_.curves_figure(mixed, "success")._suptitle.get_text()


def test_mean_std_bands_stay_inside_zero_and_one(tmp_path: Path) -> None:
    """Successes 1, 1, 0: mean 0.67 +- 0.47 would reach 1.14; the band stops at 1 (and a
    band's low end at 0)."""
    root = tmp_path / "runs"
    for seed, value in enumerate((1.0, 1.0, 0.0)):
        write_run(root / f"s{seed}", "ddpg", seed, [(1000, value, None), (2000, value, None)])
    runs = rep.collect_runs([root])
    curve = curves_.make_curve("ddpg", runs, "success", "mean", 10, 0, "numpy")
    assert curve is not None and curve.centre == pytest.approx([2 / 3, 2 / 3])
    assert max(curve.high) == 1.0 and min(curve.low) >= 0.0
    fig = plt_.curves_figure(runs, "success", backend="numpy")
    (panel,) = [a for a in fig.axes if a.get_label().startswith("panel:")]
    (band,) = panel.collections
    ys = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
    assert ys.max() <= 1.0 and ys.min() >= 0.0
    assert "clipped to [0, 1]" in _footnote_text(fig)


def test_plot_iqm_writes_its_own_figures_beside_the_reports(hand_runs: Path) -> None:
    """report --html draws mean +- std success.png; plot --stat iqm writes success-iqm.png
    and leaves it as it was."""
    result = invoke(["report", str(hand_runs), "--backend", "numpy", "--html"])
    assert result.exit_code == 0, result.output
    before = (hand_runs / "success.png").read_bytes()
    result = invoke(["plot", str(hand_runs), "--stat", "iqm", "--backend", "numpy"])
    assert result.exit_code == 0, result.output
    assert (hand_runs / "success.png").read_bytes() == before
    for name in ("success-iqm.png", "coverage-iqm.png"):
        assert (hand_runs / name).read_bytes()[:4] == b"\x89PNG", name
        assert name in result.output


def test_terminal_figures_have_coordinates_a_legend_and_say_what_they_lack(
    hand_runs: Path, tmp_path: Path
) -> None:
    runs = rep.collect_runs([hand_runs])
    by_method = curves_.sections(runs)[("wallmaze", "unrecorded")]
    fig = plt_.terminal_figure("wallmaze", "unrecorded", by_method, max_points=10)
    first, second = (a for a in fig.axes if a.get_label().startswith("panel:"))
    assert _legend_texts(first) == ["start", "goal"] and _legend_texts(second) == []
    assert len(first.get_xticks()) > 1 and first.get_xlabel() == "x"
    # An env with no layout drawing (etgl's Wall-maze through the Gymnasium adapter): the
    # points with their coordinates, and the panel says there is no layout.
    gym = write_run(
        tmp_path / "gym",
        "ddpg",
        0,
        [(1000, 0.1, None)],
        env="gym:etgl/WallMaze-v0",
        episodes=[(100 * k, 0.3 * k, 0.2 * k) for k in range(1, 11)],
    )
    (record,) = rep.collect_runs([gym])
    fig = plt_.terminal_figure("gym:etgl/WallMaze-v0", "unrecorded", {"ddpg": [record]})
    (panel,) = [a for a in fig.axes if a.get_label().startswith("panel:")]
    assert any("no layout drawing" in t.get_text() for t in panel.texts)
    assert len(panel.get_xticks()) > 1


# --------------------------------------------------------------------------- end to end


def test_etgl_compare_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    args = [
        "compare",
        "--env",
        "wallmaze",
        "--methods",
        "etgl-model,ddpg",
        *TINY,
        "--out",
        str(out),
    ]
    result = invoke(args)
    assert result.exit_code == 0, result.output
    # The report phase says what it is doing, step by step, before its files are written.
    steps = ["reading the trials' run folders", "the report: IQM", "drawing the figures"]
    where = [result.output.find(f"sweep compare: {step}") for step in steps]
    assert -1 not in where and where == sorted(where), result.output
    assert where[-1] < result.output.find("written to")
    assert sorted(p.name for p in (out / "trials").iterdir()) == [
        "ddpg_s0",
        "ddpg_s1",
        "etgl-model_s0",
        "etgl-model_s1",
    ]
    plan = json.loads((out / "sweep.json").read_text())
    assert plan["kind"] == "compare" and "--quick" in plan["command"]
    assert {t["labels"]["protocol"] for t in plan["trials"]} == {"quick"}
    rows = read_rows(out / "report.csv")
    assert [(r["method"], r["runs"], r["finished"]) for r in rows] == [
        ("etgl-model", "2", "2"),
        ("ddpg", "2", "2"),
    ]
    head = list(rows[0])
    assert head[:9] == [
        "env",
        "method",
        "protocol",
        "runs",
        "finished",
        "seeds",
        "planned_frames",
        "frames_min",
        "frames_max",
    ]
    assert head[-1] == "notes"
    for metric in ("final_success", "best_success", "final_coverage", "success_at_250"):
        assert {f"{metric}_{part}" for part in ("iqm", "low", "high", "mean", "std", "n")} <= set(
            head
        ), metric
    assert "success_at_1.5k_frames" in head  # the frames of the evaluations a checkpoint used
    for row in rows:
        assert 0.0 <= float(row["final_success_iqm"]) <= 1.0
        assert 0.0 <= float(row["final_coverage_iqm"]) <= 1.0  # Wall-maze has a coverage spec
        assert row["success_at_250_n"] == "2" and row["success_at_1.5k_n"] == "2"
    assert len(read_rows(out / "improvement.csv")) == 2
    md = (out / "report.md").read_text()
    assert "## wallmaze: quick protocol (1,500 frames)" in md
    assert "| etgl-model | 2/2 | 1.5k |" in md and "runs made by: etgl compare" in md
    for name in ("success.png", "coverage.png", "terminal-wallmaze.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG", name
    runs = rep.collect_runs([out])
    fig = plt_.curves_figure(runs, "success", backend="numpy")
    assert "quick protocol" in fig._suptitle.get_text()
    assert [len(a.get_lines()) for a in fig.axes] == [2]
    terminal = plt_.terminal_figure(
        "wallmaze", "quick", curves_.sections(runs)[("wallmaze", "quick")]
    )
    assert len([a for a in terminal.axes if a.get_label().startswith("panel:")]) == 2
    # The same command with --dry-run reads frames/s from the finished trials: nothing left.
    dry = invoke([*args, "--dry-run"])
    assert dry.exit_code == 0, dry.output
    text = " ".join(dry.output.split())
    assert "total: 0 trials" in text and "this plan's finished trials" in text


def test_etgl_ablate_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "abl"
    result = invoke(["ablate", "--env", "wallmaze", "--study", "returns", *TINY, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "etgl-avg-8" in result.output and 'returns.name="avg-n"' in result.output  # the plan
    plan = json.loads((out / "sweep.json").read_text())
    assert plan["kind"] == "ablate"
    assert {t["labels"]["study"] for t in plan["trials"]} == {"returns"}
    configs = {t["id"]: t["config"] for t in plan["trials"]}
    assert configs["etgl-avg-8_s1"]["returns"] == {"name": "avg-n", "n": 8}
    assert configs["etgl-model_s0"]["returns"]["name"] == "longest"
    rows = read_rows(out / "report.csv")
    assert [(r["method"], r["finished"]) for r in rows] == [
        ("etgl-model", "2"),
        ("etgl-avg-8", "2"),
    ]
    assert "quick protocol" in (out / "report.md").read_text()
    for name in ("success.png", "coverage.png", "terminal-wallmaze.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG", name


def test_a_cost_from_one_finished_trial_says_where_its_frames_per_second_come_from() -> None:
    """'1 trial' is as much a measured source as '3 trials': the dry run explains both, from
    how the frames/s was measured (not from parsing a label)."""
    from rich.console import Console

    from etgl_cli.experiments.sweep import SweepOptions

    for finished, label in ((1, "│ 1 trial "), (3, "│ 3 trials ")):
        console = Console(record=True, width=200)
        cost = cost_.MethodCost("m", 2, 1000, 100.0, "trials", finished_trials=finished)
        cost_.print_cost(console, cost_.CostEstimate([cost], 1), SweepOptions(workers=1))
        shown = console.export_text()
        assert label in shown, shown  # the table's 'from' column
        said = " ".join(shown.split())
        assert "the mean frames/s of this plan's finished trials in the folder" in said, said
        assert "from nothing" not in said and "'probe'" not in said
    console = Console(record=True, width=200)
    done = cost_.MethodCost("m", 0, 1000, 0.0, "none")
    cost_.print_cost(console, cost_.CostEstimate([done], 1), SweepOptions(workers=1))
    said = " ".join(console.export_text().split())
    assert "│ - │" in said and "frames/s from nothing (no trial left)" in said, said


def test_dry_run_prints_the_plan_and_a_probed_cost_and_writes_nothing(
    tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.setattr(cost_, "PROBE_FRAMES", 400)
    monkeypatch.setattr(cost_, "PROBE_WARMUP", 200)
    out = tmp_path / "abl"
    args = ["ablate", "--env", "wallmaze", "--study", "retention", "--quick", "--n-seeds", "4"]
    result = invoke([*args, "--dry-run", "--out", str(out), "--workers", "2"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    for name in ("etgl-model", "etgl-beta-reservoir", "etgl-beta-random", "quick protocol"):
        assert name in text
    assert "3 methods x 4 seeds = 12 trials" in text
    assert "a 400-frame run" in text and "total: 12 trials" in text
    assert not out.exists()
    # Populations: 3 processes of 4 seeds on 2 workers take two rounds of 4 trials' time.
    packed = invoke([*args, "--dry-run", "--out", str(out), "--workers", "2", "--population", "4"])
    assert packed.exit_code == 0, packed.output
    assert "each method's seeds 4 to a process" in " ".join(packed.output.split())
    assert not out.exists()
    estimate = cost_.CostEstimate([cost_.MethodCost("m", 12, 1000, 100.0, "probe")], 2, 4)
    assert estimate.cpu_s == 120.0 and estimate.wall_s == 60.0  # max(120 / 2, 4 x 10 s)
    estimate = cost_.CostEstimate([cost_.MethodCost("m", 12, 1000, 100.0, "probe")], 2, 12)
    assert estimate.wall_s == 120.0  # one population of 12 on one worker: all of it


def test_a_dry_run_of_a_short_sweep_probes_no_more_frames_than_its_trials_have(
    tmp_path: Path, monkeypatch
) -> None:
    """--frames 900 < PROBE_FRAMES: the probe runs the trial's 900 frames (updates within
    them), and the printout says so, not 3,000."""
    from etgl_cli.trial import Trial

    probed: list[tuple[int, int]] = []
    start = Trial.start.__func__

    def recording_start(cls, config, run_dir, *args, **kwargs):
        probed.append((config.schedule.frames, config.schedule.warmup))
        return start(cls, config, run_dir, *args, **kwargs)

    monkeypatch.setattr(Trial, "start", classmethod(recording_start))
    out = tmp_path / "abl"
    args = ["ablate", "--env", "wallmaze", "--study", "retention", "--quick", "--n-seeds", "1"]
    result = invoke([*args, "--frames", "900", "--dry-run", "--out", str(out), "--workers", "1"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert len(probed) == 3 and all(frames == 900 and warmup < 900 for frames, warmup in probed)
    said = f"a 900-frame run of the method's first trial config, updates from frame {probed[0][1]},"
    assert "probing etgl-model: 900 frames ..." in text and said in text, text
    assert "3,000" not in text and not out.exists()


def test_a_variants_file_without_methods_runs_the_files_methods(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('["n30"]\nexplorer.budget = 30\n["n50"]\nexplorer.budget = 50\n')
    args = ["compare", "--env", "wallmaze", "--variants", str(path), "--quick", "--seeds", "0..0"]
    result = invoke([*args, "--dry-run", "--out", str(tmp_path / "sweep")])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "2 methods x 1 seed = 2 trials" in text and "n30" in text and "n50" in text
    assert "ddpg-her" not in text  # not the thesis's seven


def test_coverage_dry_run_prints_the_plan_and_a_probed_cost_and_writes_nothing(
    tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.setattr(cost_, "PROBE_FRAMES", 400)
    monkeypatch.setattr(cost_, "PROBE_WARMUP", 200)
    monkeypatch.chdir(tmp_path)
    args = ["coverage", "--env", "wallmaze", "--budget", "5,20", "--seeds", "0,1", "--pure"]
    result = invoke([*args, "--frames", "20000", "--dry-run", "--workers", "2"])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "12 trials (3 explorers x 2 budgets x 2 seeds), 20,000 frames each, --pure" in text
    for explorer in ("et-greedy:env", "et-greedy:buffer", "ez-greedy"):
        assert explorer in text
    assert "a 400-frame run" in text and "total: 12 trials" in text and "2 workers" in text
    assert not list(tmp_path.iterdir())  # nothing written


def test_help_of_the_experiment_commands_imports_nothing_heavy() -> None:
    import subprocess
    import sys

    code = (
        "import sys\nfrom etgl_cli.cli import app\n"
        "for args in (['--help'], ['compare', '--help'], ['report', '--help']):\n"
        "    try:\n        app(args)\n    except SystemExit:\n        pass\n"
        "heavy = [m for m in ('torch', 'mujoco', 'matplotlib', 'scipy', 'rliable', 'numpy')"
        " if m in sys.modules]\n"
        "assert not heavy, heavy"
    )
    probe = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert probe.returncode == 0, probe.stderr


def test_a_metrics_row_cut_by_a_kill_is_not_read_as_an_evaluation(tmp_path):
    from etgl_cli.experiments.runs import read_evaluations

    path = tmp_path / "metrics.csv"
    path.write_text("frames,eval_success,coverage\n1000,0.5,0.2\n2000,0.3")  # "0.35" cut short
    assert [(e.frames, e.success) for e in read_evaluations(path)] == [(1000, 0.5)]


def test_report_keeps_runs_set_apart_by_options_in_their_own_rows(tmp_path: Path) -> None:
    root = tmp_path / "runs"
    write_run(root / "thesis", "etgl-model", 0, [(1000, 0.0, None), (3000, 0.0, None)])
    fifo = write_run(root / "fifo", "etgl-model", 0, [(1000, 1.0, None), (3000, 1.0, None)])
    config = load_run_config(fifo).model_dump(mode="json")
    config["explorer"]["stop"] = "goal"
    config["buffer"]["beta_retention"] = "random"
    (fifo / "config.toml").write_text(cfg.RunConfig.model_validate(config).to_toml())
    result = invoke(["report", str(root), "--backend", "numpy"])
    assert result.exit_code == 0, result.output
    rows = {r["method"]: r for r in read_rows(root / "report.csv")}
    variant = "etgl-model[explorer.stop=goal,buffer.beta_retention=random]"
    assert sorted(rows) == ["etgl-model", variant]
    assert float(rows["etgl-model"]["final_success_iqm"]) == 0.0
    assert float(rows[variant]["final_success_iqm"]) == 1.0


def test_report_reads_a_running_run_whose_process_died_as_interrupted(tmp_path: Path) -> None:
    from etgl_cli.runfolder.lock import RunLock

    root = tmp_path / "runs"
    alive = write_run(root / "alive", "etgl-model", 0, [(1000, 0.5, None)], status="running")
    write_run(root / "dead", "etgl-model", 1, [(1000, 0.5, None)], status="running")
    lock = RunLock(alive).acquire()
    try:
        status = {r.seed: r.status for r in rep.collect_runs([root])}
    finally:
        lock.release()
    assert status == {0: "running", 1: "interrupted"}


def test_a_strategy_names_its_own_variants(monkeypatch) -> None:
    # epsilon_t-greedy declares that its model names a variant (variant_option): the plan's
    # strategies column and a lone run's label read et-greedy:buffer, and changing the model
    # is a switch of strategy. Without the declaration the core knows no such option.
    from etgl_plugins.explorers.et_greedy import EpsilonTGreedy

    buffer = cfg.resolve(flag_data={"preset": "etgl-buffer", "env": "wallmaze"})
    assert cmp.strategies_text(buffer).startswith("ddpg / et-greedy:buffer / ")
    switched = buffer.model_copy(update={"preset": "etgl-model"})
    assert runs_.run_method(switched).startswith("etgl-model[explorer=et-greedy:buffer")
    monkeypatch.delattr(EpsilonTGreedy, "variant_option")
    assert cmp.strategies_text(buffer).startswith("ddpg / et-greedy / ")
    assert "explorer=et-greedy:buffer" not in runs_.run_method(switched)


def test_a_run_is_labelled_against_the_value_set_it_is_closest_to() -> None:
    text = cfg.resolve(set_data={"preset_values": "thesis-text"}, flag_data={"env": "wallmaze"})
    assert runs_.run_method(text) == "etgl-model[preset_values=thesis-text]"
    # A run made before value sets were recorded: the thesis text's values, no preset_values.
    old = text.model_dump(mode="json")
    old.pop("preset_values")
    assert runs_.run_method(cfg.RunConfig.model_validate(old)) == (
        "etgl-model[preset_values=thesis-text]"
    )
    goal = cfg.resolve(
        set_data={"preset_values": "thesis-text", "explorer": {"stop": "goal"}},
        flag_data={"env": "wallmaze"},
    )
    assert runs_.run_method(goal) == "etgl-model[preset_values=thesis-text,explorer.stop=goal]"
    assert runs_.run_method(cfg.resolve(flag_data={"env": "wallmaze"})) == "etgl-model"


@pytest.mark.parametrize(
    ("damage", "said", "status"),
    [
        ("junk", "skipped 2 rows (not evaluations)", "finished"),
        ("cut", "its last line is cut short", "interrupted"),
        ("empty", "ends at no evaluation but the run finished at 3,000 frames", "interrupted"),
        (
            "status",  # said as it is listed: interrupted at its last evaluation
            "run.json is not readable JSON, so its status is unknown; the run is shown as "
            "interrupted at its last evaluation (3,000 frames)",
            "interrupted",
        ),
    ],
)
def test_report_names_each_damaged_file_and_never_shows_a_cut_run_as_finished(
    tmp_path: Path, capsys, damage: str, said: str, status: str
) -> None:
    run = write_run(
        tmp_path / "r", "ddpg", 0, [(1000, 0.2, None), (2000, 0.4, None), (3000, 0.6, None)]
    )
    metrics = run / "metrics.csv"
    text = metrics.read_text()
    if damage == "junk":
        metrics.write_text(text + "oops,,,\n3000,30,notanumber,\n")
    elif damage == "cut":
        metrics.write_text(text[: text.rfind("3000")] + "30")  # the final row cut mid-write
    elif damage == "empty":
        metrics.write_text(text.splitlines()[0] + "\n")
    else:
        (run / "run.json").write_text("{not json")
    records = rep.collect_runs([run])
    assert records[0].status == status
    assert any(said in problem for problem in records[0].problems), records[0].problems
    result = invoke(["report", str(run), "--backend", "numpy", "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    assert "warning: " in result.output and said in " ".join(result.output.split())
    notes = " ".join((tmp_path / "out" / "report.md").read_text().split())
    assert "damaged" in notes and said in notes
    if status != "finished":
        assert "1 finished" not in notes


def test_a_report_file_that_is_a_folder_is_refused_before_anything_is_written(
    tmp_path: Path,
) -> None:
    runs = tmp_path / "runs"
    write_run(runs / "ddpg-s0", "ddpg", 0, [(1000, 0.5, None)])
    out = tmp_path / "out"
    (out / "report.html").mkdir(parents=True)
    result = invoke(["report", str(runs), "--backend", "numpy", "--out", str(out), "--html"])
    assert result.exit_code == 2, result.output
    assert "report.html' is a folder; etgl writes that file there" in one_paragraph(result.output)
    assert sorted(p.name for p in out.iterdir()) == ["report.html"]


# --------------------------------------------------------------------------- report --html


class _Page(HTMLParser):
    """What a report page holds: its tables (cell texts), images, links, scripts."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[list[str]]] = []
        self.images: list[str] = []
        self.links: list[str] = []
        self.external: list[str] = []
        self.scripts = 0
        self.pre: list[str] = []
        self._cell: list[str] | None = None
        self._in_pre = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = dict(attrs)
        for key in ("src", "href"):
            if (values.get(key) or "").startswith(("http:", "https:", "//")):
                self.external.append(values[key] or "")
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "img":
            self.images.append(values.get("src") or "")
        elif tag == "a":
            self.links.append(values.get("href") or "")
        elif tag == "script":
            self.scripts += 1
        elif tag == "pre":
            self._in_pre = True
            self.pre.append("")

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell))
            self._cell = None
        elif tag == "pre":
            self._in_pre = False

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)
        if self._in_pre:
            self.pre[-1] += data


def test_report_html_is_one_self_contained_page_of_the_tables_figures_and_runs(
    hand_runs: Path,
) -> None:
    import base64

    result = invoke(["report", str(hand_runs), "--at", "1k,3k", "--backend", "numpy", "--html"])
    assert result.exit_code == 0, result.output
    page = _Page()
    page.feed((hand_runs / "report.html").read_text(encoding="utf-8"))
    assert page.external == [] and page.scripts == 0  # readable offline, nothing fetched
    summary, poi, runs = page.tables
    assert summary[0][:3] == ["method", "runs", "frames"]
    assert summary[0][3:] == [
        "final success",
        "best success",
        "final coverage",
        "best coverage",
        "success@1k",
        "success@3k",
    ]
    ddpg, etgl = summary[1], summary[2]  # the numbers of the hand-computed test above
    assert ddpg[:3] == ["ddpg", "4/4", "3k"] and ddpg[3].startswith("0.45 [")
    assert ddpg[4].startswith("0.50 [") and ddpg[5].startswith("0.25 [")
    assert etgl[:3] == ["etgl-model", "2/3 (1 interrupted)", "3k-4k (mixed)"]
    assert etgl[3].startswith("0.75 [") and etgl[7].startswith("0.60 [")
    assert etgl[8].startswith("0.75 [") and etgl[8].endswith("(2/3)")  # 2 of 3 got to 3k
    assert poi == [
        ["P(row > column)", "ddpg", "etgl-model"],
        ["ddpg", "-", "0.19"],
        ["etgl-model", "0.81", "-"],
    ]
    # Every figure the report drew, embedded as a PNG, and saved beside the page too.
    figures = sorted(p.name for p in hand_runs.glob("*.png"))
    assert figures == ["coverage.png", "success.png", "terminal-wallmaze.png"]
    assert len(page.images) == 3
    for src in page.images:
        head, data = src.split(",", 1)
        assert head == "data:image/png;base64" and base64.b64decode(data)[:4] == b"\x89PNG"
    # The runs: one row each, a link to its folder (relative, so the page can move with them)
    # and its whole config.
    assert runs[0][:6] == ["method", "seed", "status", "frames", "final", "best"]
    statuses = {(row[0], row[1]): row[2] for row in runs[1:]}
    assert statuses[("etgl-model", "2")] == "interrupted" and len(statuses) == 7
    assert {(hand_runs / link).resolve() for link in page.links} == {
        p.resolve() for p in hand_runs.iterdir() if p.is_dir()
    }
    assert len(page.pre) == 7 and all('[env]\nname = "wallmaze"' in text for text in page.pre)
    assert "report.html" in result.output


# What a headless Chromium needs here: no sandbox (root, containers), no GPU, and no network
# traffic of its own (QUIC, background updates, sync), in a fresh profile.
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium() -> str:
    """Chromium's path; without one, a skip, except under CI=true (.ci/run installs Debian's
    chromium there), where a missing browser fails the test instead of hiding it."""
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    if os.environ.get("ETGL_NO_BROWSER"):  # .ci/run tried and could not install it
        pytest.skip(f"no chromium: .ci/run {os.environ['ETGL_NO_BROWSER']}")
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail("CI=true and no chromium on PATH: .ci/run installs Debian's chromium")
    pytest.skip("no chromium (Debian package chromium: apt-get install -y chromium)")


def test_the_browser_test_skips_only_outside_ci(monkeypatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception):
        chromium()
    monkeypatch.setenv("CI", "true")
    monkeypatch.delenv("ETGL_NO_BROWSER", raising=False)
    with pytest.raises(pytest.fail.Exception, match="CI=true and no chromium"):
        chromium()
    monkeypatch.setenv("ETGL_NO_BROWSER", "could not install chromium")
    with pytest.raises(pytest.skip.Exception, match="could not install chromium"):
        chromium()


def test_ci_installs_chromium_or_stops_saying_why(tmp_path: Path) -> None:
    """.ci/run on a machine without chromium: apt-get installs it, then make test runs under
    CI=true; when it cannot, .ci/run says why and make test runs with the reason passed on
    (ETGL_NO_BROWSER), the one case where the browser test may skip."""
    root = Path(__file__).resolve().parents[1]
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("bash", "chmod", "dirname", "id"):
        (bin_dir / tool).symlink_to(shutil.which(tool) or tool)
    log = tmp_path / "log"

    def stub(name: str, body: str) -> None:
        (bin_dir / name).write_text(f"#!{shutil.which('bash')}\n{body}\n")
        (bin_dir / name).chmod(0o755)

    stub("make", f'echo "make $* CI=$CI NO_BROWSER=${{ETGL_NO_BROWSER:+set}}" >> {log}')
    env = {"PATH": str(bin_dir), "HOME": str(tmp_path)}
    stub("apt-get", f'echo "apt-get $*" >> {log}; exit 100')
    done = subprocess.run([str(root / ".ci" / "run")], env=env, capture_output=True, text=True)
    assert done.returncode == 0 and "could not install chromium" in done.stderr
    assert log.read_text().splitlines()[-1] == "make test CI=true NO_BROWSER=set"
    chromium_stub = f"echo > {bin_dir}/chromium; chmod +x {bin_dir}/chromium"  # installed
    stub("apt-get", f'echo "apt-get $*" >> {log}; {chromium_stub}')
    log.unlink()
    done = subprocess.run([str(root / ".ci" / "run")], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert log.read_text().splitlines() == [
        "apt-get install -y chromium",
        "make test CI=true NO_BROWSER=",
    ]


def test_report_html_renders_in_headless_chromium(hand_runs: Path, tmp_path: Path) -> None:
    from PIL import Image

    browser = chromium()
    assert invoke(["report", str(hand_runs), "--backend", "numpy", "--html"]).exit_code == 0
    shot = tmp_path / "page.png"
    subprocess.run(
        [
            browser,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={tmp_path / 'chromium-profile'}",
            "--window-size=1280,2400",
            f"--screenshot={shot}",
            (hand_runs / "report.html").resolve().as_uri(),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    pixels = np.asarray(Image.open(shot).convert("L"))
    assert pixels.shape == (2400, 1280)
    # Tables and figures drawn: a good share of the page is not background.
    assert (pixels < 200).mean() > 0.02


def test_a_sweeps_device_is_refused_where_it_cannot_apply(tmp_path: Path, monkeypatch) -> None:
    """--device places each population's stacked update: refused beside --population 1, with
    Ray, for an unknown name, and (here, without a GPU) for cuda; a dry run too, nothing
    written. Where it applies, each population job carries it to its members' update."""
    from etgl_cli.experiments.jobs import Job, PopulationJob
    from etgl_cli.experiments.sweep import pack_populations

    out = tmp_path / "sweep"
    base = ["compare", "--env", "wallmaze", "--methods", "ddpg", "--n-seeds", "2"]
    base += ["--frames", "1000", "--workers", "1", "--no-live", "--out", str(out)]
    cases = [
        (["--device", "cuda"], "--population 1 trains each trial alone"),
        (["--device", "cuda", "--population", "2", "--executor", "ray"], "not offered yet"),
        (["--device", "gpu", "--population", "2"], "give one of cpu, cuda"),
    ]
    monkeypatch.setattr("torch.cuda.is_available", lambda: False)
    cases.append((["--device", "cuda", "--population", "2", "--dry-run"], "sees no CUDA GPU"))
    for extra, words in cases:
        result = invoke([*base, *extra])
        assert result.exit_code == 2, (extra, result.output)
        assert words in one_paragraph(result.output.split("error: ")[-1]), (extra, result.output)
        assert not out.exists()
    from etgl_cli.experiments.jobs import run_unit

    config = cfg.resolve(flag_data={"preset": "ddpg", "env": {"name": "wallmaze"}})
    jobs = [
        Job(f"t{seed}", {**config.model_dump(mode="json"), "seed": seed}, str(tmp_path / f"{seed}"))
        for seed in (0, 1)
    ]
    (unit,) = pack_populations(jobs, 2, "cuda")
    assert isinstance(unit, PopulationJob) and unit.device == "cuda"
    lone = pack_populations(jobs[:1], 2, "cuda")  # its update on the GPU too, not the CPU
    assert [type(u) for u in lone] == [PopulationJob] and lone[0].device == "cuda"
    assert pack_populations(jobs[:1], 2) == jobs[:1]  # on the CPU: a single trial, as before
    seen: dict[str, str] = {}

    def population_run(pairs, frames=None, device="cpu"):
        seen["device"] = device
        return {}, None

    monkeypatch.setattr("etgl_cli.population.run_or_resume_population", population_run)
    run_unit(unit)
    assert seen == {"device": "cuda"}


@pytest.mark.parametrize("name", ["../evil", "..-evil", ".hidden", "-x", "+=y", "_a"])
def test_a_refused_variant_name_suggests_one_that_is_accepted(tmp_path: Path, name: str) -> None:
    path = tmp_path / "variants.toml"
    path.write_text(f'["{name}"]\nexplorer.budget = 3\n')
    with pytest.raises(UserError) as refused:
        methods_.load_variants(path, "wallmaze")
    found = re.search(r"\(e\.g\. '([^']+)'\)", str(refused.value))
    assert found is not None, str(refused.value)
    path.write_text(f'["{found.group(1)}"]\nexplorer.budget = 3\n')
    assert found.group(1) in methods_.load_variants(path, "wallmaze")  # no endless loop


def test_a_plans_command_line_is_printed_whole_into_a_log() -> None:
    """Into a file or pipe (80 columns) a table's caption wraps; the command a plan records is
    printed after it on one line, so a command copied from a log runs as one."""
    args = ["compare", "--env", "wallmaze", "--methods", "ddpg,etgl-model", "--seeds", "0..1"]
    result = invoke([*args, "--frames", "1000", "--quick", "--dry-run"])
    assert result.exit_code == 0, result.output
    line = next(x for x in result.output.splitlines() if x.startswith("command: "))
    assert line.endswith("--frames 1000 --quick") and len(line) > 80, line
    assert "--methods ddpg,etgl-model --seeds 0..1" in line
    # Its cost was measured by probes: they ran (in a temporary folder), so it says so.
    said = " ".join(result.output.split())
    assert "nothing was written; the probes ran in a temporary folder" in said


def test_evaluations_due_follow_the_one_per_boundary_rule() -> None:
    from etgl_cli.trial_state import evaluations_due

    ends = [500, 1000, 1500, 2000]
    assert evaluations_due(ends, 66) == 4  # every boundary passed a multiple: one each
    assert evaluations_due(ends, 300) == 4  # 300, 600, 1200, 1800 fall in each episode
    assert evaluations_due(ends, 1000) == 2  # at 1000 and 2000
    assert evaluations_due([300, 700, 1100], 500) == 2  # 500 at 700, 1000 at 1100
    assert evaluations_due([], 100) == 0


def test_a_report_counts_no_evaluation_missing_where_episodes_outlast_eval_every(
    tmp_path: Path,
) -> None:
    """U-maze episodes are 500 frames; --quick at 3,000 frames evaluates every 100, so one
    evaluation per episode is all a run makes: none is missing until a row is lost."""
    run = tmp_path / "runs" / "s0"
    args = ["train", "--env", "umaze", "--preset", "ddpg", "--quick", "--frames", "3000"]
    trained = invoke([*args, "--out", str(run), "--quiet"])
    assert trained.exit_code == 0, trained.output
    report = invoke(["report", str(tmp_path / "runs")])
    assert report.exit_code == 0, report.output
    assert "missing" not in report.output
    metrics = run / "metrics.csv"
    lines = metrics.read_text().splitlines(keepends=True)
    metrics.write_text("".join(lines[:2] + lines[3:]))  # an evaluation row lost
    report = invoke(["report", str(tmp_path / "runs")])
    assert "1 evaluation missing" in " ".join(report.output.split())


def test_a_report_table_shows_a_long_method_label_short_with_it_in_full_below(
    tmp_path: Path,
) -> None:
    """The main job's label (a preset and five settings) folded into the method column was
    15 lines tall; the table shows the legend's short label and the caption gives it whole
    (as text: its brackets are not rich markup, which used to swallow them)."""
    import shutil

    shutil.copytree(Path(__file__).parents[1] / "results" / "main-job", tmp_path / "main-job")
    result = CliRunner().invoke(app, ["report", str(tmp_path / "main-job")], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    full = (
        "etgl-model[algo.preact_l2=0.001,explorer.decay=0.999988,explorer.stop=goal,"
        "schedule.warmup_acting=actor,schedule.eval_actor=target]"
    )
    assert f"etgl-model[algo.preact_l2=0.001,~]: {full}" in result.output
    rows = [line for line in result.output.splitlines() if line.startswith("│ etgl-model")]
    assert rows and all("explorer.stop" not in row for row in rows), rows
