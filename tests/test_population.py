"""A population update: K DDPG, TD3 or SAC members stacked give each member the update of its own
single run (up to float reduction order), and a masked member does not move at all."""

from __future__ import annotations

import copy
import platform

import numpy as np
import pytest
import torch

from conftest import context_for
from etgl_cli.algorithms.ddpg import DDPG, DDPGConfig
from etgl_cli.algorithms.population import (
    PopulationDDPG,
    PopulationSAC,
    PopulationTD3,
    stacked_population,
)
from etgl_cli.algorithms.sac import SAC, SACConfig
from etgl_cli.algorithms.stacked import HELD_MEMORY, M_MMAP_THRESHOLD, keep_freed_memory
from etgl_cli.algorithms.td3 import TD3, TD3Config
from etgl_cli.protocols import Targets


def member_ctx(seed: int):
    box = {
        "action_low": np.array([-1.0, -0.25], np.float32),
        "action_high": np.array([1.0, 0.25], np.float32),
    }
    return context_for(seed, obs_dim=4, **box)


def random_targets(
    rng: np.random.Generator, batch: int = 32, windows: int | None = None, per: bool = False
):
    """``per``: with importance weights, as PER gives them (in (0, 1], the largest 1)."""
    shape = (batch,) if windows is None else (batch, windows)
    weights = rng.uniform(0.05, 1.0, batch).astype(np.float32) if per else None
    if weights is not None:
        weights /= weights.max()
    return Targets(
        inputs=rng.standard_normal((batch, 6)).astype(np.float32),
        actions=rng.uniform(-1, 1, (batch, 2)).astype(np.float32),
        ret=rng.standard_normal(shape).astype(np.float32),
        discount=rng.choice([0.0, 0.9], shape).astype(np.float32),
        bootstrap_input=rng.standard_normal((*shape, 6)).astype(np.float32),
        weights=weights,
    )


def networks(algo: DDPG | TD3 | SAC) -> list[torch.Tensor]:
    return [
        p.detach().clone()
        for name in ("actor", "critic", "actor_target", "critic_target")
        for p in getattr(algo, name).parameters()
    ]


@pytest.mark.parametrize(
    ("config", "windows", "per"),
    [
        ({}, None, False),
        ({"preact_l2": 1e-3}, None, False),
        ({"update_order": "actor-first"}, None, False),
        ({}, 3, False),  # avg-n: K windows per transition, averaged
        ({}, None, True),  # PER's importance weights, each member its own
        ({"update_order": "actor-first"}, 3, True),
    ],
)
def test_each_member_gets_its_single_runs_update(config, windows, per) -> None:
    cfg = DDPGConfig(hidden=[32, 32], **config)
    singles = [DDPG(cfg, member_ctx(seed)) for seed in range(3)]
    members = [DDPG(cfg, member_ctx(seed)) for seed in range(3)]
    population = PopulationDDPG(members)
    rng = np.random.default_rng(0)
    stats = []
    for round_ in range(30):
        # Member 1 is still warming up for the first 10 rounds: it gets no batch.
        batches = [
            None if (k == 1 and round_ < 10) else random_targets(rng, windows=windows, per=per)
            for k in range(3)
        ]
        pairs = zip(singles, batches, strict=True)
        expected = [s.update(b) if b is not None else None for s, b in pairs]
        stats.append((expected, population.update(batches)))
    population.write_back()
    for single, member in zip(singles, members, strict=True):
        assert member.updates == single.updates
        for a, b in zip(networks(single), networks(member), strict=True):
            np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=0, atol=1e-6)
    expected, got = stats[-1]
    for e, g in zip(expected, got, strict=True):
        np.testing.assert_allclose(float(g["critic_loss"]), float(e["critic_loss"]), rtol=1e-5)
        np.testing.assert_allclose(float(g["actor_loss"]), float(e["actor_loss"]), rtol=1e-5)
        np.testing.assert_allclose(g["td_error"].numpy(), e["td_error"].numpy(), atol=1e-5)
    assert [m.updates for m in members] == [30, 20, 30]


