"""K DDPG, TD3 or SAC members updated as one: their networks' stacks (``algorithms/stacked.py``)
stacked again along the member axis, so one batched forward and backward (``torch.baddbmm``
per layer) serves K updates.

Each member keeps its own data path: its batch, its targets, its Adam moments and step count,
and its own random stream for TD3's smoothing and SAC's reparameterisation noise. A member that
does not update this round (still in warm-up, or stopped) is masked: its parameters, moments,
step count and target networks do not move. The update is the single run's own
(``ddpg_update``, ``td3_update``, ``sac_update`` on [K, B] tensors), so each member gets its
algorithm's ``update`` up to the order of float reductions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from etgl_cli.algorithms.ddpg import DDPG, ddpg_update
from etgl_cli.algorithms.losses import Batch, GaussianHead, td3_target
from etgl_cli.algorithms.sac import SAC, sac_update
from etgl_cli.algorithms.stacked import (
    ActorCriticStacks,
    Device,
    FlatAdam,
    StackedMLP,
    keep_freed_memory,
)
from etgl_cli.algorithms.td3 import TD3, td3_objective, td3_update
from etgl_cli.protocols import Targets

Stats = list[dict[str, Any] | None]  # per member; None for a member that did not update
NETWORKS = ("actor", "critic", "actor_target", "critic_target")


def _stacked_adam(adam: FlatAdam, adams: Sequence[FlatAdam]) -> FlatAdam:
    """``adam`` (over the stacked parameters), member k starting from ``adams[k]``'s moments
    and step count."""
    for k, member in enumerate(adams):
        adam.load_member(k, member)
    return adam


class _StackedActorCritic:
    """What the stacked DDPG, TD3 and SAC share: K members of one config, their networks
    stacked (``stacks``) with their Adam states, and the write-back into the members."""

    def __init__(self, members: Sequence[Any], device: Device = "cpu") -> None:
        configs = {m.config.model_dump_json() for m in members}
        if len(configs) != 1:
            raise ValueError("a population's members share one algorithm config")
        keep_freed_memory()
        self.device = device = torch.device(device)
        self.members = list(members)
        self.config = members[0].config
        nets = {
            name: StackedMLP.of([getattr(m.stacks, name) for m in members], device)
            for name in NETWORKS
        }
        adams = {
            f"{name}_adam": _stacked_adam(
                FlatAdam.of(nets[name], getattr(members[0].stacks, f"{name}_adam").lr),
                [getattr(m.stacks, f"{name}_adam") for m in members],
            )
            for name in ("actor", "critic")
        }
        box = [torch.stack([m.stacks.box[i] for m in members])[:, None, :] for i in (0, 1)]
        self.stacks = ActorCriticStacks(**nets, **adams, box=(box[0].to(device), box[1].to(device)))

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

    @torch.inference_mode()  # no autograd bookkeeping per call (stacked.py)
    def update(self, targets: Sequence[Targets | None]) -> Stats:
        """One update of every member with targets (None: the member does not update)."""
        if len(targets) != len(self.members):
            raise ValueError(f"{len(targets)} target batches for {len(self.members)} members")
        updating = [k for k, t in enumerate(targets) if t is not None]
        if not updating:
            return [None] * len(targets)
        members = None if len(updating) == len(targets) else updating
        stats = self._update(targets, members, _stack(targets, self.device))
        for k in updating:
            self.members[k].updates += 1
        return [None if t is None else stats(k) for k, t in enumerate(targets)]

    def _update(
        self, targets: Sequence[Targets | None], members: list[int] | None, batch: Batch
    ) -> Callable[[int], dict[str, Any]]:
        """The update of ``members`` (all when None) on their stacked ``batch``; returns
        member k's statistics as ``stats(k)``."""
        raise NotImplementedError

    def write_back(self) -> None:
        """The stacked networks and the Adam states into the members: each member is then the
        single run it stands for (to act, to checkpoint, or to go on updating alone)."""
        for k, member in enumerate(self.members):
            with torch.no_grad():
                for name in NETWORKS:
                    stacked = getattr(self.stacks, name).blocks(k)
                    for own, theirs in zip(
                        getattr(member.stacks, name).blocks(), stacked, strict=True
                    ):
                        own.copy_(theirs)
            for adam in ("actor_adam", "critic_adam"):
                getattr(member.stacks, adam).load_member(0, getattr(self.stacks, adam), k)
            member.sync_inference()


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
        super().__init__(members, device)

    def _update(
        self, targets: Sequence[Targets | None], members: list[int] | None, batch: Batch
    ) -> Callable[[int], dict[str, Any]]:
        loss, actor_loss, td = ddpg_update(self.stacks, self.config, batch, members)
        return lambda k: {"critic_loss": loss[k], "actor_loss": actor_loss[k], "td_error": td[k]}


