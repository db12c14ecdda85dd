"""K DDPG members updated as one: their networks stacked along a leading member axis, so one
batched forward and backward (``torch.baddbmm`` per layer) serves K updates (the first step of
populations, issue 17).

Each member keeps its own data path: its batch, its targets, its Adam moments and step count.
A member that does not update this round (still in warm-up, or stopped) is masked: its
parameters, moments, step count and target networks do not move. The update is the one of
``ddpg.DDPG.update``, member by member, up to the order of float reductions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from etgl_cli.algorithms.ddpg import DDPG
from etgl_cli.protocols import Targets

ADAM_BETAS = (0.9, 0.999)  # torch.optim.Adam's defaults, which DDPG uses
ADAM_EPS = 1e-8


@dataclass
class StackedNet:
    """The Linear/ReLU stack of K networks of one shape: layer l is a [K, in, out] weight and a
    [K, 1, out] bias."""

    weights: list[torch.Tensor]
    biases: list[torch.Tensor]

    @classmethod
    def of(cls, nets: Sequence[nn.Sequential], trainable: bool) -> StackedNet:
        layers = [net._etgl_linears for net in nets]  # type: ignore[attr-defined]
        weights, biases = [], []
        for per_member in zip(*layers, strict=True):
            weight = torch.stack([m.weight.detach().T for m in per_member]).contiguous()
            bias = torch.stack([m.bias.detach()[None] for m in per_member]).contiguous()
            weights.append(weight.requires_grad_(trainable))
            biases.append(bias.requires_grad_(trainable))
        return cls(weights, biases)

    def params(self) -> list[torch.Tensor]:
        return [*self.weights, *self.biases]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[K, B, in] -> [K, B, out]."""
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(bias, x, weight)
            if i < last:
                x = torch.relu(x)
        return x

    @torch.no_grad()
    def write_back(self, nets: Sequence[nn.Sequential]) -> None:
        for k, net in enumerate(nets):
            for layer, weight, bias in zip(
                net._etgl_linears,  # type: ignore[attr-defined]
                self.weights,
                self.biases,
                strict=True,
            ):
                layer.weight.copy_(weight[k].T)
                layer.bias.copy_(bias[k, 0])