def test_a_masked_member_does_not_move() -> None:
    cfg = DDPGConfig(hidden=[16])
    members = [DDPG(cfg, member_ctx(seed)) for seed in range(2)]
    before = networks(members[0])
    population = PopulationDDPG(members)
    rng = np.random.default_rng(1)
    for _ in range(5):
        out = population.update([None, random_targets(rng)])
        assert out[0] is None and out[1] is not None
    population.write_back()
    for a, b in zip(before, networks(members[0]), strict=True):
        assert torch.equal(a, b)
    assert population.stacks.actor_adam.steps.tolist() == [0.0, 5.0]
    assert members[0].updates == 0 and members[1].updates == 5
    # A member joining later starts its Adam at step 1 (bias correction as a fresh run's).
    single = DDPG(cfg, member_ctx(0))
    batch = random_targets(rng)
    single.update(batch)
    population.update([batch, None])
    population.write_back()
    for a, b in zip(networks(single), networks(members[0]), strict=True):
        np.testing.assert_allclose(b.numpy(), a.numpy(), atol=1e-6)


def test_members_must_share_one_config_and_the_batch_count_must_match() -> None:
    a = DDPG(DDPGConfig(hidden=[16]), member_ctx(0))
    b = DDPG(DDPGConfig(hidden=[16], tau=0.5), member_ctx(1))
    with pytest.raises(ValueError, match="share one algorithm config"):
        PopulationDDPG([a, b])
    population = PopulationDDPG([a])
    with pytest.raises(ValueError, match="2 target batches for 1 members"):
        population.update([None, None])


def test_a_population_continues_members_that_have_updated_alone() -> None:
    # Built from members with Adam state (a resumed run): it takes their moments and steps.
    cfg = DDPGConfig(hidden=[16, 16])
    single, member = DDPG(cfg, member_ctx(3)), DDPG(cfg, member_ctx(3))
    rng = np.random.default_rng(2)
    for _ in range(5):
        batch = random_targets(rng)
        single.update(batch)
        member.update(batch)
    population = PopulationDDPG([member])
    assert population.stacks.critic_adam.steps.tolist() == [5.0]
    for _ in range(5):
        batch = random_targets(rng)
        single.update(batch)
        population.update([batch])
    population.write_back()
    for a, b in zip(networks(single), networks(member), strict=True):
        np.testing.assert_allclose(b.numpy(), a.numpy(), atol=1e-6)


def test_written_back_members_carry_their_adam_state_into_checkpoints_and_go_on_alone() -> None:
    # The other direction: a population's members, written back, are their single runs
    # whole (moments and step counts too), so a member's checkpoint resumes as a single run.
    cfg = DDPGConfig(hidden=[16, 16])
    singles = [DDPG(cfg, member_ctx(seed)) for seed in (4, 5)]
    members = [DDPG(cfg, member_ctx(seed)) for seed in (4, 5)]
    population = PopulationDDPG(members)
    rng = np.random.default_rng(7)
    for round_ in range(8):
        batches = [random_targets(rng), None if round_ < 3 else random_targets(rng)]
        for single, batch in zip(singles, batches, strict=True):
            if batch is not None:
                single.update(batch)
        population.update(batches)
    population.write_back()
    for single, member in zip(singles, members, strict=True):
        for name in ("actor_opt", "critic_opt"):
            ours = getattr(member, name).state_dict()["state"]
            theirs = getattr(single, name).state_dict()["state"]
            assert sorted(ours) == sorted(theirs) == list(range(6))
            for i in ours:
                a, b = ours[i], theirs[i]
                assert float(a["step"]) == float(b["step"])  # 8 and 5 updates
                for key in ("exp_avg", "exp_avg_sq"):
                    assert a[key].shape == b[key].shape
                    np.testing.assert_allclose(a[key].numpy(), b[key].numpy(), atol=1e-6)
        # Through a checkpoint's state dict, then five updates alone: the single run's.
        restored = DDPG(cfg, member_ctx(0))
        restored.load_state_dict(copy.deepcopy(member.state_dict()))  # as torch.save/load
        for _ in range(5):
            batch = random_targets(rng)
            single.update(batch)
            restored.update(batch)
        for a, b in zip(networks(single), networks(restored), strict=True):
            np.testing.assert_allclose(b.numpy(), a.numpy(), atol=2e-6)


