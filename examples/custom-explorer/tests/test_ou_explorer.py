"""Tests of the example explorer: copy them for your own.

They need the package installed next to etgl (``pip install -e examples/custom-explorer
--no-deps``) so that its entry point is registered; then ``pytest examples/custom-explorer``.
"""

from __future__ import annotations

import copy
import csv
import math

import numpy as np
import pytest
from etgl_ou_explorer import OUNoise
from typer.testing import CliRunner

from etgl_cli import config as cfg
from etgl_cli import registry
from etgl_cli.build import build_components
from etgl_cli.cli import app
from etgl_cli.errors import UserError

TINY = [
    "--preset",
    "ddpg",
    "--frames",
    "300",
    "--set",
    "schedule.warmup=100",
    "--eval-every",
    "300",
    "--set",
    "schedule.eval_episodes=1",
    "--set",
    "schedule.updates_per_episode=2",
    "--set",
    "schedule.batch_size=16",
    "--set",
    "buffer.capacity=2000",
]


def components(**explorer):
    """A whole trial's components, built through the registry as `etgl train` builds them."""
    config = cfg.resolve(
        flag_data={
            "preset": "ddpg",
            "env": "wallmaze",
            "explorer": {"name": "ou-noise", **explorer},
        }
    )
    return build_components(config)


def zero_policy(obs):
    return np.zeros(2, np.float32)


def test_the_entry_point_registers_the_explorer():
    entry = registry.get("explorers", "ou-noise")
    assert entry.obj is OUNoise
    assert "ou-noise" in registry.names("explorers")
    with pytest.raises(UserError, match="thetaa"):
        cfg.resolve(flag_data={"explorer": {"name": "ou-noise", "thetaa": 1.0}})


def test_noise_follows_the_ou_recursion_by_hand():
    explorer = components(theta=0.15, sigma=0.5, dt=0.01).explorer
    twin = copy.deepcopy(explorer.rng)  # the same stream, to read the normal draws from
    explorer.begin_episode({})
    first = explorer.act({}, zero_policy)
    second = explorer.act({}, zero_policy)
    z1, z2 = twin.standard_normal(2), twin.standard_normal(2)
    x1 = 0.0 + 0.15 * (0.0 - 0.0) * 0.01 + 0.5 * math.sqrt(0.01) * z1
    x2 = x1 + 0.15 * (0.0 - x1) * 0.01 + 0.5 * math.sqrt(0.01) * z2
    np.testing.assert_allclose(first.action, x1.astype(np.float32), rtol=1e-6)
    np.testing.assert_allclose(second.action, x2.astype(np.float32), rtol=1e-6)
    assert first.exploratory and first.stored


def test_episode_start_resets_the_noise_and_actions_stay_in_the_box():
    explorer = components(sigma=50.0, x0=0.25).explorer
    explorer.begin_episode({})
    for _ in range(20):
        action = explorer.act({}, zero_policy).action
        assert np.all(np.abs(action) <= 0.95)  # Wall-maze's action box
    explorer.begin_episode({})
    assert np.all(explorer.x == 0.25)


def test_state_dict_resumes_the_same_actions():
    explorer = components().explorer
    explorer.begin_episode({})
    explorer.act({}, zero_policy)
    saved = copy.deepcopy(explorer.state_dict())
    expected = [explorer.act({}, zero_policy).action for _ in range(5)]
    fresh = components().explorer
    fresh.load_state_dict(saved)
    got = [fresh.act({}, zero_policy).action for _ in range(5)]
    np.testing.assert_array_equal(np.stack(got), np.stack(expected))


def test_trains_from_the_cli(tmp_path):
    result = CliRunner().invoke(
        app, ["train", *TINY, "--explore", "ou-noise", "--quiet", "--out", str(tmp_path / "r")]
    )
    assert result.exit_code == 0, result.output
    with (tmp_path / "r" / "episodes.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) >= 3 and "ou_noise_norm" in rows[0]
    assert all(float(row["ou_noise_norm"]) > 0 for row in rows)
