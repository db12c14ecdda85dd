"""The end-of-run checkpoint holds every component's state, and restores it exactly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from test_population import member_ctx, random_targets

from etgl_cli.algorithms.ddpg import DDPG, DDPGConfig
from etgl_cli.algorithms.sac import SAC, SACConfig
from etgl_cli.algorithms.td3 import TD3, TD3Config
from etgl_cli.build import build_components
from etgl_cli.component_state import restore_checkpoint
from etgl_cli.config import parse_set, resolve
from etgl_cli.trial_open import run_trial

SETTINGS = [
    "schedule.frames=500",
    "schedule.warmup=200",
    "schedule.eval_every=500",
    "schedule.eval_episodes=1",
    "schedule.updates_per_episode=2",
]
BUFFER = {
    "ddpg": ["buffer.capacity=2000"],
    "etgl-model": ["buffer.beta_capacity=2000", "buffer.e_capacity=500"],
}


def _config(preset: str, *extra: str):
    return resolve(
        set_data=parse_set([*SETTINGS, *BUFFER[preset], *extra]), flag_data={"preset": preset}
    )


@pytest.mark.parametrize("preset", ["ddpg", "etgl-model"])
def test_checkpoint_restores_networks_buffer_and_streams(tmp_path, preset):
    config = _config(preset, "seed=4")
    run_trial(config, tmp_path / "run")
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    fresh = build_components(config)
    counters = restore_checkpoint(fresh, state)
    assert counters["frames"] == 500 and counters["episodes"] == 5
    assert len(fresh.buffer) == 500
    # Same networks: the restored actor acts exactly like the saved one.
    saved_actor = state["algo"]["actor"]
    for name, tensor in fresh.algo.actor.state_dict().items():
        assert torch.equal(tensor, saved_actor[name]), name
    # Same streams: a second restore draws the same mini-batch and the same exploration noise.
    other = build_components(config)
    restore_checkpoint(other, state)
    a = fresh.buffer.sample_batches(1, 16, 1.0)[0]
    b = other.buffer.sample_batches(1, 16, 1.0)[0]
    assert np.array_equal(a.slots, b.slots) and np.array_equal(a.goals, b.goals)
    obs, _ = fresh.env.reset()
    other.env.reset()
    act_a = fresh.explorer.act(obs, fresh.algo.policy()).action
    act_b = other.explorer.act(obs, other.algo.policy()).action
    assert np.array_equal(act_a, act_b)
    # And a fresh build without the checkpoint would not have drawn those: its explorer acts
    # from the first draws of its stream (and an untrained actor), not from where training was.
    untouched = build_components(config)
    assert len(untouched.buffer) == 0
    untouched.env.reset()  # the model explorer reads the env's state
    act_u = untouched.explorer.act(obs, untouched.algo.policy()).action
    assert not np.array_equal(act_u, act_a)


BEFORE_FLAT_STACKS = Path(__file__).parent / "data" / "checkpoints_before_flat_stacks.pt"
ALGORITHMS = {
    "ddpg": (DDPG, DDPGConfig(hidden=[8, 8], preact_l2=1e-3)),
    "td3": (TD3, TD3Config(hidden=[8, 8], policy_delay=2)),
    "sac": (SAC, SACConfig(hidden=[8, 8])),
}


def _tensors_close(got: Any, expected: Any, where: str) -> None:
    """Nested dicts and lists of tensors (and plain values) equal, tensors to 1e-5."""
    if isinstance(expected, dict):
        assert sorted(got, key=str) == sorted(expected, key=str), where
        for key in expected:
            _tensors_close(got[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, list | tuple):
        assert len(got) == len(expected), where
        for i, (a, b) in enumerate(zip(got, expected, strict=True)):
            _tensors_close(a, b, f"{where}[{i}]")
    elif isinstance(expected, torch.Tensor) and expected.is_floating_point():
        torch.testing.assert_close(torch.as_tensor(got), expected, rtol=1e-5, atol=1e-5)
    elif isinstance(expected, torch.Tensor):
        assert torch.equal(torch.as_tensor(got), expected), where
    else:
        assert got == expected, where


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_an_algorithm_checkpoint_from_before_flat_stacks_loads_and_goes_on_as_it_did(name):
    """DDPG, TD3 and SAC states saved by the update before flat stacks (per-network
    ``torch.optim.Adam``, autograd: ``tests/data/checkpoints_before_flat_stacks.py``) load into
    today's, and its next 3 updates give that code's statistics and state (networks, targets,
    Adam moments, step counts, temperature, random streams), to rounding."""
    saved = torch.load(BEFORE_FLAT_STACKS, weights_only=False)[name]
    kind, config = ALGORITHMS[name]
    algo = kind(config, member_ctx(0))  # another seed: everything comes from the checkpoint
    algo.load_state_dict(saved["checkpoint"])
    _tensors_close(algo.state_dict(), saved["checkpoint"], "loaded")
    rng = np.random.default_rng(11)
    for i in range(5):  # the batches before the checkpoint
        random_targets(rng, 16, 3 if i % 2 else None, per=True)
    for i, expected in enumerate(saved["next_stats"]):
        stats = algo.update(random_targets(rng, 16, 3 if i % 2 else None, per=True))
        _tensors_close({k: torch.as_tensor(v) for k, v in stats.items()}, expected, f"update {i}")
    _tensors_close(algo.state_dict(), saved["after"], "after")
