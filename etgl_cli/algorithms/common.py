"""Pieces the actor-critic algorithms share (DDPG, TD3, SAC): networks, inference, updates.

Networks are ReLU MLPs whose parameters are views of a ``StackedMLP``'s flat buffer
(``algorithms/stacked.py``): the update runs on the stack (a hand-written forward and backward,
one fused Adam call per optimiser, one foreach lerp for every soft target update), while the
modules keep their parameters' names and shapes (checkpoints) and an autograd forward for
inference and export (``relu_mlp``). Acting uses a numpy copy of the actor (``NumpyMLP`` and
its subclasses) refreshed after each update phase, so a step pays no autograd and no tensor
allocation (design.md section 6).

Random streams: network initialisation draws from torch's global generator inside
``fork_rng`` seeded with ``ctx.seed_for("algo.init")`` (so it never shifts anyone else's draws);
update noise (TD3's smoothing, SAC's reparameterised samples) comes from the algorithm's own
``torch.Generator`` seeded with ``ctx.seed_for("algo")``, and SAC's acting samples from the
numpy generator ``ctx.rng("algo.act")``; both are saved in ``state_dict``.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Iterable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from etgl_cli.algorithms.stacked import (
    ADAM_BETAS,
    ADAM_EPS,
    ActorCriticStacks,
    FlatAdam,
    FlatParameter,
    StackedMLP,
)
from etgl_cli.protocols import Obs

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

ModuleT = TypeVar("ModuleT", bound=nn.Module)


# --------------------------------------------------------------------------- networks


def mlp(sizes: list[int], out_act: nn.Module | None = None) -> nn.Sequential:
    """Linear layers of ``sizes`` with ReLU between them (and ``out_act`` after the last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_act is not None:
        layers.append(out_act)
    net = nn.Sequential(*layers)
    net._etgl_linears = [m for m in layers if isinstance(m, nn.Linear)]  # type: ignore[attr-defined]
    return net


def linear_stack(net: nn.Sequential) -> StackedMLP:
    """The Linear layers of ``net`` (as initialised) moved into a stack of one, whose flat
    buffer its weights and biases then are views of."""
    linears = net._etgl_linears  # type: ignore[attr-defined]
    sizes = [linears[0].in_features, *(m.out_features for m in linears)]
    stack = StackedMLP.zeros(sizes, 1, transposed=True)  # stored [out, in], as nn.Linear
    with torch.no_grad():
        for layer, weight, bias in zip(linears, stack.stored, stack.biases, strict=True):
            weight[0].copy_(layer.weight)
            bias[0, 0].copy_(layer.bias)
            layer.weight = FlatParameter(weight[0])
            layer.bias = FlatParameter(bias[0, 0])
    return stack


def relu_mlp(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """The Linear/ReLU stack of ``net`` without per-module call overhead (~5 us a call,
    ~47 calls an update); the trailing activation, if any, is left to the caller."""
    linears = net._etgl_linears  # type: ignore[attr-defined]
    last = len(linears) - 1
    for i, layer in enumerate(linears):
        x = F.linear(x, layer.weight, layer.bias)
        if i < last:
            x = torch.relu(x)
    return x


class BoxScaled(nn.Module):
    """Holds the affine map from [-1, 1] to the action box: a = tanh(.) * scale + offset."""

    def __init__(self, low: np.ndarray, high: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("scale", torch.as_tensor((high - low) / 2, dtype=torch.float32))
        self.register_buffer("offset", torch.as_tensor((high + low) / 2, dtype=torch.float32))


class Actor(BoxScaled):
    """Deterministic actor mu(s, g) = tanh(MLP(s, g)) scaled to the action box (DDPG, TD3)."""

    def __init__(
        self, in_dim: int, act_dim: int, hidden: list[int], low: np.ndarray, high: np.ndarray
    ) -> None:
        super().__init__(low, high)
        self.net = mlp([in_dim, *hidden, act_dim])  # the tanh is applied in forward
        self.stack = linear_stack(self.net)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(relu_mlp(self.net, x)) * self.scale + self.offset

    def with_preactivation(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The action and the tanh's input z (what ``preact_l2`` penalises)."""
        z = relu_mlp(self.net, x)
        return torch.tanh(z) * self.scale + self.offset, z

    def mean_action(self, x: torch.Tensor) -> torch.Tensor:
        """The greedy action: a deterministic actor's action itself."""
        return self(x)


PREACT_L2_TEXT = (
    "L2 penalty on the actor's tanh input z, preact_l2 * mean(z^2): keeps the actor out of tanh "
    "saturation, where it stops following the critic (0: off, the thesis and the authors' code)."
)


class Critic(nn.Module):
    """Q(s, g, a): an MLP on observation, goal and action side by side."""

    def __init__(self, in_dim: int, act_dim: int, hidden: list[int]) -> None:
        super().__init__()
        self.net = mlp([in_dim + act_dim, *hidden, 1])
        self.stack = linear_stack(self.net)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return relu_mlp(self.net, torch.cat([x, a], dim=-1)).squeeze(-1)


class TwinCritic(nn.Module):
    """Two independent critics Q_1, Q_2 on one input (TD3, SAC: clipped double Q).

    Stored stacked: layer l of both critics is one [2, in, out] weight and one [2, 1, out]
    bias (views of a ``StackedMLP`` of two), so both run in one batched matmul per layer.
    Each critic starts as ``Critic`` would (PyTorch's ``nn.Linear`` initialisation, Q_1 drawn
    first).
    """

    def __init__(self, in_dim: int, act_dim: int, hidden: list[int]) -> None:
        super().__init__()
        sizes = [in_dim + act_dim, *hidden, 1]
        pair = [mlp(sizes)._etgl_linears for _ in range(2)]  # type: ignore[attr-defined]
        self.stack = StackedMLP.zeros(sizes, 2, rows=2)
        with torch.no_grad():
            for weight, bias, *layers in zip(
                self.stack.stored, self.stack.biases, *pair, strict=True
            ):
                for row, layer in enumerate(layers):
                    weight[row].copy_(layer.weight.T)
                    bias[row, 0].copy_(layer.bias)
        self.weights = nn.ParameterList(FlatParameter(w) for w in self.stack.stored)
        self.biases = nn.ParameterList(FlatParameter(b) for b in self.stack.biases)

    def both(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """[Q_1, Q_2] as one [2, B] tensor (inspection and probes; no gradient kept)."""
        xa = torch.cat([x, a], dim=-1)
        return self.stack.forward(xa.expand(2, *xa.shape)).squeeze(-1)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q = self.both(x, a)
        return q[0], q[1]


@contextlib.contextmanager
def seeded_init(ctx: BuildContext) -> Iterator[None]:
    """Build networks from the run's ``algo.init`` seed without touching torch's global RNG."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(ctx.seed_for("algo.init"))
        yield


def target_copy(module: ModuleT) -> ModuleT:
    """A frozen copy of ``module`` for soft target updates (its parameters views of its own
    copy of the stack)."""
    target = copy.deepcopy(module)
    for p in target.parameters():
        p.requires_grad_(False)
    return target


def update_generator(ctx: BuildContext) -> torch.Generator:
    """The algorithm's own torch stream for update noise, seeded from the run seed."""
    generator = torch.Generator()
    generator.manual_seed(ctx.seed_for("algo"))
    return generator


# --------------------------------------------------------------------------- updates


def adam_hyperparameters(lr: float) -> dict[str, Any]:
    """A ``torch.optim.Adam(fused=True)`` parameter group's settings, as its state_dict
    writes them (all but ``params``). Written out, not read off a probe Adam: constructing
    any ``torch.optim`` optimiser imports ``torch._dynamo`` (seconds of start-up);
    tests/test_update_reference.py holds this to torch's own."""
    return {
        "lr": lr,
        "betas": ADAM_BETAS,
        "eps": ADAM_EPS,
        "weight_decay": 0,
        "amsgrad": False,
        "maximize": False,
        "foreach": None,
        "capturable": False,
        "differentiable": False,
        "fused": True,
        "decoupled_weight_decay": False,
    }


def _alias(param: torch.Tensor, flat: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
    """In ``other`` (laid out as ``flat``), the view that ``param`` is of ``flat``."""
    offset = other.storage_offset() + param.storage_offset() - flat.storage_offset()
    return other.as_strided(param.shape, param.stride(), offset)


class Optimizer:
    """An algorithm's optimiser: flat Adams (``FlatAdam``), each over a module's parameters,
    with ``torch.optim.Adam``'s ``state_dict`` (one parameter group per Adam, one state per
    parameter: exp_avg, exp_avg_sq, step), so a checkpoint means what it meant when each
    network had its own ``torch.optim.Adam(fused=True)``: either loads the other's."""

    def __init__(self, groups: Sequence[tuple[FlatAdam, Sequence[nn.Parameter]]]) -> None:
        self.groups = [(adam, list(params)) for adam, params in groups]

    @property
    def adams(self) -> list[FlatAdam]:
        return [adam for adam, _ in self.groups]

    def grads(self) -> list[torch.Tensor]:
        """Each parameter's gradient in the last step, as torch's ``p.grad`` (views)."""
        return [_alias(p, adam.param, adam.grad) for adam, params in self.groups for p in params]

    def state_dict(self) -> dict[str, Any]:
        state: dict[int, dict[str, torch.Tensor]] = {}
        param_groups: list[dict[str, Any]] = []
        index = 0
        for adam, params in self.groups:
            ids = list(range(index, index + len(params)))
            index += len(params)
            param_groups.append({**adam_hyperparameters(adam.lr), "params": ids})
            if float(adam.steps[0]) == 0:
                continue  # torch's Adam keeps no state before its first step
            for i, param in zip(ids, params, strict=True):
                state[i] = {"step": adam.steps[0].clone()}
                for name in ("exp_avg", "exp_avg_sq"):
                    moment = _alias(param, adam.param, getattr(adam, name))
                    state[i][name] = moment.clone(memory_format=torch.contiguous_format)
        return {"state": state, "param_groups": param_groups}

    @torch.no_grad()
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """As ``torch.optim.Adam.load_state_dict``: moments, step counts and learning rates."""
        saved_groups = state["param_groups"]
        if len(saved_groups) != len(self.groups) or any(
            len(g["params"]) != len(params)
            for g, (_, params) in zip(saved_groups, self.groups, strict=True)
        ):
            raise ValueError("the optimiser's saved parameter groups do not fit the networks")
        for saved, (adam, params) in zip(saved_groups, self.groups, strict=True):
            adam.lr = float(saved["lr"])
            adam.exp_avg.zero_()
            adam.exp_avg_sq.zero_()
            adam.steps.zero_()
            for i, param in zip(saved["params"], params, strict=True):
                if i not in state["state"]:
                    continue
                entry = state["state"][i]
                for name in ("exp_avg", "exp_avg_sq"):
                    _alias(param, adam.param, getattr(adam, name)).copy_(entry[name])
                adam.steps.fill_(float(entry["step"]))


def generator_state(generator: torch.Generator) -> torch.Tensor:
    return generator.get_state()


def set_generator_state(generator: torch.Generator, state: torch.Tensor) -> None:
    generator.set_state(state)


# --------------------------------------------------------------------------- inference


def obs_input(obs: Obs) -> np.ndarray:
    """One observation and its goal side by side, as the networks read them."""
    return np.concatenate([obs["observation"], obs["desired_goal"]]).astype(np.float32, copy=False)


class NumpyMLP:
    """The Linear/ReLU stack of a network in numpy, refreshed from its parameters."""

    def __init__(self, net: nn.Sequential) -> None:
        self.refresh_weights(net)

    def refresh_weights(self, net: nn.Sequential) -> None:
        linears = [m for m in net if isinstance(m, nn.Linear)]
        with torch.no_grad():
            self.weights = [m.weight.detach().numpy().T.copy() for m in linears]
            self.biases = [m.bias.detach().numpy().copy() for m in linears]

    def trunk(self, x: np.ndarray) -> np.ndarray:
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if i < last:
                np.maximum(h, 0.0, out=h)
        return h


class NumpyActor(NumpyMLP):
    """The deterministic actor's forward pass in numpy: acting pays no autograd."""

    def __init__(self, actor: Actor) -> None:
        self.refresh(actor)

    def refresh(self, actor: Actor) -> None:
        self.refresh_weights(actor.net)
        self.scale = actor.scale.numpy().copy()
        self.offset = actor.offset.numpy().copy()

    def forward(self, x: np.ndarray) -> np.ndarray:
        return np.tanh(self.trunk(x)) * self.scale + self.offset

    def __call__(self, obs: Obs) -> np.ndarray:
        return self.forward(obs_input(obs))


# --------------------------------------------------------------------------- checkpoints


def module_states(owner: Any, names: Iterable[str]) -> dict[str, Any]:
    """``state_dict()`` of each named attribute (networks, optimisers)."""
    return {name: getattr(owner, name).state_dict() for name in names}


def load_module_states(owner: Any, names: Iterable[str], state: dict[str, Any]) -> None:
    for name in names:
        getattr(owner, name).load_state_dict(state[name])


# --------------------------------------------------------------------------- the algorithms


class ActorCritic:
    """What DDPG, TD3 and SAC build and keep alike: an actor and a critic initialised from the
    run's ``algo.init`` seed (the actor first), a frozen Polyak copy of each (``actor_target``,
    ``critic_target``), Adam on each (``actor_groups``: more parameter groups in the actor's,
    SAC's temperature), their stacks as an update works on them (``stacks``), the update
    count, and the numpy policy ``_inference`` the subclass sets. A checkpoint holds
    ``MODULES`` and the update count."""

    MODULES: tuple[str, ...] = (
        "actor",
        "critic",
        "actor_target",
        "critic_target",
        "actor_opt",
        "critic_opt",
    )
    _inference: Any  # NumpyActor or SAC's numpy actor

    def __init__(
        self,
        config: Any,
        ctx: BuildContext,
        networks: tuple[Any, Any],
        actor_args: tuple[Any, ...] = (),
        actor_groups: tuple[tuple[FlatAdam, list[nn.Parameter]], ...] = (),
    ) -> None:
        """``networks``: the actor's and the critic's classes, called as
        ``(in_dim, act_dim, hidden, low, high, *actor_args)`` and ``(in_dim, act_dim, hidden)``."""
        self.config = config
        actor_cls, critic_cls = networks
        in_dim, act_dim = ctx.obs_dim + ctx.goal_dim, ctx.act_dim
        with seeded_init(ctx):
            self.actor = actor_cls(
                in_dim, act_dim, config.hidden, ctx.action_low, ctx.action_high, *actor_args
            )
            self.critic = critic_cls(in_dim, act_dim, config.hidden)
        self.actor_target = target_copy(self.actor)
        self.critic_target = target_copy(self.critic)
        actor_adam = FlatAdam.of(self.actor.stack, config.actor_lr)
        critic_adam = FlatAdam.of(self.critic.stack, config.critic_lr)
        self.actor_opt = Optimizer([(actor_adam, list(self.actor.parameters())), *actor_groups])
        self.critic_opt = Optimizer([(critic_adam, list(self.critic.parameters()))])
        self.stacks = ActorCriticStacks(
            self.actor.stack,
            self.critic.stack,
            self.actor_target.stack,
            self.critic_target.stack,
            actor_adam,
            critic_adam,
            (self.actor.scale, self.actor.offset),
        )
        self.updates = 0

    def policy(self) -> Any:
        """The greedy policy (evaluation, an explorer's greedy steps), as of the last sync."""
        return self._inference

    def sync_inference(self) -> None:
        self._inference.refresh(self.actor)

    @torch.no_grad()
    def policy_change(self, inputs: np.ndarray) -> float:
        """Mean |greedy action - that of the actor's Polyak average| on ``inputs``: how much
        the policy still changes (RS-DRB)."""
        x = torch.from_numpy(inputs)
        return float((self.actor.mean_action(x) - self.actor_target.mean_action(x)).abs().mean())

    def state_dict(self) -> dict[str, Any]:
        return {**module_states(self, self.MODULES), "updates": self.updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_module_states(self, self.MODULES, state)
        self.updates = int(state["updates"])
        self.sync_inference()


class DeterministicActorCritic(ActorCritic):
    """DDPG's and TD3's frame: the deterministic ``Actor``, acting through its numpy copy, and
    the target actor's policy (``schedule.eval_actor = 'target'``)."""

    actor: Actor
    actor_target: Actor

    def __init__(self, config: Any, ctx: BuildContext, critic_cls: Any) -> None:
        super().__init__(config, ctx, (Actor, critic_cls))
        self._inference = NumpyActor(self.actor)

    def target_policy(self) -> NumpyActor:
        """The target (Polyak-averaged) actor's deterministic policy, as it is now."""
        return NumpyActor(self.actor_target)
