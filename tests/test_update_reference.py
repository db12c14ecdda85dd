"""A single run's DDPG, TD3 and SAC update against a plain autograd transcription of the
formulas in their module docstrings: the same losses, TD errors, parameters and Adam states,
bit for bit, over many updates, with and without PER weights and avg-n windows.

Both sides run on this machine from one start (a deep copy of the algorithm: its networks,
optimisers and random streams), so no float constant is pinned and the test holds on any CPU.
The reference uses the algorithm's own network forwards and torch's fused Adam; what it
checks is the update's arithmetic (targets, losses, their gradients, the step order, soft
updates), the part ``algorithms/losses.py`` writes once for a single run and a population.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest
import torch
from test_population import member_ctx, random_targets
from torch.nn import functional as F

from etgl_cli.algorithms.ddpg import DDPG, DDPGConfig
from etgl_cli.algorithms.sac import SAC, SACConfig
from etgl_cli.algorithms.td3 import TD3, TD3Config
from etgl_cli.protocols import Targets

UPDATES = 30


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread, as a trial runs (``torch_threads``): these tiny matmuls on two
    threads of a busy two-core machine ran many times slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# --------------------------------------------------------------------------- the reference


def tensors(t: Targets) -> tuple[torch.Tensor, ...]:
    boot = torch.from_numpy(t.bootstrap_input)
    return (
        torch.from_numpy(t.inputs),
        torch.from_numpy(t.actions),
        torch.from_numpy(t.ret),
        torch.from_numpy(t.discount),
        boot.reshape(-1, boot.shape[-1]),  # every window's bootstrap input, one batch
    )


def target(ret: torch.Tensor, discount: torch.Tensor, next_value: torch.Tensor) -> torch.Tensor:
    """y = R + discount * V(s_boot); the mean over K windows (avg-n)."""
    y = ret + discount * next_value.reshape(ret.shape)
    return y.mean(dim=1) if y.dim() == 2 else y


def weighted_mse(td: torch.Tensor, weights: np.ndarray | None) -> torch.Tensor:
    """mean_j w_j td_j^2."""
    if weights is None:
        return td.square().mean()
    return (torch.from_numpy(weights) * td.square()).mean()


def step(opt: torch.optim.Optimizer, loss: torch.Tensor, params: list[torch.Tensor]) -> None:
    """One Adam step of ``params`` on the gradient of ``loss`` (no other parameter's)."""
    for p, g in zip(params, torch.autograd.grad(loss, params), strict=True):
        p.grad = g
    opt.step()
    for p in params:
        p.grad = None


@torch.no_grad()
def polyak(target_net: torch.nn.Module, online: torch.nn.Module, tau: float) -> None:
    """theta' <- theta' + tau (theta - theta')."""
    for t, o in zip(target_net.parameters(), online.parameters(), strict=True):
        t.lerp_(o, tau)


def deterministic_objective(q_of: Any, actor: Any, x: torch.Tensor, l2: float) -> torch.Tensor:
    """L_mu = -mean Q(s, mu(s)) (+ l2 * mean z^2, z the tanh's input)."""
    z = actor.net(x)
    objective = -q_of(x, torch.tanh(z) * actor.scale + actor.offset).mean()
    return objective + l2 * z.square().mean() if l2 else objective


def ddpg_reference(algo: DDPG, t: Targets) -> dict[str, torch.Tensor]:
    x, a, ret, discount, boot = tensors(t)
    c = algo.config
    actor_params = list(algo.actor.parameters())

    def actor_step() -> torch.Tensor:
        loss = deterministic_objective(algo.critic, algo.actor, x, c.preact_l2)
        step(algo.actor_opt, loss, actor_params)
        return loss

    if c.update_order == "actor-first":
        actor_loss = actor_step()
    with torch.no_grad():
        y = target(ret, discount, algo.critic_target(boot, algo.actor_target(boot)))
    td = y - algo.critic(x, a)
    critic_loss = weighted_mse(td, t.weights)
    step(algo.critic_opt, critic_loss, list(algo.critic.parameters()))
    if c.update_order == "critic-first":
        actor_loss = actor_step()
    polyak(algo.actor_target, algo.actor, c.tau)
    polyak(algo.critic_target, algo.critic, c.tau)
    return {"critic_loss": critic_loss, "actor_loss": actor_loss, "td_error": td}


def td3_reference(algo: TD3, t: Targets, state: dict[str, Any]) -> dict[str, torch.Tensor]:
    x, a, ret, discount, boot = tensors(t)
    c, h = algo.config, algo.actor.scale
    with torch.no_grad():
        eps = torch.randn((boot.shape[0], 2), generator=algo.generator) * (c.target_noise * h)
        eps = torch.clamp(eps, -c.noise_clip * h, c.noise_clip * h)
        smoothed = torch.clamp(algo.actor_target(boot) + eps, algo.low, algo.high)
        y = target(ret, discount, torch.minimum(*algo.critic_target(boot, smoothed)))
    q1, q2 = algo.critic(x, a)
    td = y - q1
    critic_loss = weighted_mse(td, t.weights) + weighted_mse(y - q2, t.weights)
    step(algo.critic_opt, critic_loss, list(algo.critic.parameters()))
    state["updates"] += 1
    if state["updates"] % c.policy_delay == 0:
        loss = deterministic_objective(algo.critic.q1, algo.actor, x, c.preact_l2)
        step(algo.actor_opt, loss, list(algo.actor.parameters()))
        polyak(algo.actor_target, algo.actor, c.tau)
        polyak(algo.critic_target, algo.critic, c.tau)
        state["actor_loss"] = loss
    elif state["actor_loss"] is None:
        with torch.no_grad():
            state["actor_loss"] = deterministic_objective(algo.critic.q1, algo.actor, x, 0.0)
    return {"critic_loss": critic_loss, "actor_loss": state["actor_loss"], "td_error": td}


def sac_sample(algo: SAC, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """a = tanh(u) * h + o, u = m + exp(l) xi; log pi(a) = log N(u) - log(1 - tanh(u)^2)
    - sum log h, with log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))."""
    actor = algo.actor
    mean, log_std = actor.net(x).split(2, dim=-1)
    log_std = log_std.clamp(algo.config.log_std_min, algo.config.log_std_max)
    xi = torch.randn((x.shape[0], 2), generator=algo.generator)
    u = mean + log_std.exp() * xi
    log_normal = (-0.5 * xi.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    log_prob = log_normal - (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
    return torch.tanh(u) * actor.scale + actor.offset, log_prob - actor.scale.log().sum()


def sac_reference(algo: SAC, t: Targets) -> dict[str, torch.Tensor]:
    x, a, ret, discount, boot = tensors(t)
    c = algo.config
    alpha = algo.log_alpha.detach().exp()
    with torch.no_grad():
        action, log_prob = sac_sample(algo, boot)
        soft = torch.minimum(*algo.critic_target(boot, action)) - alpha * log_prob
        y = target(ret, discount, soft)
    q1, q2 = algo.critic(x, a)
    td = y - q1
    critic_loss = weighted_mse(td, t.weights) + weighted_mse(y - q2, t.weights)
    step(algo.critic_opt, critic_loss, list(algo.critic.parameters()))
    action, log_prob = sac_sample(algo, x)
    actor_loss = (alpha * log_prob - torch.minimum(*algo.critic(x, action))).mean()
    alpha_loss = -(algo.log_alpha * (log_prob.detach() + algo.target_entropy)).mean()
    params = list(algo.actor.parameters()) + ([algo.log_alpha] if c.autotune else [])
    step(algo.actor_opt, actor_loss + alpha_loss if c.autotune else actor_loss, params)
    polyak(algo.critic_target, algo.critic, c.tau)
    polyak(algo.actor_target, algo.actor, c.tau)
    return {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "alpha_loss": alpha_loss,
        "alpha": alpha,
        "entropy": -log_prob.detach().mean(),
        "td_error": td,
    }


# --------------------------------------------------------------------------- the comparison


def everything(algo: Any) -> list[tuple[str, torch.Tensor]]:
    """Every tensor of the algorithm's state: networks, targets, Adam moments, streams."""
    out: list[tuple[str, torch.Tensor]] = []

    def walk(value: Any, name: str) -> None:
        if isinstance(value, torch.Tensor):
            out.append((name, value))
        elif isinstance(value, dict):
            for key, item in value.items():
                walk(item, f"{name}.{key}")
        elif isinstance(value, list | tuple):
            for i, item in enumerate(value):
                walk(item, f"{name}[{i}]")

    walk(algo.state_dict(), "state")
    return out


CASES = [
    (DDPG, DDPGConfig, {}),
    (DDPG, DDPGConfig, {"preact_l2": 1e-2}),
    (DDPG, DDPGConfig, {"update_order": "actor-first"}),
    (DDPG, DDPGConfig, {"update_order": "actor-first", "preact_l2": 1e-2}),
    (TD3, TD3Config, {}),
    (TD3, TD3Config, {"preact_l2": 1e-2, "policy_delay": 3}),
    (SAC, SACConfig, {}),
    (SAC, SACConfig, {"autotune": False, "init_alpha": 0.2}),
]


@pytest.mark.parametrize(("windows", "per"), [(None, False), (None, True), (3, True)])
@pytest.mark.parametrize(("kind", "config_cls", "options"), CASES)
def test_an_update_is_its_docstrings_formulas_bit_for_bit(kind, config_cls, options, windows, per):
    algo = kind(config_cls(hidden=[32, 32], **options), member_ctx(3))
    reference = copy.deepcopy(algo)
    td3_state: dict[str, Any] = {"updates": 0, "actor_loss": None}
    rng = np.random.default_rng(5)
    for i in range(UPDATES):
        t = random_targets(rng, 32, windows, per)
        got = algo.update(t)
        if kind is DDPG:
            expected = ddpg_reference(reference, t)
        elif kind is TD3:
            expected = td3_reference(reference, t, td3_state)
        else:
            expected = sac_reference(reference, t)
        assert set(got) == set(expected)
        for key, value in expected.items():
            assert torch.equal(got[key], value.detach()), (i, key)
    assert algo.updates == UPDATES
    ours, theirs = everything(algo), everything(reference)
    assert [name for name, _ in ours] == [name for name, _ in theirs]
    for (name, a), (_, b) in zip(ours, theirs, strict=True):
        assert torch.equal(a, b), name