class PopulationTD3(_StackedActorCritic):
    """K ``TD3`` members of one config, updated together: twin critics stacked two rows per
    member, each member's smoothing noise from its own generator, and each member's delayed
    actor step (and target update) when its own update count reaches it."""

    def __init__(self, members: Sequence[TD3], device: Device = "cpu") -> None:
        super().__init__(members, device)
        self.low, self.high = members[0].low.to(self.device), members[0].high.to(self.device)
        self.act_dim = int(members[0].low.shape[0])

    def _update(
        self, targets: Sequence[Targets | None], members: list[int] | None, batch: Batch
    ) -> Callable[[int], dict[str, Any]]:
        shape = (batch.bootstrap.shape[1], self.act_dim)
        noise = self._draws(targets, lambda m: m.smoothing_noise(shape), shape)
        nets = self.stacks
        y = td3_target(
            batch, nets.actor_target, nets.critic_target, noise, nets.box, (self.low, self.high)
        )
        delay = self.config.policy_delay
        updating = range(len(self.members)) if members is None else members
        stepping = [k for k in updating if (self.members[k].updates + 1) % delay == 0]
        actor_members = None if len(stepping) == len(self.members) else stepping
        loss, actor_loss, td = td3_update(nets, self.config, batch, y, members, actor_members)
        self._report_actor_losses(actor_loss, stepping, updating, batch.inputs)
        return lambda k: {
            "critic_loss": loss[k],
            "actor_loss": self.members[k]._actor_loss,
            "td_error": td[k],
        }

    def _report_actor_losses(
        self,
        actor_loss: torch.Tensor | None,
        stepping: list[int],
        updating: Sequence[int],
        x: torch.Tensor,
    ) -> None:
        """Each stepped member's actor loss; before a member's first actor step, its actor
        objective as it stands (as TD3)."""
        for k in stepping:
            self.members[k]._actor_loss = actor_loss[k]  # type: ignore[index]
        waiting = [k for k in updating if self.members[k]._actor_loss is None]
        if waiting:
            objective = td3_objective(self.stacks, x)
            for k in waiting:
                self.members[k]._actor_loss = objective[k]


class PopulationSAC(_StackedActorCritic):
    """K ``SAC`` members of one config, updated together: twin critics as TD3's, each
    member's reparameterisation noise from its own generator, each member's temperature
    log_alpha one entry of a [K] tensor with its own Adam moments."""

    def __init__(self, members: Sequence[SAC], device: Device = "cpu") -> None:
        super().__init__(members, device)
        self.act_dim = members[0].actor.act_dim
        first = members[0].head
        box = self.stacks.box
        self.head = GaussianHead(
            first.act_dim, first.log_std_range, box, first.log_scale_sum.to(self.device)
        )
        self.target_entropy = members[0].target_entropy
        self.temperature = torch.cat([m.temperature for m in members]).to(self.device)  # [K]
        self.alpha_adam = None
        if self.config.autotune:
            adam = FlatAdam(
                self.temperature,
                torch.zeros_like(self.temperature),
                self.config.alpha_lr,
                len(members),
            )
            self.alpha_adam = _stacked_adam(adam, [m.alpha_adam for m in members])

    def _update(
        self, targets: Sequence[Targets | None], members: list[int] | None, batch: Batch
    ) -> Callable[[int], dict[str, Any]]:
        shape = lambda rows: (rows, self.act_dim)  # noqa: E731
        stats = sac_update(
            self.stacks,
            (self.temperature, self.alpha_adam, self.target_entropy),
            self.head,
            self.config.tau,
            batch,
            lambda rows: self._draws(targets, lambda m: m._xi(rows), shape(rows)),
            members,
        )
        return lambda k: {key: value[k] for key, value in stats.items()}

    def write_back(self) -> None:
        super().write_back()
        for k, member in enumerate(self.members):
            with torch.no_grad():
                member.temperature.copy_(self.temperature[k : k + 1])
            if self.alpha_adam is not None:
                member.alpha_adam.load_member(0, self.alpha_adam, k)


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
