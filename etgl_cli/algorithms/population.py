"""K DDPG, TD3 or SAC members updated as one: their networks stacked along a leading member
axis, so one batched forward and backward (``torch.baddbmm`` per layer) serves K updates.

Each member keeps its own data path: its batch, its targets, its Adam moments and step count,
and its own random stream for TD3's smoothing and SAC's reparameterisation noise. A member that
does not update this round (still in warm-up, or stopped) is masked: its parameters, moments,
step count and target networks do not move. The update is the one of its algorithm's
``update``, member by member, up to the order of float reductions.
"""

from __future__ import annotations

import ctypes
import platform
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from etgl_cli.algorithms.common import TwinCritic
from etgl_cli.algorithms.ddpg import DDPG
from etgl_cli.algorithms.sac import LOG_2, LOG_SQRT_2PI, SAC
from etgl_cli.algorithms.td3 import TD3
from etgl_cli.protocols import Targets

ADAM_BETAS = (0.9, 0.999)  # torch.optim.Adam's defaults, which DDPG uses
ADAM_EPS = 1e-8
# glibc's mallopt parameters, and what a stacked update sets them to (keep_freed_memory)
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
HELD_MEMORY = {M_MMAP_THRESHOLD: 32 << 20, M_TRIM_THRESHOLD: 256 << 20, M_TOP_PAD: 64 << 20}


def keep_freed_memory() -> bool:
    """Have glibc keep freed blocks for reuse instead of returning them to the system.

    A stacked update's temporaries are K x 128 x 128 floats (640 KiB at K = 10), above glibc's
    mmap and trim thresholds, so each came back as fresh pages that fault on first touch:
    at K = 10 that cost 12-26% of the update (``benchmarks/bench_population_update.py
    --allocator glibc`` beside the default). Process-wide, numbers unchanged; a no-op (False)
    off glibc."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(None)
    return all(libc.mallopt(param, value) == 1 for param, value in HELD_MEMORY.items())


Device = str | torch.device  # where a population's stacked update runs ("cpu", "cuda")

# How a member's parameter maps into its rows of a stacked one: (the member's parameter, its
# value as those rows, and the inverse). A Linear's weight [out, in] is one [in, out] row; a
# twin critic's [2, in, out] weight is two rows as it is.
ParamView = tuple[nn.Parameter, Callable[[torch.Tensor], torch.Tensor], Callable[..., torch.Tensor]]


def _linear_views(net: nn.Sequential) -> list[ParamView]:
    """Weights first, then biases, as ``StackedNet.params()``."""
    linears = net._etgl_linears  # type: ignore[attr-defined]
    weights = [(m.weight, lambda t: t.T[None], lambda t: t[0].T) for m in linears]
    biases = [(m.bias, lambda t: t[None, None], lambda t: t[0, 0]) for m in linears]
    return [*weights, *biases]


def _twin_views(critic: TwinCritic) -> list[ParamView]:
    same = (lambda t: t, lambda t: t)
    return [(w, *same) for w in critic.weights] + [(b, *same) for b in critic.biases]


@dataclass
class StackedNet:
    """The Linear/ReLU stacks of K members of one shape, ``rows`` networks per member (a twin
    critic has two): layer l is a [K * rows, in, out] weight and a [K * rows, 1, out] bias,
    member k's networks in rows k * rows ... (k + 1) * rows - 1."""

    weights: list[torch.Tensor]
    biases: list[torch.Tensor]
    views: list[list[ParamView]]  # per member
    rows: int = 1

    @classmethod
    def of(cls, nets: Sequence[nn.Sequential], trainable: bool, device: Device) -> StackedNet:
        return cls._stacked([_linear_views(n) for n in nets], trainable, 1, device)

    @classmethod
    def of_twins(cls, critics: Sequence[TwinCritic], trainable: bool, device: Device) -> StackedNet:
        return cls._stacked([_twin_views(c) for c in critics], trainable, 2, device)

    @classmethod
    def _stacked(
        cls, views: list[list[ParamView]], trainable: bool, rows: int, device: Device
    ) -> StackedNet:
        stacked = [
            torch.cat([to_rows(param.detach()) for param, to_rows, _ in per_param])
            .to(device)
            .contiguous()
            for per_param in zip(*views, strict=True)
        ]
        for t in stacked:
            t.requires_grad_(trainable)
        layers = len(stacked) // 2
        return cls(stacked[:layers], stacked[layers:], views, rows)

    def params(self) -> list[torch.Tensor]:
        return [*self.weights, *self.biases]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[K * rows, B, in] -> [K * rows, B, out]."""
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(bias, x, weight)
            if i < last:
                x = torch.relu(x)
        return x

    def member_rows(self, k: int) -> slice:
        return slice(k * self.rows, (k + 1) * self.rows)

    @torch.no_grad()
    def write_back(self) -> None:
        """Each member's rows back into its own parameters."""
        for k, per_param in enumerate(self.views):
            for stacked, (param, _, from_rows) in zip(self.params(), per_param, strict=True):
                param.copy_(from_rows(stacked[self.member_rows(k)]))


