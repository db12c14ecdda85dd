"""One definition of "the same trial" and one comparison of configs (``config.identity``): a
run folder continues only the config it was started with (its length aside), every place
that compares two configs flattens them alike, and a value is written one way."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import tomllib

from etgl_cli import config as cfg
from etgl_cli.errors import UserError
from etgl_cli.experiments.methods import Method
from etgl_cli.experiments.sweep import plan_differences
from etgl_cli.experiments.sweep_trials import TrialSpec
from etgl_cli.runfolder.run_config import check_unchanged, with_frames
from etgl_cli.runfolder.status import read_status
from etgl_cli.trial_open import run_or_resume, run_trial

TINY = [
    "schedule.frames=600",
    "schedule.warmup=200",
    "schedule.eval_every=300",
    "schedule.eval_episodes=1",
    "schedule.checkpoint_every=300",
    "schedule.updates_per_episode=2",
    "schedule.batch_size=32",
    "algo.hidden=[16, 16]",
    "buffer.capacity=2000",
]


def tiny(*extra: str) -> cfg.RunConfig:
    return cfg.resolve(set_data=cfg.parse_set([*TINY, *extra]), flag_data={"preset": "ddpg"})


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("identity") / "run"
    run_trial(tiny(), run_dir)
    return run_dir


def _folder_state(run_dir: Path) -> dict[str, Any]:
    return {
        "status": read_status(run_dir).get("status"),
        "summary": json.loads((run_dir / "summary.json").read_text())["frames"],
        "config": (run_dir / "config.toml").read_text(),
    }


@pytest.mark.parametrize("frames", [None, 1200], ids=["as-is", "extended"])
def test_a_run_folder_given_another_checkpoint_every_refuses_it_naming_it(
    finished_run: Path, frames: int | None
) -> None:
    """The sweep executors' ``run_or_resume`` once dropped checkpoint_every from the trial's
    identity, so a folder resumed (or extended) under another value kept the old one
    silently; it is refused now, and the folder is left as it was."""
    before = _folder_state(finished_run)
    other = tiny("schedule.checkpoint_every=150")
    with pytest.raises(UserError) as err:
        run_or_resume(other, finished_run, frames=frames)
    message = " ".join(str(err.value).split())
    assert "schedule.checkpoint_every (was 300, now 150)" in message
    assert "continues only the config it was started with" in message
    assert _folder_state(finished_run) == before


def test_the_same_trial_is_its_config_but_its_length() -> None:
    config = tiny()
    assert cfg.same_trial(config, with_frames(config, 10_000))
    for other in ("schedule.checkpoint_every=150", "schedule.eval_every=200", "seed=1"):
        assert not cfg.same_trial(config, tiny(other)), other
    assert cfg.trial_differences(config, tiny("seed=1")) == ["seed (was 0, now 1)"]
    # A population's members: the same trial but for the seed.
    assert cfg.population_key(config) == cfg.population_key(tiny("seed=3"))
    assert cfg.population_key(config.model_dump(mode="json")) == cfg.population_key(config)
    assert cfg.population_key(config) != cfg.population_key(tiny("schedule.checkpoint_every=9"))


def test_an_empty_table_flattens_to_itself() -> None:
    assert cfg.flatten({"env": {"name": "gym:X", "kwargs": {}}}) == {
        "env.name": "gym:X",
        "env.kwargs": {},
    }
    assert cfg.flatten({"a": {"b": {"c": [1, {"d": 2}]}}}) == {"a.b.c": [1, {"d": 2}]}
    assert cfg.flatten({}) == {}


GYM = {"env": {"name": "gym:FetchPush-v4"}}


@pytest.mark.parametrize(
    ("saved_sets", "now_sets", "change"),
    [
        ([], ["env.kwargs.continuing_task=false"], "(was {}, now {continuing_task = false})"),
        (["env.kwargs.continuing_task=false"], [], "(was {continuing_task = false}, now {})"),
    ],
    ids=["filled", "emptied"],
)
def test_a_resume_and_a_sweep_agree_that_an_emptied_or_filled_table_is_a_change(
    tmp_path: Path, saved_sets: list[str], now_sets: list[str], change: str
) -> None:
    """``env.kwargs = {}`` against ``env.kwargs.continuing_task = false``: the sweep's plan
    check refused it, the resume check let it through (an empty table had no key there)."""
    saved = cfg.resolve(set_data=cfg.parse_set(saved_sets), flag_data=GYM)
    now = cfg.resolve(set_data=cfg.parse_set(now_sets), flag_data=GYM)
    with pytest.raises(UserError, match="was changed since") as err:
        check_unchanged(tmp_path, now, saved.model_dump(mode="json"))
    assert f"env.kwargs {change}" in str(err.value)
    plan = {"kind": "t", "trials": [{"id": "a", "labels": {}, "config": saved.model_dump()}]}
    problems = plan_differences(plan, "t", [TrialSpec("a", now, {})])
    assert problems == [f"trials changed: a: env.kwargs {change}"]
    assert plan_differences(plan, "t", [TrialSpec("a", saved, {})]) == []


def test_a_retired_option_in_a_checkpoint_is_no_change(tmp_path: Path) -> None:
    config = tiny()
    saved = config.model_dump(mode="json")
    saved["explorer"]["retired_option"] = 3  # an option an older etgl had
    check_unchanged(tmp_path, config, saved)  # nothing to refuse
    saved["algo"]["hidden"] = [8]
    with pytest.raises(UserError, match=r"algo.hidden \(was \[8\], now \[16, 16\]\)"):
        check_unchanged(tmp_path, config, saved)


VALUES = ["5", "true", "a b", 'say "hi"', 0.1, 1e-4, 3, True, [0.3, 0.05], {"cell": 0.5}]


@pytest.mark.parametrize("value", VALUES, ids=[repr(v) for v in VALUES])
def test_a_value_is_written_as_toml_everywhere_and_reads_back(value: Any) -> None:
    """One writer: a plan's changes, ``etgl strategies`` and messages. A plan once showed the
    string "5" as 5, which --set reads back as a number."""
    from etgl_cli.describe import value_text

    written = cfg.toml_value(value)
    assert tomllib.loads(f"v = {written}")["v"] == value
    assert cfg.parse_value(written) == value
    assert value_text(value) == written == cfg.echoed_value(value)
    method = Method("m", {"preset": "ddpg", "env": {"option": value}})
    pair = method.changes()
    if not isinstance(value, dict):  # a table's options are pairs of their own
        assert pair == f"env.option={written}"
    assert cfg.parse_set([pair]) == {"env": {"option": value}}
