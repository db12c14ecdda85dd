"""K DDPG, TD3 or SAC members updated as one: their networks stacked along a leading member
axis (``algorithms/stacked.py``), so one batched forward and backward (``torch.baddbmm`` per
layer) serves K updates.

Each member keeps its own data path: its batch, its targets, its Adam moments and step count,
and its own random stream for TD3's smoothing and SAC's reparameterisation noise. A member that
does not update this round (still in warm-up, or stopped) is masked: its parameters, moments,
step count and target networks do not move. The targets and losses are those of the single
run's update, the same functions of ``algorithms/losses.py`` on [K, B] tensors, so each member
gets its algorithm's ``update`` up to the order of float reductions (batched matmuls).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import torch

from etgl_cli.algorithms.ddpg import DDPG
from etgl_cli.algorithms.losses import (
    Batch,
    actor_objective,
    critic_loss,
    ddpg_target,
    gaussian_head,
    sac_actor_losses,
    sac_target,
    squashed_gaussian,
    td3_target,
    twin_critic_loss,
)
from etgl_cli.algorithms.sac import SAC
from etgl_cli.algorithms.stacked import (
    Device,
    MaskedAdam,
    StackedNet,
    keep_freed_memory,
    soft_update_masked,
)
from etgl_cli.algorithms.td3 import TD3
from etgl_cli.protocols import Targets

Stats = list[dict[str, Any] | None]  # per member; None for a member that did not update


class _StackedActorCritic:
    """What the stacked DDPG, TD3 and SAC share: K members of one config, an actor squashed
    to the action box and a critic (``twin``: two per member), their targets, Adam states."""

    def __init__(self, members: Sequence[Any], twin: bool, device: Device = "cpu") -> None:
        configs = {m.config.model_dump_json() for m in members}
        if len(configs) != 1:
            raise ValueError("a population's members share one algorithm config")
        keep_freed_memory()
        self.device = device = torch.device(device)
        self.members = list(members)
        self.config = members[0].config
        self.actor = StackedNet.of([m.actor.net for m in members], True, device)
        # the Polyak average of the actor (SAC's only serves policy_change)
        self.actor_target = StackedNet.of([m.actor_target.net for m in members], False, device)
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
        """``Actor.with_preactivation`` for every member: [K, B, .] -> actions, z."""
        z = net.forward(x)
        return torch.tanh(z) * self.scale + self.offset, z

    def _twin_q(self, net: StackedNet, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """[K, B, .] inputs -> [K, 2, B]: each member's Q_1 and Q_2."""
        xa = torch.cat([x, a], dim=-1).repeat_interleave(2, dim=0)
        return net.forward(xa).squeeze(-1).view(x.shape[0], 2, x.shape[1])

    def _min_q(self, net: StackedNet, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """``TwinCritic.min_q`` for every member: [K, B]."""
        return self._twin_q(net, x, a).amin(dim=1)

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
        self, batch: Batch, y: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Both critics of every member towards ``y`` [K, B]: each member's summed loss [K] and
        its Q_1 TD errors [K, B]."""
        q = self._twin_q(self.critic, batch.inputs, batch.actions)
        loss, td = twin_critic_loss(y, q[:, 0], q[:, 1], batch.weights)
        self.critic_opt.step(torch.autograd.grad(loss.sum(), self.critic.params()), mask)
        return loss, td

    def update(self, targets: Sequence[Targets | None]) -> Stats:
        """One update of every member with targets (None: the member does not update)."""
        if len(targets) != len(self.members):
            raise ValueError(f"{len(targets)} target batches for {len(self.members)} members")
        mask = torch.tensor([t is not None for t in targets])  # (on the CPU: it steers Python)
        if not bool(mask.any()):
            return [None] * len(targets)
        return self._update(targets, mask, _stack(targets, self.device))

    def _update(self, targets: Sequence[Targets | None], mask: torch.Tensor, batch: Batch) -> Stats:
        """The update of the members in ``mask`` on their stacked ``batch``."""
        raise NotImplementedError

    def _count_updates(self, mask: torch.Tensor) -> None:
        for k in torch.nonzero(mask).flatten().tolist():
            self.members[k].updates += 1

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


def _per_member(targets: Sequence[Targets | None], stats: Callable[[int], dict]) -> Stats:
    """``stats(k)`` for each member k that updated, None for the others."""
    return [None if t is None else stats(k) for k, t in enumerate(targets)]


def _stack(targets: Sequence[Targets | None], device: torch.device) -> Batch:
    """The members' target batches as [K, ...] tensors (a masked member's rows are zeros)."""
    template = next(t for t in targets if t is not None)
    out: dict[str, torch.Tensor | None] = {}
    for name in ("inputs", "actions", "ret", "discount", "bootstrap_input", "weights"):
        first = getattr(template, name, None)
        if first is None:
            out[name] = None
            continue
        rows = [
            torch.from_numpy(getattr(t, name)) if t is not None else torch.zeros(first.shape)
            for t in targets
        ]
        out[name] = torch.stack(rows).to(device, torch.float32)
    return Batch.of_tensors(**out)  # type: ignore[arg-type]


class PopulationDDPG(_StackedActorCritic):
    """K ``DDPG`` members of one config, updated together; ``write_back()`` puts the stacked
    networks back into the members (for acting, checkpoints, or a single run's update)."""

    def __init__(self, members: Sequence[DDPG], device: Device = "cpu") -> None:
        super().__init__(members, twin=False, device=device)

    def _q(self, net: StackedNet, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return net.forward(torch.cat([x, a], dim=-1)).squeeze(-1)

    def _update(self, targets: Sequence[Targets | None], mask: torch.Tensor, batch: Batch) -> Stats:
        actor_first = self.config.update_order == "actor-first"
        if actor_first:
            actor_loss = self._actor_step(batch.inputs, mask)
        with torch.no_grad():
            act_target = partial(self._act, self.actor_target)
            y = ddpg_target(batch, act_target, partial(self._q, self.critic_target))
        q = self._q(self.critic, batch.inputs, batch.actions)
        loss, td = critic_loss(y, q, batch.weights)  # [K]: each member's own loss
        self.critic_opt.step(torch.autograd.grad(loss.sum(), self.critic.params()), mask)
        if not actor_first:
            actor_loss = self._actor_step(batch.inputs, mask)
        self._soft_update(mask)
        self._count_updates(mask)
        return _per_member(
            targets,
            lambda k: {
                "critic_loss": loss[k].detach(),
                "actor_loss": actor_loss[k].detach(),
                "td_error": td[k].detach(),
            },
        )

    def _actor_step(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        q_of = partial(self._q, self.critic)  # the critic is not stepped here
        loss = actor_objective(q_of, partial(self._act, self.actor), x, self.config.preact_l2)
        self.actor_opt.step(torch.autograd.grad(loss.sum(), self.actor.params()), mask)
        return loss


class PopulationTD3(_StackedActorCritic):
    """K ``TD3`` members of one config, updated together: twin critics stacked two rows per
    member, each member's smoothing noise from its own generator, and each member's delayed
    actor step (and target update) when its own update count reaches it."""

    def __init__(self, members: Sequence[TD3], device: Device = "cpu") -> None:
        super().__init__(members, twin=True, device=device)
        self.low, self.high = members[0].low.to(self.device), members[0].high.to(self.device)
        self.act_dim = int(members[0].low.shape[0])

    def _noise(self, targets: Sequence[Targets | None], rows: int) -> torch.Tensor:
        """Each updating member's smoothing noise from its own stream (as its single run)."""
        shape = (rows, self.act_dim)
        return self._draws(targets, lambda m: m.smoothing_noise(shape), shape)

    def _q1(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self._twin_q(self.critic, x, a)[:, 0]

    def _update(self, targets: Sequence[Targets | None], mask: torch.Tensor, batch: Batch) -> Stats:
        with torch.no_grad():
            y = td3_target(
                batch,
                partial(self._act, self.actor_target),
                partial(self._min_q, self.critic_target),
                self._noise(targets, batch.bootstrap.shape[1]),
                (self.low, self.high),
            )
        critic_loss, td = self._twin_critic_step(batch, y, mask)
        self._count_updates(mask)
        delay = self.config.policy_delay
        actor_mask = mask & torch.tensor([m.updates % delay == 0 for m in self.members])
        self._actor_step(batch.inputs, actor_mask)
        self._report_unstepped(batch.inputs, mask)
        return _per_member(
            targets,
            lambda k: {
                "critic_loss": critic_loss[k].detach(),
                "actor_loss": self.members[k]._actor_loss,
                "td_error": td[k].detach(),
            },
        )

    def _actor_step(self, x: torch.Tensor, mask: torch.Tensor) -> None:
        """The delayed actor step and target update of the members in ``mask``."""
        if not bool(mask.any()):
            return
        act = partial(self._act, self.actor)
        loss = actor_objective(self._q1, act, x, self.config.preact_l2)
        self.actor_opt.step(torch.autograd.grad(loss.sum(), self.actor.params()), mask)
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
        objective = actor_objective(self._q1, partial(self._act, self.actor), x, 0.0)
        for k in waiting:
            self.members[k]._actor_loss = objective[k]


class PopulationSAC(_StackedActorCritic):
    """K ``SAC`` members of one config, updated together: twin critics as TD3's, each
    member's reparameterisation noise from its own generator, each member's temperature
    log_alpha one entry of a [K] tensor with its own Adam moments."""

    def __init__(self, members: Sequence[SAC], device: Device = "cpu") -> None:
        super().__init__(members, twin=True, device=device)
        self.act_dim = members[0].actor.act_dim
        self.log_std_range = members[0].actor.log_std_range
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
        mean, log_std = gaussian_head(self.actor.forward(x), self.act_dim, self.log_std_range)
        box = (self.scale, self.offset)
        return squashed_gaussian(mean, log_std, xi, box, self.log_scale_sum)

    def _xi(self, targets: Sequence[Targets | None], rows: int) -> torch.Tensor:
        """Each updating member's standard normals from its own stream (as its single run)."""
        return self._draws(targets, lambda m: m._xi(rows), (rows, self.act_dim))

    def _update(self, targets: Sequence[Targets | None], mask: torch.Tensor, batch: Batch) -> Stats:
        x = batch.inputs
        log_alpha = self.log_alpha.weights[0]
        alpha = log_alpha.detach().exp()[:, None]
        with torch.no_grad():
            xi = self._xi(targets, batch.bootstrap.shape[1])
            min_q_target = partial(self._min_q, self.critic_target)
            y = sac_target(batch, self._sample, min_q_target, alpha, xi)
        critic_loss, td = self._twin_critic_step(batch, y, mask)

        xi = self._xi(targets, x.shape[1])
        min_q = partial(self._min_q, self.critic)
        actor_loss, alpha_loss, log_prob = sac_actor_losses(
            self._sample, min_q, x, xi, alpha, log_alpha[:, None], self.target_entropy
        )
        self._actor_step(actor_loss, alpha_loss, log_alpha, mask)
        self._soft_update(mask)
        self._count_updates(mask)
        return _per_member(
            targets,
            lambda k: {
                "critic_loss": critic_loss[k].detach(),
                "actor_loss": actor_loss[k].detach(),
                "alpha_loss": alpha_loss[k].detach(),
                "alpha": alpha[k, 0],
                "entropy": -log_prob[k].detach().mean(),
                "td_error": td[k].detach(),
            },
        )

    def _actor_step(
        self,
        actor_loss: torch.Tensor,
        alpha_loss: torch.Tensor,
        log_alpha: torch.Tensor,
        mask: torch.Tensor,
    ) -> None:
        """The actor's step, and the temperature's where it is learned (autotune)."""
        if self.alpha_opt is not None:
            *actor_grads, alpha_grad = torch.autograd.grad(
                (actor_loss + alpha_loss).sum(), [*self.actor.params(), log_alpha]
            )
            self.alpha_opt.step([alpha_grad], mask)
        else:
            actor_grads = list(torch.autograd.grad(actor_loss.sum(), self.actor.params()))
        self.actor_opt.step(actor_grads, mask)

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
