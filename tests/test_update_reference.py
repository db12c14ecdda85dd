"""DDPG, TD3 and SAC updates, a single run's and a population's, against a plain autograd
transcription of the formulas in the algorithms' module docstrings: the same losses, TD errors,
gradients, parameters, target networks and Adam states, to 1e-6, update after update, with and
without PER weights, avg-n windows, the pre-activation penalty, either update order, TD3's delay,
SAC's temperature, and a population's masked members.

The update computes its gradients by hand on flat stacks (``algorithms/stacked.py``); the
reference here is the textbook one: the networks as plain leaf tensors (``F.linear``, ReLU),
``torch.autograd.grad`` of each loss, ``torch.optim.Adam(fused=True)`` loaded from the
algorithm's own optimiser state (so that format is checked on every update too), ``lerp_`` for
the soft updates. Each update starts both from the algorithm's state before it (one start, any
CPU: no float constant is pinned), so a rounding difference never compounds into a different
trajectory and every one of the many updates is held to the tolerance.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
import torch
from test_population import member_ctx, random_targets
from torch.nn import functional as F

from etgl_cli.algorithms.ddpg import DDPG, DDPGConfig
from etgl_cli.algorithms.population import stacked_population
from etgl_cli.algorithms.sac import SAC, SACConfig
from etgl_cli.algorithms.td3 import TD3, TD3Config
from etgl_cli.protocols import Targets

UPDATES = 30
TOLERANCE = 1e-6  # relative, and absolute in units of the compared numbers' scale (below 1: 1)
NETWORKS = ("actor", "critic", "actor_target", "critic_target")


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread, as a trial runs (``torch_threads``)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# --------------------------------------------------------------------------- plain networks


def leaves(module: torch.nn.Module) -> list[torch.Tensor]:
    """The module's parameters as fresh leaf tensors, in its ``parameters()`` order."""
    return [
        p.detach().clone(memory_format=torch.contiguous_format).requires_grad_()
        for p in module.parameters()
    ]


