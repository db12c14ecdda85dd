"""Every registered explorer x buffer x return estimator (x HER) trains on Wall-maze.

The TorchRL habit: one test runs every combination, which proves the parts are
interchangeable. Runs are tiny (two episodes, a couple of updates each), in-process.
DDPG runs the full matrix; every other algorithm (td3, sac) runs a covering design that
pairs every buffer with every explorer, gives every explorer and every buffer each return
estimator at least once (returns cycle against both), and runs HER over every buffer, so
each of its components meets each other kind of component without tripling the runtime.
"""

from __future__ import annotations

import csv
import itertools

import pytest

from etgl_cli import registry
from etgl_cli.config import parse_set, resolve
from etgl_cli.trial_open import run_trial

TINY = [
    "schedule.frames=200",
    "schedule.warmup=100",
    "schedule.eval_every=200",
    "schedule.eval_episodes=1",
    "schedule.updates_per_episode=2",
    "schedule.batch_size=16",
]
CAPACITY = {
    "fifo": "capacity",
    "reservoir": "capacity",
    "cer": "capacity",
    "per": "capacity",
    "rs-drb": "capacity",
    "gdrb": "beta_capacity",
}


def _combinations():
    explorers, buffers, returns = (registry.names(k) for k in ("explorers", "buffers", "returns"))
    for explorer, buffer, ret in itertools.product(explorers, buffers, returns):
        yield "ddpg", explorer, buffer, ret, "none"
    for buffer, ret in itertools.product(buffers, returns):  # HER over every buffer and return
        yield "ddpg", "gaussian", buffer, ret, "her"
    for algo in registry.names("algorithms"):
        if algo == "ddpg":
            continue
        for b, buffer in enumerate(buffers):
            for e, explorer in enumerate(explorers):
                yield algo, explorer, buffer, returns[(e + b) % len(returns)], "none"
            yield algo, "gaussian", buffer, returns[b % len(returns)], "her"


@pytest.mark.parametrize(
    ("algo", "explorer", "buffer", "returns", "relabel"), list(_combinations())
)
def test_combination_trains(tmp_path, algo, explorer, buffer, returns, relabel):
    sets = [*TINY, f"relabel.name={relabel}", f"buffer.{CAPACITY[buffer]}=1000"]
    config = resolve(
        set_data=parse_set(sets),
        flag_data={
            "env": {"name": "wallmaze"},
            "algo": {"name": algo},
            "explorer": {"name": explorer},
            "buffer": {"name": buffer},
            "returns": {"name": returns},
        },
    )
    result = run_trial(config, tmp_path / "run")
    assert result.frames >= 200 and result.updates > 0
    with (tmp_path / "run" / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows and float(rows[-1]["critic_loss"]) >= 0.0