@pytest.mark.parametrize(
    ("config", "windows", "per"),
    [
        ({}, None, False),
        ({"preact_l2": 1e-3, "policy_delay": 3}, None, False),
        ({}, 3, False),
        ({}, None, True),  # PER's importance weights
    ],
)
def test_each_td3_member_gets_its_single_runs_update(config, windows, per) -> None:
    # Twin critics, each member's own smoothing noise, and each member's own delayed actor
    # step: member 1 starts 5 rounds late, so its actor steps fall on other rounds.
    cfg = TD3Config(hidden=[32, 32], **config)
    singles = [TD3(cfg, member_ctx(seed)) for seed in range(3)]
    members = [TD3(cfg, member_ctx(seed)) for seed in range(3)]
    population = stacked_population(members)
    assert isinstance(population, PopulationTD3)
    rng = np.random.default_rng(0)
    for round_ in range(25):
        batches = [
            None if (k == 1 and round_ < 5) else random_targets(rng, windows=windows, per=per)
            for k in range(3)
        ]
        pairs = zip(singles, batches, strict=True)
        expected = [s.update(b) if b is not None else None for s, b in pairs]
        got = population.update(batches)
        for e, g in zip(expected, got, strict=True):
            assert (e is None) == (g is None)
            if e is not None:
                assert float(g["critic_loss"]) == pytest.approx(float(e["critic_loss"]), rel=1e-5)
                assert float(g["actor_loss"]) == pytest.approx(float(e["actor_loss"]), rel=1e-4)
    population.write_back()
    for single, member in zip(singles, members, strict=True):
        assert member.updates == single.updates
        for a, b in zip(networks(single), networks(member), strict=True):
            np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=0, atol=1e-6)
        # the smoothing-noise stream advanced exactly as the single run's
        assert torch.equal(member.generator.get_state(), single.generator.get_state())
    assert [m.updates for m in members] == [25, 20, 25]


def test_a_masked_td3_member_does_not_move_and_resumes_as_its_single_run() -> None:
    cfg = TD3Config(hidden=[16])
    members = [TD3(cfg, member_ctx(seed)) for seed in range(2)]
    single = TD3(cfg, member_ctx(1))
    before = networks(members[0])
    population = stacked_population(members)
    rng = np.random.default_rng(1)
    for _ in range(4):
        batch = random_targets(rng)
        single.update(batch)
        assert population.update([None, batch])[0] is None
    population.write_back()
    for a, b in zip(before, networks(members[0]), strict=True):
        assert torch.equal(a, b)
    # Written back, member 1 is its single run whole: Adam state, update count, stream.
    batch = random_targets(rng)
    single.update(batch)
    members[1].update(batch)
    for a, b in zip(networks(single), networks(members[1]), strict=True):
        np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=0, atol=1e-6)


def test_there_is_no_stacked_update_for_a_mixed_or_unknown_population() -> None:
    with pytest.raises(ValueError, match="no stacked update"):
        stacked_population(
            [
                DDPG(DDPGConfig(hidden=[16]), member_ctx(0)),
                TD3(TD3Config(hidden=[16]), member_ctx(1)),
            ]
        )


def sac_state(algo: SAC) -> list[torch.Tensor]:
    nets = ("actor", "critic", "critic_target", "actor_average")
    return [p.detach().clone() for n in nets for p in getattr(algo, n).parameters()] + [
        algo.log_alpha.detach().clone()
    ]


@pytest.mark.parametrize(
    ("config", "windows", "per"),
    [
        ({}, None, False),
        ({"autotune": False, "init_alpha": 0.2}, None, False),
        ({}, 3, False),
        ({}, None, True),  # PER's importance weights
    ],
)
def test_each_sac_member_gets_its_single_runs_update(config, windows, per) -> None:
    # Twin critics, each member's own reparameterisation noise and its own temperature.
    cfg = SACConfig(hidden=[32, 32], **config)
    singles = [SAC(cfg, member_ctx(seed)) for seed in range(3)]
    members = [SAC(cfg, member_ctx(seed)) for seed in range(3)]
    population = stacked_population(members)
    assert isinstance(population, PopulationSAC)
    rng = np.random.default_rng(0)
    for round_ in range(20):
        batches = [
            None if (k == 2 and round_ < 6) else random_targets(rng, windows=windows, per=per)
            for k in range(3)
        ]
        pairs = zip(singles, batches, strict=True)
        expected = [s.update(b) if b is not None else None for s, b in pairs]
        for e, g in zip(expected, population.update(batches), strict=True):
            assert (e is None) == (g is None)
            for key in ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy") * (
                e is not None
            ):
                assert float(g[key]) == pytest.approx(float(e[key]), rel=1e-4, abs=1e-6), key
    population.write_back()
    for single, member in zip(singles, members, strict=True):
        assert member.updates == single.updates
        for a, b in zip(sac_state(single), sac_state(member), strict=True):
            np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=0, atol=1e-6)
        assert torch.equal(member.generator.get_state(), single.generator.get_state())
    if cfg.autotune:  # the temperatures moved, each its own way
        assert len({float(m.log_alpha.detach()) for m in members}) == 3
    # Written back, a member goes on as its single run (Adam states of log_alpha too).
    batch = random_targets(rng, windows=windows, per=per)
    singles[0].update(batch)
    members[0].update(batch)
    for a, b in zip(sac_state(singles[0]), sac_state(members[0]), strict=True):
        np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=0, atol=1e-6)


