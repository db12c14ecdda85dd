"""TD3 and SAC: targets, losses and updates against values computed by hand in numpy.

Tiny networks (one hidden unit) get hand-set weights: each critic computes a linear
Q(x, a) = w . [x, a] + shift (its ReLU unit is offset by 100 so it never clips), actors a
known function of the first input. Noise is the algorithm's own: the test clones its torch
generator (or numpy stream) and draws the same normals. Targets come from the real return
estimators on stored episodes (one that ends in success, one cut by the time limit), and the
expected values are written out from the episodes' rewards, not read from the ``Targets``.
"""

from __future__ import annotations

import io
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from conftest import make_episode
from etgl_cli.algorithms.common import TwinCritic
from etgl_cli.algorithms.ddpg import DDPG, DDPGConfig
from etgl_cli.algorithms.sac import SAC, GaussianActor, SACConfig
from etgl_cli.algorithms.td3 import TD3, TD3Config
from etgl_cli.cli import app
from etgl_cli.config import resolve
from etgl_cli.protocols import Sample, Targets
from etgl_cli.seeding import component_rng, component_seed
from etgl_cli.storage import EpisodeStorage
from etgl_plugins.returns.longest import LongestConfig, LongestNStepReturns
from etgl_plugins.returns.one_step import OneStepConfig, OneStepReturns

# An action box that is neither symmetric nor of unit width: half-widths (2, 0.5), centre (1, 0.5).
LOW = np.array([-1.0, 0.0], np.float32)
HIGH = np.array([3.0, 1.0], np.float32)
SCALE = (HIGH - LOW).astype(np.float64) / 2
OFFSET = (HIGH + LOW).astype(np.float64) / 2
GAMMA = 0.9  # the ctx fixture's
# Critic weights on [o0, o1, g0, g1, a0, a1]; the twins disagree about the action.
W1 = np.array([0.1, 0.0, 0.02, 0.0, 1.0, -2.0])
W2 = np.array([0.0, 0.3, 0.0, 0.02, -1.0, 1.0])


@pytest.fixture
def box_ctx(ctx):
    return SimpleNamespace(**{**vars(ctx), "action_low": LOW, "action_high": HIGH})


# --------------------------------------------------------------------------- hand-set nets


def set_linear_critic(critic: TwinCritic, index: int, w: np.ndarray, shift: float = 0.0) -> None:
    """Critic ``index`` of the twins (one hidden unit) computes w . [x, a] + shift."""
    with torch.no_grad():
        critic.weights[0][index] = torch.tensor(w, dtype=torch.float32)[:, None]
        critic.biases[0][index] = 100.0
        critic.weights[1][index] = 1.0
        critic.biases[1][index] = -100.0 + shift


def linear_q(w: np.ndarray, x: np.ndarray, a: np.ndarray, shift: float = 0.0) -> np.ndarray:
    return np.concatenate([x, a], axis=-1) @ w + shift


def set_actor_net(net: torch.nn.Sequential, out_weight: np.ndarray, out_bias: np.ndarray) -> None:
    """Hidden unit h = relu(0.05 x_0 + 0.5); outputs out_weight * h + out_bias."""
    first, last = net[0], net[2]
    with torch.no_grad():
        first.weight.zero_()
        first.weight[0, 0] = 0.05
        first.bias.fill_(0.5)
        last.weight.copy_(torch.tensor(out_weight, dtype=torch.float32)[:, None])
        last.bias.copy_(torch.tensor(out_bias, dtype=torch.float32))


def actor_out(x: np.ndarray, out_weight: np.ndarray, out_bias: np.ndarray) -> np.ndarray:
    h = np.maximum(0.05 * x[..., :1] + 0.5, 0.0)
    return h * out_weight + out_bias


def clone(generator: torch.Generator) -> torch.Generator:
    copy = torch.Generator()
    copy.set_state(generator.get_state())
    return copy


def inputs(obs: float) -> np.ndarray:
    """make_episode's network input: observation (obs, obs) and goal (9, 9)."""
    return np.array([obs, obs, 9.0, 9.0])


