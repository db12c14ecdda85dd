"""DDPG targets, one-step windows and soft updates, against values computed by hand."""

from __future__ import annotations

import numpy as np
import torch

from conftest import make_episode
from etgl_cli.algorithms.ddpg import DDPG, DDPGConfig, ddpg_actor_step
from etgl_cli.protocols import Sample, Targets
from etgl_cli.storage import EpisodeStorage
from etgl_plugins.returns.one_step import OneStepConfig, OneStepReturns


def _probe_critic(algo: DDPG) -> None:
    """Make the target critic compute Q'(x, a) = relu(x_0) (hidden [1]) by hand-set weights."""
    first, _, last = algo.critic_target.net
    with torch.no_grad():
        first.weight.zero_()
        first.weight[0, 0] = 1.0
        first.bias.zero_()
        last.weight.fill_(1.0)
        last.bias.zero_()


def _algo(ctx) -> DDPG:
    return DDPG(DDPGConfig(hidden=[1]), ctx)


def test_target_is_reward_plus_discounted_target_q(ctx):
    algo = _algo(ctx)
    _probe_critic(algo)
    targets = Targets(
        inputs=np.zeros((3, 4), np.float32),
        actions=np.zeros((3, 2), np.float32),
        ret=np.array([-1.0, 10.0, -1.9], np.float32),
        discount=np.array([0.9, 0.0, 0.81], np.float32),
        bootstrap_input=np.array([[2, 0, 0, 0], [5, 0, 0, 0], [-3, 0, 0, 0]], np.float32),
    )
    y = algo.target_values(targets).numpy()
    # By hand: -1 + 0.9 * relu(2) = 0.8; 10 + 0 * 5 = 10; -1.9 + 0.81 * relu(-3) = -1.9
    np.testing.assert_allclose(y, [0.8, 10.0, -1.9], rtol=1e-6)


def test_k_windows_are_averaged(ctx):
    algo = _algo(ctx)
    _probe_critic(algo)
    targets = Targets(
        inputs=np.zeros((1, 4), np.float32),
        actions=np.zeros((1, 2), np.float32),
        ret=np.array([[-1.0, -1.9]], np.float32),
        discount=np.array([[0.9, 0.81]], np.float32),
        bootstrap_input=np.array([[[1, 0, 0, 0], [2, 0, 0, 0]]], np.float32),
    )
    # (-1 + 0.9 * 1 + -1.9 + 0.81 * 2) / 2 = (-0.1 + -0.28) / 2 = -0.19
    np.testing.assert_allclose(algo.target_values(targets).numpy(), [-0.19], rtol=1e-5)


def test_one_step_targets_from_storage(ctx):
    storage = EpisodeStorage(50, 2, 2, 2, horizon=10, page=4)
    storage.insert(make_episode([-1, -1, 10], obs_start=0, success=True))
    storage.insert(make_episode([-1, -1], obs_start=20, success=False))
    estimator = OneStepReturns(OneStepConfig(), ctx)
    slots = np.concatenate(
        [
            storage.window(storage.live[:1], np.array([3]))[0][0],
            storage.window(storage.live[3:4], np.array([2]))[0][0],
        ]
    )
    sample = Sample(storage, slots, storage.desired[slots], np.zeros(len(slots), bool))
    t = estimator.targets(sample)
    np.testing.assert_allclose(t.ret, [-1, -1, 10, -1, -1])
    # gamma = 0.9; the terminal step has no bootstrap; the truncated last step bootstraps.
    np.testing.assert_allclose(t.discount, [0.9, 0.9, 0.0, 0.9, 0.9], rtol=1e-6)
    # Bootstrap inputs are next observations (obs + 1) next to the goal.
    np.testing.assert_allclose(t.bootstrap_input[:, 0], [1, 2, 3, 21, 22])
    np.testing.assert_allclose(t.bootstrap_input[:, 2:], 9.0)
    np.testing.assert_allclose(t.inputs[:, 0], [0, 1, 2, 20, 21])