KINDS = {
    "ddpg": (DDPG, DDPGConfig(hidden=[16, 16])),
    "td3": (TD3, TD3Config(hidden=[16, 16])),
    "sac": (SAC, SACConfig(hidden=[16, 16])),
}


def member_state(algo) -> list[torch.Tensor]:
    """Every tensor of a member's state: networks, targets, Adam moments, random streams."""
    state = algo.state_dict()
    tensors = [v for v in state.values() if isinstance(v, torch.Tensor)]
    for opt in ("actor_opt", "critic_opt"):
        for moments in state[opt]["state"].values():
            tensors += list(moments.values())
    return tensors + networks(algo)


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_a_stopped_member_with_nan_in_its_rows_changes_no_other_members_numbers(algo) -> None:
    """Member 1's critic goes NaN and it stops after round 3, as a run whose losses went
    non-finite does in a population: members 0 and 2 end bit for bit where they end beside a
    member 1 that goes on (the masked Adam step is the unmasked one's arithmetic)."""
    kind, config = KINDS[algo]
    ends = []
    for broken in (False, True):
        members = [kind(config, member_ctx(seed)) for seed in range(3)]
        population = stacked_population(members)
        rng = np.random.default_rng(4)
        for round_ in range(8):
            batches = [random_targets(rng, 16, per=True) for _ in range(3)]
            if broken and round_ == 2:
                with torch.no_grad():
                    critic = population.stacks.critic
                    critic.weights[-1][critic.member_rows(1)] = float("nan")
            if broken and round_ > 2:
                batches[1] = None
            stats = population.update(batches)
            assert all(torch.isfinite(stats[k]["critic_loss"]) for k in (0, 2))
        population.write_back()
        ends.append(members)
    clean, nan = ends
    assert not all(torch.isfinite(p).all() for p in nan[1].critic.parameters())
    for k in (0, 2):
        for a, b in zip(member_state(clean[k]), member_state(nan[k]), strict=True):
            assert torch.equal(a, b)


@pytest.mark.skipif(
    platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc only"
)
def test_a_population_has_glibc_hold_freed_memory_for_its_temporaries():
    """Every threshold keep_freed_memory sets is one glibc accepts (mallopt returns 1): a
    value past glibc's limit (its mmap threshold stops at 32 MiB) would leave the default,
    whose fresh pages cost a stacked update at K = 10 12-26% of its time."""
    assert keep_freed_memory() is True
    assert HELD_MEMORY[M_MMAP_THRESHOLD] <= 32 << 20


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_the_stacked_update_keeps_every_tensor_on_its_device(algo):
    """--device cuda moves the stacked networks, Adam and batches to the GPU. On the meta
    device (shapes, no data) any tensor left on the CPU raises, so this checks the placement
    without a GPU: members with Adam states already, a masked member, TD3's and SAC's draws."""
    kind, config = KINDS[algo]
    members = [kind(config, member_ctx(seed)) for seed in range(3)]
    for member in members:  # Adam states to carry over
        member.update(random_targets(np.random.default_rng(0), 16))
    population = stacked_population(members, device="meta")
    rng = np.random.default_rng(1)
    for masked, per in ((None, False), (0, True)):  # PER's weights go there too
        targets = [random_targets(rng, 16, per=per) for _ in range(3)]
        if masked is not None:
            targets[masked] = None
        out = population.update(targets)
        assert out[1] is not None and out[1]["td_error"].device.type == "meta"
    stacks = population.stacks
    for net in (stacks.actor, stacks.critic, stacks.actor_target, stacks.critic_target):
        assert net.flat.device.type == net.grad.device.type == "meta"
    for adam in (stacks.actor_adam, stacks.critic_adam):
        assert all(t.device.type == "meta" for t in (*adam.buffers(), adam.steps))