# --------------------------------------------------------------------------- windows


def stored_targets(kind: str) -> Targets:
    """Targets of every step of a successful episode (rewards -1, -1, 10; obs 0, 1, 2) and of
    one cut by the time limit (rewards -1, -1; obs 20, 21), from the real estimators."""
    storage = EpisodeStorage(50, 2, 2, 2, horizon=10, page=4)
    storage.insert(make_episode([-1, -1, 10], obs_start=0, success=True))
    storage.insert(make_episode([-1, -1], obs_start=20, success=False))
    slots = np.concatenate(
        [
            storage.window(storage.live[:1], np.array([3]))[0][0],
            storage.window(storage.live[3:4], np.array([2]))[0][0],
        ]
    )
    sample = Sample(storage, slots, storage.desired[slots], np.zeros(len(slots), bool))
    ctx = SimpleNamespace(gamma=GAMMA, goal_fns=None, reward_bonus=None)
    if kind == "one-step":
        return OneStepReturns(OneStepConfig(), ctx).targets(sample)
    return LongestNStepReturns(LongestConfig(), ctx).targets(sample)


# (R, discount, bootstrap observation) per step, written out from the episodes by hand.
HAND_WINDOWS = {
    "one-step": [
        (-1.0, 0.9, 1.0),
        (-1.0, 0.9, 2.0),
        (10.0, 0.0, None),  # the step that reaches the goal: no bootstrap
        (-1.0, 0.9, 21.0),
        (-1.0, 0.9, 22.0),  # the last step before the time limit still bootstraps
    ],
    "longest": [
        (-1.0 - 0.9 + 0.81 * 10.0, 0.0, None),  # Monte-Carlo return of the successful episode
        (-1.0 + 0.9 * 10.0, 0.0, None),
        (10.0, 0.0, None),
        (-1.0 - 0.9, 0.81, 22.0),  # both bootstrap from the last next-state, gamma^k
        (-1.0, 0.9, 22.0),
    ],
}


# --------------------------------------------------------------------------- TD3

TD3_OUT_W = np.array([2.0, -1.0])
TD3_OUT_B = np.array([-0.5, 0.3])


def td3_with_probes(ctx, **options) -> TD3:
    algo = TD3(TD3Config(hidden=[1], **options), ctx)
    set_actor_net(algo.actor_target.net, TD3_OUT_W, TD3_OUT_B)
    set_linear_critic(algo.critic_target, 0, W1)
    set_linear_critic(algo.critic_target, 1, W2)
    return algo


def td3_hand_target(ret, discount, boot, xi, sigma, clip):
    """y = R + d * min_i Q'_i(s', clip(mu'(s') + clip(xi sigma h, -c h, c h), box))."""
    mu = np.tanh(actor_out(boot, TD3_OUT_W, TD3_OUT_B)) * SCALE + OFFSET
    noise = np.clip(xi * sigma * SCALE, -clip * SCALE, clip * SCALE)
    action = np.clip(mu + noise, LOW, HIGH)
    q1, q2 = linear_q(W1, boot, action), linear_q(W2, boot, action)
    return ret + discount * np.minimum(q1, q2), noise, q1, q2