class MaskedAdam:
    """Adam over stacked parameters with a step count per member: member k's moments and
    parameters move only where ``mask[k]`` (``torch.optim.Adam``'s update, member by member).
    It starts from the members' own Adam states (zeros for a member that never updated)."""

    def __init__(
        self,
        stacked: StackedNet,
        optimizers: Sequence[torch.optim.Optimizer],
        lr: float | None = None,
    ) -> None:
        self.stacked = stacked
        self.params = stacked.params()
        self.lr = float(optimizers[0].param_groups[0]["lr"] if lr is None else lr)
        self.steps = torch.zeros(len(optimizers), dtype=torch.float64)
        self.exp_avg = [torch.zeros_like(p, requires_grad=False) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p, requires_grad=False) for p in self.params]
        # the step's two temporaries per parameter, kept: K x 128 x 128 floats fresh from the
        # allocator on every step cost more than the arithmetic (page faults)
        self._denom = [torch.empty_like(p, requires_grad=False) for p in self.params]
        self._delta = [torch.empty_like(p, requires_grad=False) for p in self.params]
        for k, (per_param, opt) in enumerate(zip(stacked.views, optimizers, strict=True)):
            rows = stacked.member_rows(k)
            for i, (param, to_rows, _) in enumerate(per_param):
                state = opt.state.get(param, {})
                if not state:
                    continue
                self.exp_avg[i][rows] = to_rows(state["exp_avg"])
                self.exp_avg_sq[i][rows] = to_rows(state["exp_avg_sq"])
                self.steps[k] = float(state["step"])

    @torch.no_grad()
    def write_back(self, optimizers: Sequence[torch.optim.Optimizer]) -> None:
        """Each member's moments and step count into its own ``torch.optim.Adam`` (the
        inverse of ``__init__``), so its checkpoint, or a single run's next update, continues
        exactly where the population left it. A member that never updated keeps no state."""
        for k, (per_param, opt) in enumerate(zip(self.stacked.views, optimizers, strict=True)):
            if self.steps[k] == 0:
                continue
            rows = self.stacked.member_rows(k)
            for i, (param, _, from_rows) in enumerate(per_param):
                opt.state[param] = {
                    "step": torch.tensor(float(self.steps[k])),
                    "exp_avg": from_rows(self.exp_avg[i][rows])
                    .to(param.device)
                    .clone(memory_format=torch.contiguous_format),
                    "exp_avg_sq": from_rows(self.exp_avg_sq[i][rows])
                    .to(param.device)
                    .clone(memory_format=torch.contiguous_format),
                }

    @torch.no_grad()
    def step(self, grads: Sequence[torch.Tensor], mask: torch.Tensor) -> None:
        beta1, beta2 = ADAM_BETAS
        self.steps += mask.double()
        rows = self.stacked.rows
        steps = self.steps.clamp(min=1.0).repeat_interleave(rows)
        correction1 = 1 - beta1**steps  # [K * rows], in float64 as torch computes it
        correction2_sqrt = (1 - beta2**steps).sqrt()
        every = bool(mask.all())  # the usual case: no member is masked, no torch.where
        device = self.params[0].device  # the counts stay on the CPU; the factors go there
        step_sizes = (self.lr / correction1).float().to(device)
        correction2_sqrt = correction2_sqrt.float().to(device)
        row_mask = None if every else mask.repeat_interleave(rows).to(device)
        buffers = zip(self._denom, self._delta, strict=True)
        moments = zip(self.params, grads, self.exp_avg, self.exp_avg_sq, buffers, strict=True)
        for p, g, m, v, (denom, delta) in moments:
            shape = (-1,) + (1,) * (p.dim() - 1)
            step_size = step_sizes.view(shape)
            if every:  # (the same operations, in the same order, as below; in place)
                m.lerp_(g, 1 - beta1)
                v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
                torch.sqrt(v, out=denom)
                denom.div_(correction2_sqrt.view(shape)).add_(ADAM_EPS)
                torch.mul(m, step_size, out=delta)
                p.sub_(delta.div_(denom))
                continue
            assert row_mask is not None
            on = row_mask.view(shape)
            m.copy_(torch.where(on, m.lerp(g, 1 - beta1), m))
            v.copy_(torch.where(on, v * beta2 + (1 - beta2) * g * g, v))
            denom = v.sqrt() / correction2_sqrt.view(shape) + ADAM_EPS
            p.sub_(torch.where(on, step_size * m / denom, torch.zeros_like(p)))