class MaskedAdam:
    """Adam over stacked parameters with a step count per member: member k's moments and
    parameters move only where ``mask[k]`` (``torch.optim.Adam``'s update, member by member).
    It starts from the members' own Adam states (zeros for a member that never updated)."""

    def __init__(
        self,
        stacked: StackedNet,
        nets: Sequence[nn.Sequential],
        optimizers: Sequence[torch.optim.Optimizer],
    ) -> None:
        self.params = stacked.params()
        self.lr = float(optimizers[0].param_groups[0]["lr"])
        self.steps = torch.zeros(len(nets), dtype=torch.float64)
        self.exp_avg = [torch.zeros_like(p, requires_grad=False) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p, requires_grad=False) for p in self.params]
        layers = len(stacked.weights)
        for k, (net, opt) in enumerate(zip(nets, optimizers, strict=True)):
            linears = net._etgl_linears  # type: ignore[attr-defined]
            for i in range(2 * layers):  # weights first, then biases, as ``params()``
                layer = linears[i % layers]
                member = layer.weight if i < layers else layer.bias
                state = opt.state.get(member, {})
                if not state:
                    continue
                as_stacked = (lambda t: t.T) if i < layers else (lambda t: t[None])
                self.exp_avg[i][k] = as_stacked(state["exp_avg"])
                self.exp_avg_sq[i][k] = as_stacked(state["exp_avg_sq"])
                self.steps[k] = float(state["step"])

    @torch.no_grad()
    def write_back(
        self,
        nets: Sequence[nn.Sequential],
        optimizers: Sequence[torch.optim.Optimizer],
    ) -> None:
        """Each member's moments and step count into its own ``torch.optim.Adam`` (the
        inverse of ``__init__``), so its checkpoint, or a single run's next update, continues
        exactly where the population left it. A member that never updated keeps no state."""
        layers = len(self.params) // 2
        for k, (net, opt) in enumerate(zip(nets, optimizers, strict=True)):
            if self.steps[k] == 0:
                continue
            linears = net._etgl_linears  # type: ignore[attr-defined]
            for i in range(2 * layers):
                layer = linears[i % layers]
                member = layer.weight if i < layers else layer.bias
                as_member = (lambda t: t.T) if i < layers else (lambda t: t[0])
                opt.state[member] = {
                    "step": torch.tensor(float(self.steps[k])),
                    "exp_avg": as_member(self.exp_avg[i][k]).clone(
                        memory_format=torch.contiguous_format
                    ),
                    "exp_avg_sq": as_member(self.exp_avg_sq[i][k]).clone(
                        memory_format=torch.contiguous_format
                    ),
                }

    @torch.no_grad()
    def step(self, grads: Sequence[torch.Tensor], mask: torch.Tensor) -> None:
        beta1, beta2 = ADAM_BETAS
        self.steps += mask.double()
        steps = self.steps.clamp(min=1.0)
        correction1 = 1 - beta1**steps  # [K], in float64 as torch computes it
        correction2_sqrt = (1 - beta2**steps).sqrt()
        every = bool(mask.all())  # the usual case: no member is masked, no torch.where
        for p, g, m, v in zip(self.params, grads, self.exp_avg, self.exp_avg_sq, strict=True):
            shape = (-1,) + (1,) * (p.dim() - 1)
            step_size = (self.lr / correction1).float().view(shape)
            if every:
                m.lerp_(g, 1 - beta1)
                v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
                denom = (v.sqrt() / correction2_sqrt.float().view(shape)).add_(ADAM_EPS)
                p.sub_(step_size * m / denom)
                continue
            on = mask.view(shape)
            m.copy_(torch.where(on, m.lerp(g, 1 - beta1), m))
            v.copy_(torch.where(on, v * beta2 + (1 - beta2) * g * g, v))
            denom = v.sqrt() / correction2_sqrt.float().view(shape) + ADAM_EPS
            p.sub_(torch.where(on, step_size * m / denom, torch.zeros_like(p)))


