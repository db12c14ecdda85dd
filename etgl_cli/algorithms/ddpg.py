"""Goal-conditioned DDPG (Lillicrap et al. 2016; thesis 2.5 and Algorithm 3).

Actor mu(s, g) with a tanh output scaled to the action box; critic Q(s, a, g); target copies
updated softly, theta' <- tau * theta + (1 - tau) * theta'. One update on a mini-batch of
target specs (``etgl_cli.returns``)::

    y      = R + discount * Q'(s_boot, g, mu'(s_boot, g))      (mean over K windows: avg-n)
    L_Q    = mean_j w_j (y_j - Q(s_j, g_j, a_j))^2
    L_mu   = -mean_j Q(s_j, g_j, mu(s_j, g_j))

``discount`` already holds gamma^k, or 0 where the window reached the goal, so the loss never
special-cases n, "longest", success or truncation.

Speed (design.md section 6): acting uses a numpy copy of the actor refreshed after each update
phase (a per-step torch forward costs ~5x more); the update uses fused Adam, foreach target
updates, no critic gradients during the actor step, and no ``.item()`` syncs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import nn
from torch.nn import functional as F

from etgl_cli.protocols import Obs, Targets


class DDPGConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    hidden: list[int] = Field([128, 128, 128], min_length=1, description="Hidden layer sizes.")
    actor_lr: float = Field(1e-4, gt=0, description="Actor Adam learning rate.")
    critic_lr: float = Field(1e-3, gt=0, description="Critic Adam learning rate.")
    tau: float = Field(0.01, gt=0, le=1, description="Soft target update rate.")


def mlp(sizes: list[int], out_act: nn.Module | None = None) -> nn.Sequential:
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


class Actor(nn.Module):
    def __init__(
        self, in_dim: int, act_dim: int, hidden: list[int], low: np.ndarray, high: np.ndarray
    ) -> None:
        super().__init__()
        self.net = mlp([in_dim, *hidden, act_dim], nn.Tanh())
        self.register_buffer("scale", torch.as_tensor((high - low) / 2, dtype=torch.float32))
        self.register_buffer("offset", torch.as_tensor((high + low) / 2, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(_relu_mlp(self.net, x)) * self.scale + self.offset


class Critic(nn.Module):
    def __init__(self, in_dim: int, act_dim: int, hidden: list[int]) -> None:
        super().__init__()
        self.net = mlp([in_dim + act_dim, *hidden, 1])

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return _relu_mlp(self.net, torch.cat([x, a], dim=-1)).squeeze(-1)


def _relu_mlp(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """The Linear/ReLU stack of ``net`` without per-module call overhead (~5 us a call,
    ~47 calls an update); the trailing activation, if any, is left to the caller."""
    linears = net._etgl_linears  # type: ignore[attr-defined]
    last = len(linears) - 1
    for i, layer in enumerate(linears):
        x = F.linear(x, layer.weight, layer.bias)
        if i < last:
            x = torch.relu(x)
    return x


class NumpyActor:
    """The actor's forward pass in numpy: acting pays no autograd and no tensor allocation."""

    def __init__(self, actor: Actor) -> None:
        self.refresh(actor)

    def refresh(self, actor: Actor) -> None:
        linears = [m for m in actor.net if isinstance(m, nn.Linear)]
        with torch.no_grad():
            self.weights = [m.weight.detach().numpy().T.copy() for m in linears]
            self.biases = [m.bias.detach().numpy().copy() for m in linears]
            self.scale = actor.scale.numpy().copy()
            self.offset = actor.offset.numpy().copy()

    def forward(self, x: np.ndarray) -> np.ndarray:
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if i < last:
                np.maximum(h, 0.0, out=h)
        return np.tanh(h) * self.scale + self.offset

    def __call__(self, obs: Obs) -> np.ndarray:
        x = np.concatenate([obs["observation"], obs["desired_goal"]]).astype(np.float32, copy=False)
        return self.forward(x)


class DDPG:
    """Goal-conditioned DDPG: deterministic actor, Q critic, soft target networks."""

    Config = DDPGConfig

    def __init__(self, config: DDPGConfig, ctx: Any) -> None:
        self.config = config
        self.gamma = ctx.gamma
        in_dim = ctx.obs_dim + ctx.goal_dim
        act_dim = ctx.act_dim
        low, high = ctx.action_low, ctx.action_high
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(ctx.seed_for("algo.init"))
            self.actor = Actor(in_dim, act_dim, config.hidden, low, high)
            self.critic = Critic(in_dim, act_dim, config.hidden)
        self.actor_target = Actor(in_dim, act_dim, config.hidden, low, high)
        self.critic_target = Critic(in_dim, act_dim, config.hidden)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(
            self.critic.parameters(), lr=config.critic_lr, fused=True
        )
        self._online = [*self.actor.parameters(), *self.critic.parameters()]
        self._target = [*self.actor_target.parameters(), *self.critic_target.parameters()]
        self._critic_params = list(self.critic.parameters())
        self._inference = NumpyActor(self.actor)
        self.updates = 0

    def policy(self) -> NumpyActor:
        return self._inference

    def sync_inference(self) -> None:
        self._inference.refresh(self.actor)

    @torch.no_grad()
    def target_values(self, targets: Targets) -> torch.Tensor:
        """y = R + discount * Q'(s_boot, g, mu'(s_boot, g)), averaged over K windows."""
        ret = torch.from_numpy(targets.ret)
        discount = torch.from_numpy(targets.discount)
        boot = torch.from_numpy(targets.bootstrap_input)
        flat = boot.reshape(-1, boot.shape[-1])
        q_next = self.critic_target(flat, self.actor_target(flat)).reshape(ret.shape)
        y = ret + discount * q_next
        return y.mean(dim=1) if y.dim() == 2 else y

    def update(self, targets: Targets) -> dict[str, Any]:
        x = torch.from_numpy(targets.inputs)
        a = torch.from_numpy(targets.actions)
        y = self.target_values(targets)
        q = self.critic(x, a)
        td = y - q
        if targets.weights is None:
            critic_loss = td.square().mean()
        else:
            critic_loss = (torch.from_numpy(targets.weights) * td.square()).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        for p in self._critic_params:
            p.requires_grad_(False)
        actor_loss = -self.critic(x, self.actor(x)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        for p in self._critic_params:
            p.requires_grad_(True)

        with torch.no_grad():
            torch._foreach_lerp_(self._target, self._online, self.config.tau)
        self.updates += 1
        return {
            "critic_loss": critic_loss.detach(),
            "actor_loss": actor_loss.detach(),
            "td_error": td.detach(),
        }

    @torch.no_grad()
    def policy_change(self, inputs: np.ndarray) -> float:
        """Mean |mu(s, g) - mu'(s, g)| on ``inputs``: how much the policy still changes."""
        x = torch.from_numpy(inputs)
        return float((self.actor(x) - self.actor_target(x)).abs().mean())

    def state_dict(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.updates = int(state["updates"])
        self.sync_inference()