@torch.no_grad()
def soft_update_masked(
    pairs: Sequence[tuple[StackedNet, StackedNet]], tau: float, mask: torch.Tensor
) -> None:
    """theta' <- tau * theta + (1 - tau) * theta' for the members in ``mask`` only."""
    for target, online in pairs:
        row_mask = mask.repeat_interleave(target.rows)
        for t, o in zip(target.params(), online.params(), strict=True):
            weight = torch.where(row_mask, tau, 0.0).to(t.device, t.dtype)
            weight = weight.view((-1,) + (1,) * (t.dim() - 1))
            t.lerp_(o.detach(), weight)


class _StackedActorCritic:
    """What a stacked DDPG and TD3 share: K members of one config, a deterministic actor and
    a critic (``twin``: two per member), their targets and Adam states."""

    def __init__(
        self,
        members: Sequence[Any],
        twin: bool,
        target_actor: str = "actor_target",
        device: Device = "cpu",
    ) -> None:
        configs = {m.config.model_dump_json() for m in members}
        if len(configs) != 1:
            raise ValueError("a population's members share one algorithm config")
        keep_freed_memory()
        self.device = device = torch.device(device)
        self.members = list(members)
        self.config = members[0].config
        self.actor = StackedNet.of([m.actor.net for m in members], True, device)
        # the Polyak average of the actor (SAC's only serves policy_change)
        targets = [getattr(m, target_actor).net for m in members]
        self.actor_target = StackedNet.of(targets, False, device)
        for name, trainable in (("critic", True), ("critic_target", False)):
            critics = [getattr(m, name) for m in members]
            stacked = (
                StackedNet.of_twins(critics, trainable, device)
                if twin
                else StackedNet.of([c.net for c in critics], trainable, device)
            )
            setattr(self, name, stacked)
        self.scale = torch.stack([m.actor.scale for m in members])[:, None, :].to(device)
        self.offset = torch.stack([m.actor.offset for m in members])[:, None, :].to(device)
        self.actor_opt = MaskedAdam(self.actor, [m.actor_opt for m in members])
        self.critic_opt = MaskedAdam(self.critic, [m.critic_opt for m in members])

    def _act(self, net: StackedNet, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = net.forward(x)
        return torch.tanh(z) * self.scale + self.offset, z

    def _twin_q(self, net: StackedNet, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """[K, B, .] inputs -> [K, 2, B]: each member's Q_1 and Q_2."""
        xa = torch.cat([x, a], dim=-1).repeat_interleave(2, dim=0)
        return net.forward(xa).squeeze(-1).view(x.shape[0], 2, x.shape[1])

    def _draws(
        self,
        targets: Sequence[Targets | None],
        draw: Callable[[Any], torch.Tensor],
        shape: tuple[int, ...],
    ) -> torch.Tensor:
        """``draw(member)`` for each updating member (its own stream moves only then), zeros
        for the others, stacked."""
        return torch.stack(
            [
                draw(m) if t is not None else torch.zeros(shape)
                for m, t in zip(self.members, targets, strict=True)
            ]
        ).to(self.device)

    def _twin_critic_step(
        self, batch: dict[str, torch.Tensor], y: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Both critics of every member towards ``y`` [K, B]: each member's summed loss [K] and
        its Q_1 TD errors [K, B]."""
        q = self._twin_q(self.critic, batch["inputs"], batch["actions"])
        td = y - q[:, 0]
        weights = batch.get("weights")
        w = torch.ones_like(td) if weights is None else weights
        critic_loss = (w * td.square()).mean(dim=1) + (w * (y - q[:, 1]).square()).mean(dim=1)
        grads = torch.autograd.grad(critic_loss.sum(), self.critic.params())
        self.critic_opt.step(grads, mask)
        return critic_loss, td

    def _begin(self, targets: Sequence[Targets | None]) -> tuple[torch.Tensor, dict] | None:
        """The members' mask and stacked batch; None when no member updates."""
        if len(targets) != len(self.members):
            raise ValueError(f"{len(targets)} target batches for {len(self.members)} members")
        mask = torch.tensor([t is not None for t in targets])  # (on the CPU: it steers Python)
        if not bool(mask.any()):
            return None
        return mask, _stack(targets, self.device)

    def _soft_update(self, mask: torch.Tensor) -> None:
        pairs = ((self.actor_target, self.actor), (self.critic_target, self.critic))
        soft_update_masked(pairs, self.config.tau, mask)

    def write_back(self) -> None:
        """The stacked networks and the Adam states into the members: each member is then the
        single run it stands for (to act, to checkpoint, or to go on updating alone)."""
        for net in ("actor", "critic", "actor_target", "critic_target"):
            getattr(self, net).write_back()
        self.actor_opt.write_back([m.actor_opt for m in self.members])
        self.critic_opt.write_back([m.critic_opt for m in self.members])
        for member in self.members:
            member.sync_inference()


class PopulationDDPG(_StackedActorCritic):
    """K ``DDPG`` members of one config, updated together; ``write_back()`` puts the stacked
    networks back into the members (for acting, checkpoints, or a single run's update)."""

    def __init__(self, members: Sequence[DDPG], device: Device = "cpu") -> None:
        super().__init__(members, twin=False, device=device)

    def _q(self, net: StackedNet, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return net.forward(torch.cat([x, a], dim=-1)).squeeze(-1)

    def update(self, targets: Sequence[Targets | None]) -> list[dict[str, Any] | None]:
        """One update of every member with targets (None: the member does not update)."""
        begun = self._begin(targets)
        if begun is None:
            return [None] * len(targets)
        mask, batch = begun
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


def _stack(targets: Sequence[Targets | None], device: torch.device) -> dict[str, torch.Tensor]:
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
        out[name] = torch.stack(rows).to(device, torch.float32)
    return out


class PopulationTD3(_StackedActorCritic):
    """K ``TD3`` members of one config, updated together: twin critics stacked two rows per
    member, each member's smoothing noise from its own generator, and each member's delayed
    actor step (and target update) when its own update count reaches it."""

    def __init__(self, members: Sequence[TD3], device: Device = "cpu") -> None:
        super().__init__(members, twin=True, device=device)
        self.low, self.high = members[0].low.to(self.device), members[0].high.to(self.device)

    def _noise(self, targets: Sequence[Targets | None], shape: tuple[int, ...]) -> torch.Tensor:
        """Each updating member's smoothing noise from its own stream (as its single run)."""
        return self._draws(targets, lambda m: m.smoothing_noise(shape), shape)

    def update(self, targets: Sequence[Targets | None]) -> list[dict[str, Any] | None]:
        """One update of every member with targets (None: the member does not update)."""
        begun = self._begin(targets)
        if begun is None:
            return [None] * len(targets)
        mask, batch = begun
        x = batch["inputs"]
        with torch.no_grad():
            boot = batch["bootstrap_input"]
            flat = boot.reshape(boot.shape[0], -1, boot.shape[-1])
            action, _ = self._act(self.actor_target, flat)
            action = action + self._noise(targets, tuple(action.shape[1:]))
            action = torch.maximum(torch.minimum(action, self.high), self.low)
            q_next = self._twin_q(self.critic_target, flat, action).amin(dim=1)
            y = batch["ret"] + batch["discount"] * q_next.reshape(batch["ret"].shape)
            if y.dim() == 3:  # K windows per transition (avg-n): their mean
                y = y.mean(dim=2)
        critic_loss, td = self._twin_critic_step(batch, y, mask)
        delay = self.config.policy_delay
        for k in torch.nonzero(mask).flatten().tolist():
            self.members[k].updates += 1
        actor_mask = mask & torch.tensor([m.updates % delay == 0 for m in self.members])
        self._actor_step(x, actor_mask)
        self._report_unstepped(x, mask)
        out: list[dict[str, Any] | None] = []
        for k, t in enumerate(targets):
            out.append(
                None
                if t is None
                else {
                    "critic_loss": critic_loss[k].detach(),
                    "actor_loss": self.members[k]._actor_loss,
                    "td_error": td[k].detach(),
                }
            )
        return out

    def _actor_step(self, x: torch.Tensor, mask: torch.Tensor) -> None:
        """The delayed actor step and target update of the members in ``mask``."""
        if not bool(mask.any()):
            return
        action, z = self._act(self.actor, x)
        loss = -self._twin_q(self.critic, x, action)[:, 0].mean(dim=1)
        if self.config.preact_l2:
            loss = loss + self.config.preact_l2 * z.square().mean(dim=(1, 2))
        grads = torch.autograd.grad(loss.sum(), self.actor.params())
        self.actor_opt.step(grads, mask)
        self._soft_update(mask)
        for k in torch.nonzero(mask).flatten().tolist():
            self.members[k]._actor_loss = loss[k].detach()

    @torch.no_grad()
    def _report_unstepped(self, x: torch.Tensor, mask: torch.Tensor) -> None:
        """Before a member's first actor step: its actor objective as it stands (as TD3)."""
        waiting = [
            k for k in torch.nonzero(mask).flatten().tolist() if self.members[k]._actor_loss is None
        ]
        if not waiting:
            return
        action, _ = self._act(self.actor, x)
        objective = -self._twin_q(self.critic, x, action)[:, 0].mean(dim=1)
        for k in waiting:
            self.members[k]._actor_loss = objective[k]


class PopulationSAC(_StackedActorCritic):
    """K ``SAC`` members of one config, updated together: twin critics as TD3's, each
    member's reparameterisation noise from its own generator, each member's temperature
    log_alpha one entry of a [K] tensor with its own Adam moments."""

    def __init__(self, members: Sequence[SAC], device: Device = "cpu") -> None:
        super().__init__(members, twin=True, target_actor="actor_average", device=device)
        self.act_dim = members[0].actor.act_dim
        self.log_std_range = (self.config.log_std_min, self.config.log_std_max)
        self.log_scale_sum = members[0].actor.log_scale_sum
        self.target_entropy = members[0].target_entropy
        views = [[(m.log_alpha, lambda t: t[None], lambda t: t[0])] for m in members]
        alpha = torch.cat([m.log_alpha.detach()[None] for m in members]).to(self.device)
        self.log_alpha = StackedNet([alpha.requires_grad_(self.config.autotune)], [], views)
        self.alpha_opt = (
            MaskedAdam(self.log_alpha, [m.actor_opt for m in members], lr=self.config.alpha_lr)
            if self.config.autotune
            else None
        )

    def _sample(self, x: torch.Tensor, xi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``GaussianActor.sample`` for every member: [K, B, .] -> actions, log pi [K, B]."""
        mean, log_std = self.actor.forward(x).split(self.act_dim, dim=-1)
        log_std = log_std.clamp(*self.log_std_range)
        u = mean + log_std.exp() * xi
        log_prob = (-0.5 * xi.square() - log_std - LOG_SQRT_2PI).sum(-1)
        log_prob = log_prob - (2.0 * (LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
        return torch.tanh(u) * self.scale + self.offset, log_prob - self.log_scale_sum

    def _xi(self, targets: Sequence[Targets | None], rows: int) -> torch.Tensor:
        """Each updating member's standard normals from its own stream (as its single run)."""
        return self._draws(targets, lambda m: m._xi(rows), (rows, self.act_dim))

    def update(self, targets: Sequence[Targets | None]) -> list[dict[str, Any] | None]:
        """One update of every member with targets (None: the member does not update)."""
        begun = self._begin(targets)
        if begun is None:
            return [None] * len(targets)
        mask, batch = begun
        x = batch["inputs"]
        log_alpha = self.log_alpha.weights[0]
        alpha = log_alpha.detach().exp()[:, None]
        with torch.no_grad():
            boot = batch["bootstrap_input"]
            flat = boot.reshape(boot.shape[0], -1, boot.shape[-1])
            action, log_prob = self._sample(flat, self._xi(targets, flat.shape[1]))
            soft = self._twin_q(self.critic_target, flat, action).amin(dim=1) - alpha * log_prob
            y = batch["ret"] + batch["discount"] * soft.reshape(batch["ret"].shape)
            if y.dim() == 3:  # K windows per transition (avg-n): their mean
                y = y.mean(dim=2)
        critic_loss, td = self._twin_critic_step(batch, y, mask)

        action, log_prob = self._sample(x, self._xi(targets, x.shape[1]))
        actor_loss = (alpha * log_prob - self._twin_q(self.critic, x, action).amin(dim=1)).mean(1)
        alpha_loss = -(log_alpha[:, None] * (log_prob.detach() + self.target_entropy)).mean(1)
        if self.alpha_opt is not None:
            *actor_grads, alpha_grad = torch.autograd.grad(
                (actor_loss + alpha_loss).sum(), [*self.actor.params(), log_alpha]
            )
            self.alpha_opt.step([alpha_grad], mask)
        else:
            actor_grads = list(torch.autograd.grad(actor_loss.sum(), self.actor.params()))
        self.actor_opt.step(actor_grads, mask)
        self._soft_update(mask)
        out: list[dict[str, Any] | None] = []
        for k, t in enumerate(targets):
            if t is None:
                out.append(None)
                continue
            self.members[k].updates += 1
            out.append(
                {
                    "critic_loss": critic_loss[k].detach(),
                    "actor_loss": actor_loss[k].detach(),
                    "alpha_loss": alpha_loss[k].detach(),
                    "alpha": alpha[k, 0],
                    "entropy": -log_prob[k].detach().mean(),
                    "td_error": td[k].detach(),
                }
            )
        return out

    def write_back(self) -> None:
        super().write_back()
        self.log_alpha.write_back()
        if self.alpha_opt is not None:
            self.alpha_opt.write_back([m.actor_opt for m in self.members])


# The algorithms whose update has a stacked form, and that form.
STACKED: dict[type, type] = {DDPG: PopulationDDPG, TD3: PopulationTD3, SAC: PopulationSAC}


def stacked_population(algos: Sequence[Any], device: Device = "cpu") -> _StackedActorCritic:
    """The stacked update of K members of one algorithm, on ``device`` (the members' own
    networks stay on the CPU; ``write_back`` copies the stacked ones into them)."""
    kinds = {type(a) for a in algos}
    if len(kinds) != 1 or next(iter(kinds)) not in STACKED:
        names = ", ".join(sorted(k.__name__ for k in kinds))
        raise ValueError(f"no stacked update for {names}")
    return STACKED[next(iter(kinds))](algos, device)