class PopulationDDPG:
    """K ``DDPG`` members of one config, updated together; ``write_back()`` puts the stacked
    networks back into the members (for acting, checkpoints, or a single run's update)."""

    def __init__(self, members: Sequence[DDPG]) -> None:
        configs = {m.config.model_dump_json() for m in members}
        if len(configs) != 1:
            raise ValueError("a population's members share one algorithm config")
        self.members = list(members)
        self.config = members[0].config
        self.actor = StackedNet.of([m.actor.net for m in members], trainable=True)
        self.critic = StackedNet.of([m.critic.net for m in members], trainable=True)
        self.actor_target = StackedNet.of([m.actor_target.net for m in members], trainable=False)
        self.critic_target = StackedNet.of([m.critic_target.net for m in members], False)
        self.scale = torch.stack([m.actor.scale for m in members])[:, None, :]
        self.offset = torch.stack([m.actor.offset for m in members])[:, None, :]
        self.actor_opt = MaskedAdam(
            self.actor, [m.actor.net for m in members], [m.actor_opt for m in members]
        )
        self.critic_opt = MaskedAdam(
            self.critic, [m.critic.net for m in members], [m.critic_opt for m in members]
        )

    def _act(self, net: StackedNet, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = net.forward(x)
        return torch.tanh(z) * self.scale + self.offset, z

    def _q(self, net: StackedNet, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return net.forward(torch.cat([x, a], dim=-1)).squeeze(-1)

    def update(self, targets: Sequence[Targets | None]) -> list[dict[str, Any] | None]:
        """One update of every member with targets (None: the member does not update)."""
        if len(targets) != len(self.members):
            raise ValueError(f"{len(targets)} target batches for {len(self.members)} members")
        mask = torch.tensor([t is not None for t in targets])
        if not bool(mask.any()):
            return [None] * len(targets)
        batch = _stack([t for t in targets])
        actor_first = self.config.update_order == "actor-first"
        if actor_first:
            actor_loss = self._actor_step(batch["inputs"], mask)
        with torch.no_grad():
            boot = batch["bootstrap_input"]
            flat = boot.reshape(boot.shape[0], -1, boot.shape[-1])
            action, _ = self._act(self.actor_target, flat)
            q_next = self._q(self.critic_target, flat, action).reshape(batch["ret"].shape)
            y = batch["ret"] + batch["discount"] * q_next
            if y.dim() == 3:  # K windows per transition (avg-n): their mean
                y = y.mean(dim=2)
        td = y - self._q(self.critic, batch["inputs"], batch["actions"])
        weights = batch.get("weights")
        squared = td.square() if weights is None else weights * td.square()
        critic_loss = squared.mean(dim=1)  # [K]: each member's own loss
        grads = torch.autograd.grad(critic_loss.sum(), self.critic.params())
        self.critic_opt.step(grads, mask)
        if not actor_first:
            actor_loss = self._actor_step(batch["inputs"], mask)
        self._soft_update(mask)
        out: list[dict[str, Any] | None] = []
        for k, t in enumerate(targets):
            if t is None:
                out.append(None)
                continue
            out.append(
                {
                    "critic_loss": critic_loss[k].detach(),
                    "actor_loss": actor_loss[k].detach(),
                    "td_error": td[k].detach(),
                }
            )
            self.members[k].updates += 1
        return out

    def _actor_step(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        action, z = self._act(self.actor, x)
        loss = -self._q(self.critic, x, action).mean(dim=1)  # the critic is not stepped here
        if self.config.preact_l2:
            loss = loss + self.config.preact_l2 * z.square().mean(dim=(1, 2))
        grads = torch.autograd.grad(loss.sum(), self.actor.params())
        self.actor_opt.step(grads, mask)
        return loss

    @torch.no_grad()
    def _soft_update(self, mask: torch.Tensor) -> None:
        tau = self.config.tau
        for target, online in (
            (self.actor_target, self.actor),
            (self.critic_target, self.critic),
        ):
            for t, o in zip(target.params(), online.params(), strict=True):
                weight = torch.where(mask, tau, 0.0).to(t.dtype).view((-1,) + (1,) * (t.dim() - 1))
                t.lerp_(o.detach(), weight)

    def write_back(self) -> None:
        """The stacked networks and the Adam states into the members: each member is then the
        single run it stands for (to act, to checkpoint, or to go on updating alone)."""
        for stacked, name in (
            (self.actor, "actor"),
            (self.critic, "critic"),
            (self.actor_target, "actor_target"),
            (self.critic_target, "critic_target"),
        ):
            stacked.write_back([getattr(m, name).net for m in self.members])
        for adam, name in ((self.actor_opt, "actor"), (self.critic_opt, "critic")):
            nets = [getattr(m, name).net for m in self.members]
            adam.write_back(nets, [getattr(m, f"{name}_opt") for m in self.members])
        for member in self.members:
            member.sync_inference()


def _stack(targets: Sequence[Targets | None]) -> dict[str, torch.Tensor]:
    """The members' target batches as [K, ...] tensors (a masked member's rows are zeros)."""
    template = next(t for t in targets if t is not None)
    out: dict[str, torch.Tensor] = {}
    for name in ("inputs", "actions", "ret", "discount", "bootstrap_input", "weights"):
        first = getattr(template, name, None)
        if first is None:
            continue
        rows = [
            torch.from_numpy(getattr(t, name)) if t is not None else torch.zeros(first.shape)
            for t in targets
        ]
        out[name] = torch.stack(rows).to(torch.float32)
    return out
