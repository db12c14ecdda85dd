"""Pieces the actor-critic algorithms share (DDPG, TD3, SAC): networks, inference, updates.

Networks are ReLU MLPs whose forward pass skips per-module call overhead (``relu_mlp``);
acting uses a numpy copy of the actor (``NumpyMLP`` and its subclasses) refreshed after each
update phase, so a step pays no autograd and no tensor allocation (design.md section 6).
Updates use fused Adam, one foreach lerp for every soft target update, and no critic
gradients during the actor step.

Random streams: network initialisation draws from torch's global generator inside
``fork_rng`` seeded with ``ctx.seed_for("algo.init")`` (so it never shifts anyone else's draws);
update noise (TD3's smoothing, SAC's reparameterised samples) comes from the algorithm's own
``torch.Generator`` seeded with ``ctx.seed_for("algo")``, and SAC's acting samples from the
numpy generator ``ctx.rng("algo.act")``; both are saved in ``state_dict``.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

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

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return relu_mlp(self.net, torch.cat([x, a], dim=-1)).squeeze(-1)


class TwinCritic(nn.Module):
    """Two independent critics Q_1, Q_2 on one input (TD3, SAC: clipped double Q).

    Stored stacked: layer l of both critics is one [2, in, out] weight and one [2, 1, out]
    bias, so both run in one batched matmul per layer (about 20% less time per critic
    forward and backward than two MLPs: the update is overhead-bound on a CPU). Each critic
    starts as ``Critic`` would (PyTorch's ``nn.Linear`` initialisation, Q_1 drawn first).
    """

    def __init__(self, in_dim: int, act_dim: int, hidden: list[int]) -> None:
        super().__init__()
        sizes = [in_dim + act_dim, *hidden, 1]
        pair = [mlp(sizes)._etgl_linears for _ in range(2)]  # type: ignore[attr-defined]
        self.weights = nn.ParameterList(
            nn.Parameter(torch.stack([q1.weight.detach().T, q2.weight.detach().T]))
            for q1, q2 in zip(*pair, strict=True)
        )
        self.biases = nn.ParameterList(
            nn.Parameter(torch.stack([q1.bias.detach()[None], q2.bias.detach()[None]]))
            for q1, q2 in zip(*pair, strict=True)
        )

    def both(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """[Q_1, Q_2] as one [2, B] tensor."""
        xa = torch.cat([x, a], dim=-1)
        h = xa.expand(2, *xa.shape)
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(bias, h, weight)
            if i < last:
                h = torch.relu(h)
        return h.squeeze(-1)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q = self.both(x, a)
        return q[0], q[1]

    def min_q(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.both(x, a).amin(dim=0)

    def q1(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """Q_1 alone (TD3's actor objective): half the work of ``both``."""
        h = torch.cat([x, a], dim=-1)
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.addmm(bias[0], h, weight[0])
            if i < last:
                h = torch.relu(h)
        return h.squeeze(-1)


@contextlib.contextmanager
def seeded_init(ctx: BuildContext) -> Iterator[None]:
    """Build networks from the run's ``algo.init`` seed without touching torch's global RNG."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(ctx.seed_for("algo.init"))
        yield


def target_copy(module: ModuleT) -> ModuleT:
    """A frozen copy of ``module`` for soft target updates."""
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


def adam(
    params: Iterable[torch.nn.Parameter] | list[dict[str, Any]], lr: float
) -> torch.optim.Adam:
    """Fused Adam (one kernel for all parameters on the CPU)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


@torch.no_grad()
def soft_update(targets: list[torch.Tensor], online: list[torch.Tensor], tau: float) -> None:
    """theta' <- tau * theta + (1 - tau) * theta', for every pair at once."""
    torch._foreach_lerp_(targets, online, tau)


@contextlib.contextmanager
def frozen(params: list[torch.nn.Parameter]) -> Iterator[None]:
    """No gradients for ``params`` inside (the critic during the actor step)."""
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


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
    SAC's temperature), the update count, and the numpy policy ``_inference`` the subclass
    sets. A checkpoint holds ``MODULES`` and the update count."""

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
        actor_groups: tuple[dict[str, Any], ...] = (),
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
        groups = [{"params": list(self.actor.parameters())}, *actor_groups]
        self.actor_opt = adam(groups, config.actor_lr)
        self.critic_opt = adam(self.critic.parameters(), config.critic_lr)
        self._online = [*self.actor.parameters(), *self.critic.parameters()]
        self._target = [*self.actor_target.parameters(), *self.critic_target.parameters()]
        self._critic_params = list(self.critic.parameters())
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