def mlp(params: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """nn.Linear weights and biases in turn (an ``Actor`` or ``Critic``), ReLU between."""
    last = len(params) // 2 - 1
    for i in range(0, len(params), 2):
        x = F.linear(x, params[i], params[i + 1])
        x = torch.relu(x) if i // 2 < last else x
    return x


def twins(params: list[torch.Tensor], x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A ``TwinCritic``'s [2, in, out] weights, then [2, 1, out] biases: Q_1, Q_2."""
    layers = len(params) // 2
    out = []
    for i in range(2):
        h = x
        for layer in range(layers):
            h = h @ params[layer][i] + params[layers + layer][i, 0]
            h = torch.relu(h) if layer < layers - 1 else h
        out.append(h.squeeze(-1))
    return out[0], out[1]


@dataclass
class Reference:
    """One algorithm's state before an update, as plain tensors and torch's own Adam."""

    nets: dict[str, list[torch.Tensor]]
    actor_opt: torch.optim.Adam
    critic_opt: torch.optim.Adam
    log_alpha: torch.Tensor | None
    generator: torch.Generator | None
    updates: int


def reference_of(algo: Any) -> Reference:
    nets = {name: leaves(getattr(algo, name)) for name in NETWORKS}
    log_alpha = None
    groups: list[dict[str, Any]] = [{"params": nets["actor"]}]
    if isinstance(algo, SAC):
        log_alpha = algo.log_alpha.detach().clone().requires_grad_()
        if algo.config.autotune:
            groups.append({"params": [log_alpha], "lr": algo.config.alpha_lr})
    actor_opt = torch.optim.Adam(groups, lr=algo.config.actor_lr, fused=True)
    critic_opt = torch.optim.Adam(nets["critic"], lr=algo.config.critic_lr, fused=True)
    actor_opt.load_state_dict(copy.deepcopy(algo.actor_opt.state_dict()))
    critic_opt.load_state_dict(copy.deepcopy(algo.critic_opt.state_dict()))
    generator = None
    if hasattr(algo, "generator"):
        generator = torch.Generator()
        generator.set_state(algo.generator.get_state())
    return Reference(nets, actor_opt, critic_opt, log_alpha, generator, algo.updates)


def step(opt: torch.optim.Adam, loss: torch.Tensor, params: list[torch.Tensor]) -> list:
    """One Adam step of ``params`` on the gradient of ``loss``; returns the gradient."""
    grads = list(torch.autograd.grad(loss, params))
    for p, g in zip(params, grads, strict=True):
        p.grad = g
    opt.step()
    for p in params:
        p.grad = None
    return grads


@torch.no_grad()
def polyak(ref: Reference, tau: float) -> None:
    """theta' <- theta' + tau (theta - theta'), actor and critic."""
    for target, online in (("actor_target", "actor"), ("critic_target", "critic")):
        for t, o in zip(ref.nets[target], ref.nets[online], strict=True):
            t.lerp_(o, tau)


# --------------------------------------------------------------------------- the formulas


def tensors(t: Targets) -> tuple[torch.Tensor, ...]:
    boot = torch.from_numpy(t.bootstrap_input)
    weights = None if t.weights is None else torch.from_numpy(t.weights)
    return (
        torch.from_numpy(t.inputs),
        torch.from_numpy(t.actions),
        torch.from_numpy(t.ret),
        torch.from_numpy(t.discount),
        boot.reshape(-1, boot.shape[-1]),  # every window's bootstrap input, one batch
        weights,
    )


def target(ret: torch.Tensor, discount: torch.Tensor, next_value: torch.Tensor) -> torch.Tensor:
    """y = R + discount * V(s_boot); the mean over K windows (avg-n)."""
    y = ret + discount * next_value.reshape(ret.shape)
    return y.mean(dim=1) if y.dim() == 2 else y


def weighted_mse(td: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    """mean_j w_j td_j^2."""
    return td.square().mean() if weights is None else (weights * td.square()).mean()


def squash(algo: Any, z: torch.Tensor) -> torch.Tensor:
    return torch.tanh(z) * algo.actor.scale + algo.actor.offset


def critic_q(algo: Any, params: list[torch.Tensor], x: torch.Tensor, a: torch.Tensor) -> Any:
    xa = torch.cat([x, a], dim=-1)
    return mlp(params, xa).squeeze(-1) if isinstance(algo, DDPG) else twins(params, xa)


def deterministic_objective(algo: Any, ref: Reference, x: torch.Tensor, l2: float):
    """L_mu = -mean Q(s, mu(s)) (Q_1 for TD3), + l2 * mean z^2 (z the tanh's input)."""
    z = mlp(ref.nets["actor"], x)
    q = critic_q(algo, ref.nets["critic"], x, squash(algo, z))
    objective = -(q if isinstance(algo, DDPG) else q[0]).mean()
    return objective + l2 * z.square().mean() if l2 else objective


def actor_step(algo: Any, ref: Reference, x: torch.Tensor, out: dict[str, Any]) -> None:
    loss = deterministic_objective(algo, ref, x, algo.config.preact_l2)
    out["actor_grads"] = step(ref.actor_opt, loss, ref.nets["actor"])
    out["actor_loss"] = loss


def critic_step(ref: Reference, y: torch.Tensor, q: Any, weights: Any, out: dict) -> None:
    """L_Q of Q (DDPG) or of both twins (summed); TD errors of Q (Q_1)."""
    qs = [q] if isinstance(q, torch.Tensor) else list(q)
    loss = sum(weighted_mse(y - qi, weights) for qi in qs)
    out["critic_grads"] = step(ref.critic_opt, loss, ref.nets["critic"])
    out["critic_loss"], out["td_error"] = loss, y - qs[0]
    out["td_scale"] = max(float(y.abs().max()), float(qs[0].detach().abs().max()))


def ddpg_reference(algo: DDPG, ref: Reference, t: Targets) -> dict[str, Any]:
    x, a, ret, discount, boot, weights = tensors(t)
    out: dict[str, Any] = {}
    if algo.config.update_order == "actor-first":
        actor_step(algo, ref, x, out)
    with torch.no_grad():
        next_action = squash(algo, mlp(ref.nets["actor_target"], boot))
        y = target(ret, discount, critic_q(algo, ref.nets["critic_target"], boot, next_action))
    critic_step(ref, y, critic_q(algo, ref.nets["critic"], x, a), weights, out)
    if algo.config.update_order == "critic-first":
        actor_step(algo, ref, x, out)
    polyak(ref, algo.config.tau)
    return out


def td3_reference(algo: TD3, ref: Reference, t: Targets) -> dict[str, Any]:
    x, a, ret, discount, boot, weights = tensors(t)
    c, h = algo.config, algo.actor.scale
    out: dict[str, Any] = {}
    with torch.no_grad():
        eps = torch.randn((boot.shape[0], 2), generator=ref.generator) * (c.target_noise * h)
        eps = torch.clamp(eps, -c.noise_clip * h, c.noise_clip * h)
        next_action = squash(algo, mlp(ref.nets["actor_target"], boot))
        smoothed = torch.clamp(next_action + eps, algo.low, algo.high)
        q1, q2 = critic_q(algo, ref.nets["critic_target"], boot, smoothed)
        y = target(ret, discount, torch.minimum(q1, q2))
    critic_step(ref, y, critic_q(algo, ref.nets["critic"], x, a), weights, out)
    if (ref.updates + 1) % c.policy_delay == 0:
        actor_step(algo, ref, x, out)
        polyak(ref, c.tau)
    return out


def sac_sample(algo: SAC, ref: Reference, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """a = tanh(u) * h + o, u = m + exp(l) xi; log pi(a) = log N(u) - log(1 - tanh(u)^2)
    - sum log h, with log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))."""
    mean, log_std = mlp(ref.nets["actor"], x).split(2, dim=-1)
    log_std = log_std.clamp(algo.config.log_std_min, algo.config.log_std_max)
    xi = torch.randn((x.shape[0], 2), generator=ref.generator)
    u = mean + log_std.exp() * xi
    log_normal = (-0.5 * xi.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    log_prob = log_normal - (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
    return squash(algo, u), log_prob - algo.actor.scale.log().sum()


def sac_reference(algo: SAC, ref: Reference, t: Targets) -> dict[str, Any]:
    x, a, ret, discount, boot, weights = tensors(t)
    c, log_alpha = algo.config, ref.log_alpha
    assert log_alpha is not None
    alpha = log_alpha.detach().exp()
    out: dict[str, Any] = {"alpha": alpha}
    with torch.no_grad():
        action, log_prob = sac_sample(algo, ref, boot)
        q = critic_q(algo, ref.nets["critic_target"], boot, action)
        y = target(ret, discount, torch.minimum(*q) - alpha * log_prob)
    critic_step(ref, y, critic_q(algo, ref.nets["critic"], x, a), weights, out)
    action, log_prob = sac_sample(algo, ref, x)
    actor_loss = (
        alpha * log_prob - torch.minimum(*critic_q(algo, ref.nets["critic"], x, action))
    ).mean()
    alpha_loss = -(log_alpha * (log_prob.detach() + algo.target_entropy)).mean()
    params = ref.nets["actor"] + ([log_alpha] if c.autotune else [])
    grads = step(ref.actor_opt, actor_loss + alpha_loss if c.autotune else actor_loss, params)
    out["actor_grads"] = grads[: len(ref.nets["actor"])]
    if c.autotune:
        out["alpha_grad"] = grads[-1]
    out.update(actor_loss=actor_loss, alpha_loss=alpha_loss, entropy=-log_prob.detach().mean())
    polyak(ref, c.tau)
    return out


REFERENCES = {DDPG: ddpg_reference, TD3: td3_reference, SAC: sac_reference}


# --------------------------------------------------------------------------- the comparison


def close(got: torch.Tensor, expected: torch.Tensor, what: str, scale: float | None = None) -> None:
    """Equal to ``TOLERANCE``: relatively, and absolutely in units of ``scale`` (the size of
    the numbers the value is a sum or difference of; by default the largest expected entry),
    so an entry that cancels to near zero is held to its terms' rounding, not to its own."""
    expected = expected.detach()
    scale = float(expected.abs().max()) if scale is None else scale
    atol = TOLERANCE * max(1.0, scale)
    torch.testing.assert_close(
        got, expected, rtol=TOLERANCE, atol=atol, msg=lambda m: f"{what}: {m}"
    )


def check_state(algo: Any, ref: Reference, what: str) -> None:
    """Networks, targets and both Adams' states (through torch's own state_dict)."""
    for name in NETWORKS:
        for i, (p, q) in enumerate(
            zip(getattr(algo, name).parameters(), ref.nets[name], strict=True)
        ):
            close(p.detach(), q, f"{what}: {name}[{i}]")
    for name in ("actor_opt", "critic_opt"):
        ours, theirs = getattr(algo, name).state_dict(), getattr(ref, name).state_dict()
        assert sorted(ours["state"]) == sorted(theirs["state"]), (what, name)
        for i, moments in theirs["state"].items():
            for key, value in moments.items():
                close(ours["state"][i][key], value, f"{what}: {name} {i} {key}")
    if ref.log_alpha is not None:
        close(algo.log_alpha.detach(), ref.log_alpha, f"{what}: log_alpha")


def check_update(algo: Any, ref: Reference, got: dict, expected: dict, grads: dict, what: str):
    """The statistics, the gradients of the update, and the state after it."""
    for key, value in got.items():
        if key == "actor_loss" and "actor_loss" not in expected:
            continue  # TD3 between actor steps: the latest one's, checked when it was made
        # y - Q_1 is held to the size of y and Q_1
        scale = expected["td_scale"] if key == "td_error" else None
        close(value, expected[key], f"{what}: {key}", scale)
    for key in ("critic_grads", "actor_grads"):
        if key in expected:
            for i, (g, e) in enumerate(zip(grads[key], expected[key], strict=True)):
                close(g, e, f"{what}: {key}[{i}]")
    if "alpha_grad" in expected:
        close(grads["alpha_grad"], expected["alpha_grad"], f"{what}: alpha_grad")
    check_state(algo, ref, what)


def single_grads(algo: Any) -> dict[str, Any]:
    grads = algo.actor_opt.grads()
    n = len(list(algo.actor.parameters()))
    alpha_grad = grads[n] if len(grads) > n else None
    return {
        "critic_grads": algo.critic_opt.grads(),
        "actor_grads": grads[:n],
        "alpha_grad": alpha_grad,
    }


CASES = [
    (DDPG, DDPGConfig, {}),
    (DDPG, DDPGConfig, {"preact_l2": 1e-2}),
    (DDPG, DDPGConfig, {"update_order": "actor-first"}),
    (DDPG, DDPGConfig, {"update_order": "actor-first", "preact_l2": 1e-2}),
    (TD3, TD3Config, {}),
    (TD3, TD3Config, {"preact_l2": 1e-2, "policy_delay": 3}),
    (SAC, SACConfig, {}),
    (SAC, SACConfig, {"autotune": False, "init_alpha": 0.2}),
    # a log-std range the actor's outputs leave: the clamp's own gradient (zero outside)
    (SAC, SACConfig, {"log_std_min": -0.03, "log_std_max": 0.03}),
]


@pytest.mark.parametrize(("windows", "per"), [(None, False), (None, True), (3, True)])
@pytest.mark.parametrize(("kind", "config_cls", "options"), CASES)
def test_an_update_is_its_docstrings_formulas(kind, config_cls, options, windows, per):
    algo = kind(config_cls(hidden=[32, 32], **options), member_ctx(3))
    rng = np.random.default_rng(5)
    for i in range(UPDATES):
        t = random_targets(rng, 32, windows, per)
        ref = reference_of(algo)
        expected = REFERENCES[kind](algo, ref, t)
        got = algo.update(t)
        assert set(got) <= set(expected) | {"actor_loss"}
        check_update(algo, ref, got, expected, single_grads(algo), f"update {i}")
        if ref.generator is not None:  # the same draws, in the same order
            assert torch.equal(ref.generator.get_state(), algo.generator.get_state())
    assert algo.updates == UPDATES


def member_grads(population: Any, k: int, member: Any) -> dict[str, Any]:
    """Member k's gradients in the population's stacks, as its own parameters' would be."""
    out: dict[str, Any] = {}
    for name in ("actor", "critic"):
        stacked, own = getattr(population.stacks, name), getattr(member.stacks, name)
        grad = torch.zeros_like(own.flat)
        theirs = stacked.layout.member_blocks(stacked.grad, k)
        for mine, block in zip(own.layout.member_blocks(grad, 0), theirs, strict=True):
            mine.copy_(block)
        out[f"{name}_grads"] = [
            grad[p.storage_offset() - own.flat.storage_offset() :][: p.numel()].view(p.shape)
            for p in getattr(member, name).parameters()
        ]
    if getattr(population, "alpha_adam", None) is not None:
        out["alpha_grad"] = population.alpha_adam.grad[k]
    return out


@pytest.mark.parametrize(("kind", "config_cls", "options"), [*CASES[::2], CASES[5], CASES[7]])
def test_a_population_update_is_each_members_formulas(kind, config_cls, options):
    """K = 3 members stacked, member 1 masked in its first rounds and now and then: each
    updating member's update is its formulas', a masked member's numbers do not move."""
    members = [kind(config_cls(hidden=[32, 32], **options), member_ctx(seed)) for seed in range(3)]
    population = stacked_population(members)
    rng = np.random.default_rng(6)
    for i in range(UPDATES // 2):
        batches = [random_targets(rng, 32, 3 if i % 2 else None, per=True) for _ in members]
        if i < 3 or i % 4 == 0:
            batches[1] = None
        refs = [reference_of(m) for m in members]
        expected = [
            None if b is None else REFERENCES[kind](m, r, b)
            for m, r, b in zip(members, refs, batches, strict=True)
        ]
        got = population.update(batches)
        population.write_back()
        for k, member in enumerate(members):
            what = f"round {i}, member {k}"
            if expected[k] is None:
                assert got[k] is None
                check_state(member, refs[k], what)  # as it was: nothing moved
                continue
            check_update(
                member, refs[k], got[k], expected[k], member_grads(population, k, member), what
            )


def test_the_saved_adam_settings_are_torchs_own() -> None:
    """A checkpoint's optimiser groups read as torch.optim.Adam(fused=True) writes them, so
    either loads the other's (the settings are written out to keep torch._dynamo unimported)."""
    from etgl_cli.algorithms.common import adam_hyperparameters

    probe = torch.optim.Adam([torch.zeros(1, requires_grad=True)], lr=3e-4, fused=True)
    group = dict(probe.state_dict()["param_groups"][0])
    del group["params"]
    assert adam_hyperparameters(3e-4) == group


@pytest.mark.parametrize(
    ("kind", "config_cls"), [(DDPG, DDPGConfig), (TD3, TD3Config), (SAC, SACConfig)]
)
def test_an_update_leaves_numbers_and_networks_that_autograd_can_use(kind, config_cls) -> None:
    """The update runs under torch.inference_mode: what it returns is still numbers the trainer
    adds up and turns into PER priorities, and the networks it moved still differentiate with
    autograd afterwards (the modules' own forward), a single run's and a population's."""
    rng = np.random.default_rng(2)
    algo = kind(config_cls(hidden=[16]), member_ctx(1))
    for _ in range(2):
        stats = algo.update(random_targets(rng, 8, None, per=True))
        total = 0.0 + stats["critic_loss"] + stats["actor_loss"]
        assert math.isfinite(float(total))
        assert np.abs(stats["td_error"].numpy()).shape == (8,)
    population = stacked_population([kind(config_cls(hidden=[16]), member_ctx(s)) for s in (1, 2)])
    population.update([random_targets(rng, 8, None, per=False) for _ in range(2)])
    population.write_back()
    for actor in (algo.actor, population.members[1].actor):
        x = torch.from_numpy(random_targets(rng, 8, None, per=False).inputs)
        grads = torch.autograd.grad(actor.mean_action(x).square().sum(), list(actor.parameters()))
        assert all(torch.isfinite(g).all() for g in grads) and any(g.any() for g in grads)
