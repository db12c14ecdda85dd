"""The end-of-run checkpoint holds every component's state, and restores it exactly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from etgl_cli.build import build_components
from etgl_cli.config import parse_set, resolve
from etgl_cli.trial import restore_checkpoint, run_trial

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