def test_soft_update_moves_targets_by_tau(ctx):
    algo = DDPG(DDPGConfig(hidden=[8], tau=0.25), ctx)
    before = [p.detach().clone() for p in algo.critic_target.parameters()]
    rng = np.random.default_rng(0)
    targets = Targets(
        inputs=rng.standard_normal((16, 4)).astype(np.float32),
        actions=rng.uniform(-1, 1, (16, 2)).astype(np.float32),
        ret=rng.standard_normal(16).astype(np.float32),
        discount=np.full(16, 0.9, np.float32),
        bootstrap_input=rng.standard_normal((16, 4)).astype(np.float32),
    )
    stats = algo.update(targets)
    assert set(stats) >= {"critic_loss", "actor_loss", "td_error"}
    for old, online, new in zip(
        before, algo.critic.parameters(), algo.critic_target.parameters(), strict=True
    ):
        np.testing.assert_allclose(new, 0.75 * old + 0.25 * online.detach(), rtol=1e-5, atol=1e-7)


def test_actor_step_moves_the_actor_through_the_critic_not_the_critic(ctx):
    algo = DDPG(DDPGConfig(hidden=[16, 16]), ctx)
    rng = np.random.default_rng(1)
    x = torch.from_numpy(rng.standard_normal((32, 4)).astype(np.float32))
    critic_before = [p.detach().clone() for p in algo.critic.parameters()]
    actor_before = [p.detach().clone() for p in algo.actor.parameters()]
    # the actor's half of an update: through the critic, not into it
    ddpg_actor_step(algo.stacks, algo.config, x[None], None)
    for old, new in zip(critic_before, algo.critic.parameters(), strict=True):
        assert torch.equal(old, new.detach())
    assert not algo.stacks.critic.grad.any()  # the critic got no gradient
    assert algo.stacks.actor.grad.any()
    assert any(
        not torch.equal(o, n.detach())
        for o, n in zip(actor_before, algo.actor.parameters(), strict=True)
    )
    algo.sync_inference()  # the numpy policy follows the actor once synced (per update phase)
    obs = {
        "observation": np.array([0.3, -0.2], np.float32),
        "achieved_goal": np.array([0.3, -0.2], np.float32),
        "desired_goal": np.array([1.0, 2.0], np.float32),
    }
    with torch.no_grad():
        expected = algo.actor(torch.tensor([[0.3, -0.2, 1.0, 2.0]])).numpy()[0]
    np.testing.assert_allclose(algo.policy()(obs), expected, rtol=1e-5, atol=1e-6)
    assert np.all(np.abs(algo.policy()(obs)) <= 1.0)


def test_same_seed_same_networks(ctx):
    a, b = DDPG(DDPGConfig(), ctx), DDPG(DDPGConfig(), ctx)
    for p, q in zip(a.actor.parameters(), b.actor.parameters(), strict=True):
        assert torch.equal(p, q)


def _saturated_actor(ctx, bias: float):
    """An actor with hidden [1] whose tanh input is z = bias for every state (saturated)."""
    from etgl_cli.algorithms.common import Actor

    actor = Actor(4, 2, [1], ctx.action_low, ctx.action_high)
    first, last = actor.net._etgl_linears
    with torch.no_grad():
        first.weight.zero_()
        first.bias.zero_()
        last.weight.zero_()
        last.bias.fill_(bias)
    return actor


def _low_corner_critic():
    """A critic stack with Q(x, a) = -(a_0 + a_1) on the action box: it prefers the low corner
    (one hidden unit, relu(100 - a_0 - a_1) - 100)."""
    from etgl_cli.algorithms.common import Critic

    critic = Critic(4, 2, [1])
    first, last = critic.net._etgl_linears
    with torch.no_grad():
        first.weight.copy_(torch.tensor([[0.0, 0.0, 0.0, 0.0, -1.0, -1.0]]))
        first.bias.fill_(100.0)
        last.weight.fill_(1.0)
        last.bias.fill_(-100.0)
    return critic.stack