@pytest.mark.parametrize("windows", [None, 3])
def test_td3_target_takes_the_min_of_twins_at_a_clipped_smoothed_action(box_ctx, windows):
    algo = td3_with_probes(box_ctx, target_noise=0.6, noise_clip=0.5)
    rng = np.random.default_rng(1)
    shape = (8,) if windows is None else (8, windows)
    ret = rng.normal(size=shape).astype(np.float32)
    discount = rng.choice([0.0, 0.9, 0.81], size=shape).astype(np.float32)
    boot = np.concatenate(
        [rng.uniform(0, 20, (*shape, 2)), np.full((*shape, 2), 9.0)], axis=-1
    ).astype(np.float32)
    targets = Targets(
        np.zeros((8, 4), np.float32), np.zeros((8, 2), np.float32), ret, discount, boot
    )
    xi = torch.randn((ret.size, 2), generator=clone(algo.generator)).double().numpy()
    y, _, q1, q2 = td3_hand_target(
        ret.reshape(-1), discount.reshape(-1), boot.reshape(-1, 4), xi, 0.6, 0.5
    )
    expected = y.reshape(shape) if windows is None else y.reshape(shape).mean(axis=1)
    # The cases the test is about occur: clipped and unclipped noise, either twin the lower.
    clipped = np.abs(xi * 0.6) > 0.5
    assert clipped.any() and (~clipped).any()
    assert (q1 < q2).any() and (q2 < q1).any()
    np.testing.assert_allclose(algo.target_values(targets).numpy(), expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("kind", ["one-step", "longest"])
def test_td3_targets_of_stored_windows_with_success_and_time_limit(box_ctx, kind):
    algo = td3_with_probes(box_ctx)
    targets = stored_targets(kind)
    xi = torch.randn((5, 2), generator=clone(algo.generator)).double().numpy()
    expected = []
    for j, (ret, discount, obs) in enumerate(HAND_WINDOWS[kind]):
        if obs is None:
            expected.append(ret)
            continue
        y, *_ = td3_hand_target(ret, discount, inputs(obs)[None], xi[j : j + 1], 0.2, 0.5)
        expected.append(float(y[0]))
    np.testing.assert_allclose(algo.target_values(targets).numpy(), expected, rtol=1e-5)


def test_td3_actor_steps_every_policy_delay_updates_on_q1_with_soft_targets(box_ctx):
    """Update 1 changes no actor and no target; update 2 takes one Adam step on
    -mean Q_1(s, mu(s)) (gradient by hand) and moves both targets by tau."""
    tau, actor_lr = 0.25, 1e-3
    algo = TD3(
        TD3Config(hidden=[1], policy_delay=2, tau=tau, actor_lr=actor_lr, critic_lr=1e-12),
        box_ctx,
    )
    set_actor_net(algo.actor.net, TD3_OUT_W, TD3_OUT_B)
    for critic in (algo.critic, algo.critic_target):  # Q_2 lies below Q_1: min would be Q_2
        set_linear_critic(critic, 0, W1)
        set_linear_critic(critic, 1, W2, shift=-50.0)
    algo.actor_target.load_state_dict(algo.actor.state_dict())
    with torch.no_grad():
        algo.actor_target.net[2].bias.add_(0.1)  # targets differ from online: lerp is visible
    rng = np.random.default_rng(2)
    x = np.concatenate([rng.uniform(0, 20, (6, 2)), np.full((6, 2), 9.0)], axis=1)
    targets = Targets(
        x.astype(np.float32),
        rng.uniform(LOW, HIGH, (6, 2)).astype(np.float32),
        rng.normal(size=6).astype(np.float32),
        np.full(6, 0.9, np.float32),
        x.astype(np.float32),
    )
    actor_before = [p.detach().clone() for p in algo.actor.parameters()]
    actor_target_before = [p.detach().clone() for p in algo.actor_target.parameters()]
    critic_target_before = [p.detach().clone() for p in algo.critic_target.parameters()]

    algo.update(targets)
    for before, p in zip(actor_before, algo.actor.parameters(), strict=True):
        assert torch.equal(before, p)
    for before, p in zip(actor_target_before, algo.actor_target.parameters(), strict=True):
        assert torch.equal(before, p)

    algo.update(targets)
    # By hand: s = 0.05 x0 + 0.5, h = relu(s), z = W h + b, mu = tanh(z) h_box + o.
    s = 0.05 * x[:, 0] + 0.5
    h = np.maximum(s, 0.0)
    z = h[:, None] * TD3_OUT_W + TD3_OUT_B
    mu = np.tanh(z) * SCALE + OFFSET
    assert np.all(linear_q(W2, x, mu, -50.0) < linear_q(W1, x, mu))  # min(Q) is Q_2 here
    d_z = -(W1[4:] * SCALE * (1 - np.tanh(z) ** 2)) / len(x)  # d(-mean Q_1)/dz
    d_s = (d_z @ TD3_OUT_W) * (s > 0)
    grads = [
        (d_s[:, None] * x).sum(axis=0)[None],  # first layer weight [1, 4]
        np.array([d_s.sum()]),  # first layer bias
        (d_z * h[:, None]).sum(axis=0)[:, None],  # last layer weight [2, 1]
        d_z.sum(axis=0),  # last layer bias
    ]
    for before, grad, p in zip(actor_before, grads, algo.actor.parameters(), strict=True):
        expected = before.double().numpy() - actor_lr * grad / (np.abs(grad) + 1e-8)
        np.testing.assert_allclose(p.detach().numpy(), expected, rtol=1e-6, atol=1e-7)
    for old, online, new in zip(
        actor_target_before, algo.actor.parameters(), algo.actor_target.parameters(), strict=True
    ):
        np.testing.assert_allclose(new, (1 - tau) * old + tau * online.detach(), atol=1e-6)
    for old, online, new in zip(
        critic_target_before,
        algo.critic.parameters(),
        algo.critic_target.parameters(),
        strict=True,
    ):
        np.testing.assert_allclose(new, (1 - tau) * old + tau * online.detach(), atol=1e-5)


def test_td3_critic_updates_every_step_actor_and_targets_every_delay(ctx):
    algo = TD3(TD3Config(hidden=[8], policy_delay=3), ctx)
    targets = random_targets(0)
    changed = []
    for _ in range(6):
        before = [
            [p.detach().clone() for p in net.parameters()]
            for net in (algo.critic, algo.actor, algo.actor_target, algo.critic_target)
        ]
        algo.update(targets)
        changed.append(
            tuple(
                any(not torch.equal(b, p) for b, p in zip(old, net.parameters(), strict=True))
                for old, net in zip(
                    before,
                    (algo.critic, algo.actor, algo.actor_target, algo.critic_target),
                    strict=True,
                )
            )
        )
    # (critic, actor, actor target, critic target) per update: the actor side on 3 and 6.
    quiet, step = (True, False, False, False), (True, True, True, True)
    assert changed == [quiet, quiet, step, quiet, quiet, step]


# --------------------------------------------------------------------------- SAC

SAC_OUT_W = np.array([0.4, -0.3, 0.5, -0.8])  # mean (2), log-std (2)
SAC_OUT_B = np.array([0.1, 0.2, -1.2, -0.6])
LOG_2PI_HALF = 0.5 * math.log(2 * math.pi)


def sac_hand_sample(x: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a = tanh(u) h + o, log pi(a) with the plain (not the stable) squashing correction."""
    out = actor_out(x, SAC_OUT_W, SAC_OUT_B)
    mean, log_std = out[:, :2], np.clip(out[:, 2:], -20.0, 2.0)
    u = mean + np.exp(log_std) * xi
    log_prob = (
        -0.5 * xi**2 - log_std - LOG_2PI_HALF - np.log(1 - np.tanh(u) ** 2) - np.log(SCALE)
    ).sum(axis=1)
    return np.tanh(u) * SCALE + OFFSET, log_prob


def sac_with_probes(ctx, **options) -> SAC:
    algo = SAC(SACConfig(hidden=[1], **options), ctx)
    set_actor_net(algo.actor.net, SAC_OUT_W, SAC_OUT_B)
    for critic in (algo.critic, algo.critic_target):
        set_linear_critic(critic, 0, W1)
        set_linear_critic(critic, 1, W2)
    return algo


def sac_hand_target(ret, discount, boot, xi, alpha):
    action, log_prob = sac_hand_sample(boot, xi)
    q = np.minimum(linear_q(W1, boot, action), linear_q(W2, boot, action))
    return ret + discount * (q - alpha * log_prob)


@pytest.mark.parametrize("kind", ["one-step", "longest"])
def test_sac_target_has_the_entropy_term_at_the_bootstrap_state_only(box_ctx, kind):
    algo = sac_with_probes(box_ctx, init_alpha=0.5)
    targets = stored_targets(kind)
    xi = torch.randn((5, 2), generator=clone(algo.generator)).double().numpy()
    expected = []
    for j, (ret, discount, obs) in enumerate(HAND_WINDOWS[kind]):
        if obs is None:
            expected.append(ret)  # the window reached the goal: no value, no entropy term
            continue
        y = sac_hand_target(ret, discount, inputs(obs)[None], xi[j : j + 1], 0.5)
        expected.append(float(y[0]))
    y = algo.target_values(targets).numpy()
    np.testing.assert_allclose(y, expected, rtol=1e-5)
    success = [obs is None for _, _, obs in HAND_WINDOWS[kind]]
    assert np.array_equal(y[success], np.float32(expected)[success])  # exactly R


@pytest.mark.parametrize("kind", ["one-step", "longest"])
def test_sac_losses_and_temperature_step_by_hand(box_ctx, kind):
    alpha, alpha_lr = 0.5, 0.01
    algo = sac_with_probes(box_ctx, init_alpha=alpha, alpha_lr=alpha_lr, critic_lr=1e-12)
    targets = stored_targets(kind)
    draws = clone(algo.generator)
    xi_boot = torch.randn((5, 2), generator=draws).double().numpy()  # bootstrap states first
    xi_pi = torch.randn((5, 2), generator=draws).double().numpy()  # then the sampled states
    stats = algo.update(targets)

    x = np.stack([inputs(o) for o in (0, 1, 2, 20, 21)])
    stored_action = np.zeros((5, 2))  # make_episode's actions
    y = np.array(
        [
            ret
            if obs is None
            else sac_hand_target(ret, discount, inputs(obs)[None], xi_boot[j : j + 1], alpha)[0]
            for j, (ret, discount, obs) in enumerate(HAND_WINDOWS[kind])
        ]
    )
    critic_loss = np.mean((y - linear_q(W1, x, stored_action)) ** 2) + np.mean(
        (y - linear_q(W2, x, stored_action)) ** 2
    )
    action, log_prob = sac_hand_sample(x, xi_pi)
    min_q = np.minimum(linear_q(W1, x, action), linear_q(W2, x, action))
    actor_loss = np.mean(alpha * log_prob - min_q)
    target_entropy = -2.0 + math.log(2.0) + math.log(0.5)  # -|A| + sum log h, h = (2, 0.5)
    alpha_loss = -np.mean(math.log(alpha) * (log_prob + target_entropy))
    np.testing.assert_allclose(float(stats["critic_loss"]), critic_loss, rtol=1e-5)
    np.testing.assert_allclose(float(stats["actor_loss"]), actor_loss, rtol=1e-5)
    np.testing.assert_allclose(float(stats["alpha_loss"]), alpha_loss, rtol=1e-5)
    np.testing.assert_allclose(float(stats["entropy"]), -np.mean(log_prob), rtol=1e-5)
    # One Adam step on L_alpha: d/d log_alpha = -mean(log pi + H), a step of lr * sign.
    grad = -np.mean(log_prob + target_entropy)
    expected_log_alpha = math.log(alpha) - alpha_lr * np.sign(grad)
    np.testing.assert_allclose(float(algo.log_alpha.detach()), expected_log_alpha, rtol=1e-6)


def test_squashing_and_box_correction_make_a_density_over_the_box():
    """log pi(a) of a = tanh(u) h + o on the box [-1, 3]: it integrates to one over a, matches
    the plain formula, and stays finite where tanh(u) rounds to 1."""
    actor = GaussianActor(1, 1, [1], np.array([-1.0]), np.array([3.0]), (-20.0, 2.0))
    with torch.no_grad():
        actor.net[0].weight.zero_()
        actor.net[0].bias.fill_(1.0)
        actor.net[2].weight.copy_(torch.tensor([[0.0], [0.0]]))
        actor.net[2].bias.copy_(torch.tensor([0.4, -0.3]))  # mean 0.4, log-std -0.3
    xi = np.linspace(-9, 9, 40001)
    x = torch.zeros((len(xi), 1), dtype=torch.float32)
    with torch.no_grad():
        action, log_prob = actor.sample(x, torch.tensor(xi[:, None], dtype=torch.float32))
    a, p = action.double().numpy()[:, 0], np.exp(log_prob.double().numpy())
    assert a.min() > -1.0 and a.max() < 3.0
    assert abs(np.trapezoid(p, a) - 1.0) < 1e-3
    j = 21000  # xi = 0.45
    u = 0.4 + math.exp(-0.3) * xi[j]
    plain = -0.5 * xi[j] ** 2 + 0.3 - LOG_2PI_HALF - math.log(1 - math.tanh(u) ** 2) - math.log(2)
    np.testing.assert_allclose(float(log_prob[j]), plain, rtol=1e-5)
    with torch.no_grad():
        actor.net[2].bias.copy_(torch.tensor([0.0, 2.0]))  # std e^2: u = 29.6 at xi = 4
        _, extreme = actor.sample(torch.zeros((1, 1)), torch.tensor([[4.0]]))
    u = math.exp(2.0) * 4.0
    asymptote = -0.5 * 16 - 2.0 - LOG_2PI_HALF - (2 * math.log(2) - 2 * u) - math.log(2)
    assert math.isfinite(float(extreme)) and abs(float(extreme) - asymptote) < 1e-3


def test_sac_acts_with_the_mean_greedily_and_samples_in_training(box_ctx):
    algo = sac_with_probes(box_ctx)
    obs = {
        "observation": np.array([4.0, 1.0], np.float32),
        "achieved_goal": np.array([4.0, 1.0], np.float32),
        "desired_goal": np.array([9.0, 9.0], np.float32),
    }
    algo.sync_inference()
    x = np.array([[4.0, 1.0, 9.0, 9.0]])
    mean = np.tanh(actor_out(x, SAC_OUT_W, SAC_OUT_B)[0, :2]) * SCALE + OFFSET
    np.testing.assert_allclose(algo.policy()(obs), mean, rtol=1e-5)
    behaviour = algo.behaviour_policy()
    assert behaviour.greedy is algo.policy()
    xi = component_rng(0, "algo.act").standard_normal(2).astype(np.float32)
    sample, _ = sac_hand_sample(x, xi[None].astype(np.float64))
    np.testing.assert_allclose(behaviour(obs), sample[0], rtol=1e-5)
    assert not np.allclose(behaviour(obs), mean)  # a second, different draw


# --------------------------------------------------------------------------- resume


def random_targets(seed: int, batch: int = 16) -> Targets:
    rng = np.random.default_rng(seed)
    return Targets(
        rng.standard_normal((batch, 4)).astype(np.float32),
        rng.uniform(-1, 1, (batch, 2)).astype(np.float32),
        rng.standard_normal((batch, 3)).astype(np.float32),
        rng.choice([0.0, 0.9], (batch, 3)).astype(np.float32),
        rng.standard_normal((batch, 3, 4)).astype(np.float32),
        rng.uniform(0.5, 1.0, batch).astype(np.float32),
    )


ALGORITHMS = {
    "ddpg": (DDPG, DDPGConfig),
    "td3": (TD3, TD3Config),
    "sac": (SAC, SACConfig),
}


def _tensors(algo) -> list[torch.Tensor]:
    nets = [v for v in vars(algo).values() if isinstance(v, torch.nn.Module)]
    out = [t.detach().clone() for net in nets for t in net.state_dict().values()]
    if isinstance(algo, SAC):
        out.append(algo.log_alpha.detach().clone())
    return out


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_state_dict_round_trip_continues_identically(ctx, name):
    cls, config_cls = ALGORITHMS[name]
    config = config_cls(hidden=[16, 16])
    algo = cls(config, ctx)
    for i in range(3):  # an odd count: TD3's next actor step is due on the 4th update
        algo.update(random_targets(i))
    algo.sync_inference()
    saved = io.BytesIO()
    torch.save(algo.state_dict(), saved)
    saved.seek(0)
    other_seed = SimpleNamespace(
        **{
            **vars(ctx),
            "seed_for": lambda key: component_seed(9, key),
            "rng": lambda key: component_rng(9, key),
        }
    )
    fresh = cls(config, other_seed)
    assert not all(torch.equal(a, b) for a, b in zip(_tensors(algo), _tensors(fresh), strict=True))
    fresh.load_state_dict(torch.load(saved, weights_only=False))
    obs = {
        "observation": np.array([0.3, -0.2], np.float32),
        "achieved_goal": np.array([0.3, -0.2], np.float32),
        "desired_goal": np.array([1.0, 2.0], np.float32),
    }
    for i in range(3, 7):
        a, b = algo.update(random_targets(i)), fresh.update(random_targets(i))
        for key in a:
            assert torch.equal(a[key], b[key]), key
    for a, b in zip(_tensors(algo), _tensors(fresh), strict=True):
        assert torch.equal(a, b)
    algo.sync_inference()
    fresh.sync_inference()
    acting = getattr(algo, "behaviour_policy", algo.policy)()
    acting_fresh = getattr(fresh, "behaviour_policy", fresh.policy)()
    assert np.array_equal(acting(obs), acting_fresh(obs))


# --------------------------------------------------------------------------- presets, CLI


def _resolved(**flags):
    return resolve(flag_data={"env": {"name": flags.pop("env", "wallmaze")}, **flags})


def test_sac_preset_carries_table_5_1():
    config = _resolved(preset="sac")
    algo = config.algo
    assert algo["name"] == "sac" and algo["tau"] == 5e-3
    assert algo["actor_lr"] == algo["critic_lr"] == algo["alpha_lr"] == 3e-4
    schedule = config.schedule
    assert (schedule.batch_size, schedule.warmup, schedule.update_every) == (128, 200_000, 12)
    assert config.buffer == {"name": "fifo", "capacity": 1_000_000}
    assert (config.explorer["name"], config.explorer["sigma"]) == ("gaussian", 0.2)
    assert config.gamma == 0.99 and config.returns["name"] == "one-step"


def test_td3_preset_is_table_5_3_with_smoothing_and_delay():
    config = _resolved(preset="td3")
    assert config.algo == {
        "name": "td3",
        "hidden": [128, 128, 128],
        "actor_lr": 1e-4,
        "critic_lr": 1e-3,
        "tau": 0.01,
        "target_noise": 0.2,
        "noise_clip": 0.5,
        "policy_delay": 2,
        "preact_l2": 0.0,  # off: Table 5.3 has no such penalty
    }
    assert config.schedule.updates_per_episode == 20 and config.schedule.update_every is None


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_etgl_presets_put_etgl_components_on_the_base(algo):
    config = _resolved(preset=f"etgl-{algo}")
    assert config.algo["name"] == algo
    assert (config.explorer["name"], config.explorer["model"]) == ("et-greedy", "env")
    assert (config.buffer["name"], config.returns["name"]) == ("gdrb", "longest")
    assert config.schedule.update_every == (12 if algo == "sac" else None)


def test_switching_the_algorithm_takes_its_table_values():
    config = _resolved(preset="etgl-model", algo={"name": "sac"})
    assert config.algo["actor_lr"] == 3e-4 and config.algo["tau"] == 5e-3
    assert config.explorer["name"] == "et-greedy"  # the rest of the preset stays


def test_cli_algo_flag_and_its_mistakes():
    runner = CliRunner()
    ok = runner.invoke(app, ["train", "--algo", "td3", "--print-config"])
    assert ok.exit_code == 0 and 'name = "td3"' in ok.output
    unknown = runner.invoke(app, ["train", "--algo", "nope", "--print-config"])
    assert unknown.exit_code == 2
    assert "Unknown algorithm 'nope'" in unknown.output
    assert "ddpg, sac, td3" in unknown.output
    foreign = runner.invoke(
        app, ["train", "--algo", "sac", "--set", "algo.policy_delay=2", "--print-config"]
    )
    assert foreign.exit_code == 2
    assert "'algo.policy_delay' is an option of td3, not sac" in foreign.output
    assert "Traceback" not in foreign.output


def sac_and_explorer(ctx, explorer: str, options: dict):
    """A probed SAC, the explorer ``explorer`` built beside it, and an observation it began
    an episode with."""
    from etgl_cli import registry

    algo = sac_with_probes(ctx)
    algo.sync_inference()
    entry = registry.get("explorers", explorer)
    sac_ctx = SimpleNamespace(**{**vars(ctx), "algorithm": algo})
    chooser = entry.obj(entry.config_model.model_validate(options), sac_ctx)
    obs = {
        "observation": np.array([4.0, 1.0], np.float32),
        "achieved_goal": np.array([4.0, 1.0], np.float32),
        "desired_goal": np.array([9.0, 9.0], np.float32),
    }
    chooser.begin_episode(obs)
    return algo, chooser, obs


@pytest.mark.parametrize(
    ("explorer", "options"),
    [("ez-greedy", {"epsilon": 0.0, "floor": 0.0}), ("gaussian", {"noise_probability": 0.0})],
)
def test_greedy_explorer_steps_take_sacs_mean_action(box_ctx, explorer, options):
    algo, chooser, obs = sac_and_explorer(box_ctx, explorer, options)
    action = chooser.act(obs, algo.behaviour_policy()).action
    np.testing.assert_allclose(action, algo.policy()(obs), rtol=1e-6)


def test_greedy_action_sample_steps_between_options_with_a_draw_of_sacs_policy(box_ctx):
    from etgl_cli import registry
    from etgl_cli.errors import UserError

    options = {"epsilon": 0.0, "floor": 0.0, "greedy_action": "sample"}
    algo, chooser, obs = sac_and_explorer(box_ctx, "ez-greedy", options)
    stream = algo.act_rng.bit_generator.state
    action = chooser.act(obs, algo.behaviour_policy()).action
    algo.act_rng.bit_generator.state = stream
    np.testing.assert_array_equal(action, algo.behaviour_policy()(obs))  # the draw pi gives
    assert not np.allclose(action, algo.policy()(obs))  # not the mean
    # a deterministic algorithm has nothing to draw: refused, not ignored
    entry = registry.get("explorers", "ez-greedy")
    ddpg_ctx = SimpleNamespace(**{**vars(box_ctx), "algorithm": DDPG(DDPGConfig(), box_ctx)})
    with pytest.raises(UserError, match="acts deterministically"):
        entry.obj(entry.config_model.model_validate(options), ddpg_ctx)


def test_greedy_action_sample_with_ddpg_exits_2_before_a_frame(tmp_path):
    sample = ["--set", "explorer.greedy_action=sample"]
    args = ["train", "--preset", "etgl-model", *sample, "--frames", "1000"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run")])
    assert result.exit_code == 2, result.output
    assert "explorer.greedy_action = 'sample'" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "run").exists()


def test_sacs_default_target_entropy_is_minus_a_on_the_normalised_box(ctx):
    # U-maze's point robot: half-widths (1, 0.25). log pi is in action units, so -|A| on the
    # [-1, 1] box is -2 + log 1 + log 0.25 here; a set target is taken as given.
    low, high = np.array([-1.0, -0.25], np.float32), np.array([1.0, 0.25], np.float32)
    point_robot = SimpleNamespace(**{**vars(ctx), "action_low": low, "action_high": high})
    algo = SAC(SACConfig(), point_robot)
    assert algo.target_entropy == pytest.approx(-2.0 + math.log(0.25), rel=1e-6)
    assert SAC(SACConfig(target_entropy=-1.5), point_robot).target_entropy == -1.5