def test_actor_objective_adds_the_preactivation_penalty_by_hand(ctx):
    from etgl_cli.algorithms.losses import deterministic_actor_grad

    actor = _saturated_actor(ctx, 2.0)
    box, x = (actor.scale, actor.offset), torch.zeros(1, 3, 4)
    # By hand: a = tanh(2) on both axes, Q = -2 tanh(2) = -1.92806; z^2 = 4 on every entry
    plain = float(deterministic_actor_grad(actor.stack, _low_corner_critic(), x, box, 0.0)[0])
    penalised = float(deterministic_actor_grad(actor.stack, _low_corner_critic(), x, box, 0.01)[0])
    assert abs(plain - 2 * np.tanh(2.0)) < 1e-6
    assert abs(penalised - (2 * np.tanh(2.0) + 0.01 * 4.0)) < 1e-6
    # and its gradient in the output bias, summed over the 3 states: 3 d/dz_j of
    # -mean_j Q_j + l2 mean z^2 = (1 - tanh(z)^2) + l2 * 2 z / |A|, by hand
    by_hand = (1 - np.tanh(2.0) ** 2) + 0.01 * 2 * 2.0 / 2
    np.testing.assert_allclose(actor.stack.grad_biases[-1][0, 0].numpy(), by_hand, rtol=1e-5)


def test_preactivation_penalty_brings_a_saturated_actor_back(ctx):
    """Saturated at the high corner (z = 16, as measured in a main-job seed whose greedy policy
    never learned) while the critic prefers the low one: the tanh gradient (~1e-14) is far
    below Adam's epsilon, so without the penalty the actor never moves; with it, it follows."""
    from etgl_cli.algorithms.losses import deterministic_actor_grad
    from etgl_cli.algorithms.stacked import FlatAdam

    critic = _low_corner_critic()
    x = torch.zeros(1, 8, 4)
    finals = {}
    for l2 in (0.0, 1e-3):
        actor = _saturated_actor(ctx, 16.0)
        adam = FlatAdam.of(actor.stack, 1e-2)
        for _ in range(2000):
            deterministic_actor_grad(actor.stack, critic, x, (actor.scale, actor.offset), l2)
            adam.step()
        finals[l2] = actor(x[0])[0].detach().numpy()
    assert (finals[0.0] > 0.999).all(), finals  # stuck in the corner it started in
    assert (finals[1e-3] < 0.0).all(), finals  # back through zero, towards the critic's corner


def test_ddpg_update_uses_preact_l2(ctx):
    """The option reaches the update: one step from the same start differs by the penalty."""
    targets = Targets(
        inputs=np.ones((4, 4), np.float32),
        actions=np.zeros((4, 2), np.float32),
        ret=np.zeros(4, np.float32),
        discount=np.zeros(4, np.float32),
        bootstrap_input=np.ones((4, 4), np.float32),
    )
    actors = []
    for l2 in (0.0, 10.0):
        algo = DDPG(DDPGConfig(hidden=[8], preact_l2=l2), ctx)
        before = algo.actor.with_preactivation(torch.ones(1, 4))[1].abs().sum()
        algo.update(targets)
        after = algo.actor.with_preactivation(torch.ones(1, 4))[1].abs().sum()
        actors.append(float((after - before).detach()))
    # a large penalty shrinks |z|; without it the step follows the critic alone
    assert actors[1] < 0 and actors[1] < actors[0]


def test_actor_first_steps_the_actor_on_the_critic_before_its_update(ctx):
    targets = Targets(
        inputs=np.random.default_rng(0).normal(size=(16, 4)).astype(np.float32),
        actions=np.random.default_rng(1).uniform(-1, 1, size=(16, 2)).astype(np.float32),
        ret=np.ones(16, np.float32),
        discount=np.zeros(16, np.float32),
        bootstrap_input=np.zeros((16, 4), np.float32),
    )
    algos = {
        order: DDPG(DDPGConfig(hidden=[8], update_order=order), ctx)
        for order in ("critic-first", "actor-first")
    }
    alone = DDPG(DDPGConfig(hidden=[8]), ctx)  # the same start: only the actor's step
    ddpg_actor_step(alone.stacks, alone.config, torch.from_numpy(targets.inputs)[None], None)
    for algo in algos.values():
        algo.update(targets)
    first, second = algos["critic-first"], algos["actor-first"]
    for p, q in zip(first.critic.parameters(), second.critic.parameters(), strict=True):
        assert torch.equal(p, q)  # the critic's step does not depend on the order
    for p, q in zip(second.actor.parameters(), alone.actor.parameters(), strict=True):
        assert torch.equal(p, q)  # actor-first: the step on the critic as it was
    assert any(
        not torch.equal(p, q)
        for p, q in zip(first.actor.parameters(), second.actor.parameters(), strict=True)
    )
