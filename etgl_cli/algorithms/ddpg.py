"""Goal-conditioned DDPG (Lillicrap et al. 2016; thesis 2.5 and Algorithm 3).

Actor mu(s, g) with a tanh output scaled to the action box; critic Q(s, a, g); target copies
updated softly, theta' <- tau * theta + (1 - tau) * theta'. One update on a mini-batch of
target specs (``etgl_cli.returns``)::

    y      = R + discount * Q'(s_boot, g, mu'(s_boot, g))      (mean over K windows: avg-n)
    L_Q    = mean_j w_j (y_j - Q(s_j, g_j, a_j))^2
    L_mu   = -mean_j Q(s_j, g_j, mu(s_j, g_j))   (+ preact_l2 * mean z^2, off by default)

``discount`` already holds gamma^k, or 0 where the window reached the goal, so the loss never
special-cases n, "longest", success or truncation.

Speed (design.md section 6): acting uses a numpy copy of the actor refreshed after each update
phase (a per-step torch forward costs ~5x more); the update runs on the networks' flat stacks
(``stacked.py``: a hand-written backward, no autograd graph and no autograd dispatch
(``torch.inference_mode``), one fused Adam call per network, one foreach lerp for the targets,
no critic gradients during the actor step, no ``.item()`` syncs). The networks and the frame
live in ``common.py``, the target and losses with their gradients in ``losses.py``;
``ddpg_update`` is the whole update, a single run's (M = 1) and a population's
(``population.py``) alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import torch
from pydantic import Field

from etgl_cli.algorithms.common import PREACT_L2_TEXT, Critic, DeterministicActorCritic
from etgl_cli.algorithms.losses import Batch, critic_grad, ddpg_target, deterministic_actor_grad
from etgl_cli.algorithms.stacked import ActorCriticStacks
from etgl_cli.config import LAYER_SIZES_TEXT, ConfigModel, LayerSizes
from etgl_cli.protocols import Targets

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class DDPGConfig(ConfigModel):
    hidden: LayerSizes = Field([128, 128, 128], description=LAYER_SIZES_TEXT)
    actor_lr: float = Field(1e-4, gt=0, description="Actor Adam learning rate.")
    critic_lr: float = Field(1e-3, gt=0, description="Critic Adam learning rate.")
    tau: float = Field(0.01, gt=0, le=1, description="Soft target update rate.")
    preact_l2: float = Field(0.0, ge=0, description=PREACT_L2_TEXT)
    update_order: Literal["critic-first", "actor-first"] = Field(
        "critic-first",
        description="critic-first: the actor steps on the just-updated critic (this code's "
        "reading of Algorithm 3); actor-first: on the critic before this update (the authors' "
        "code). The critic's step is the same either way.",
    )


class DDPG(DeterministicActorCritic):
    """Goal-conditioned DDPG: deterministic actor, Q critic, soft target networks."""

    Config = DDPGConfig
    critic: Critic
    critic_target: Critic

    def __init__(self, config: DDPGConfig, ctx: BuildContext) -> None:
        super().__init__(config, ctx, Critic)
        self.gamma = ctx.gamma

    def target_values(self, targets: Targets) -> torch.Tensor:
        """y = R + discount * Q'(s_boot, g, mu'(s_boot, g)), averaged over K windows."""
        nets = self.stacks
        return ddpg_target(Batch.of(targets), nets.actor_target, nets.critic_target, nets.box)[0]

    @torch.inference_mode()  # no autograd bookkeeping per call (stacked.py)
    def update(self, targets: Targets) -> dict[str, Any]:
        critic_loss, actor_loss, td = ddpg_update(self.stacks, self.config, Batch.of(targets))
        self.updates += 1
        return {"critic_loss": critic_loss[0], "actor_loss": actor_loss[0], "td_error": td[0]}


def ddpg_update(
    nets: ActorCriticStacks,
    config: DDPGConfig,
    batch: Batch,
    members: Sequence[int] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One DDPG update of ``members`` (all when None) on their stacked ``batch``: the critic's
    step, the actor's (before or after it, ``update_order``), the soft target update.
    Returns each member's L_Q, L_mu [M] and TD errors [M, B]."""
    actor_first = config.update_order == "actor-first"
    if actor_first:
        actor_loss = ddpg_actor_step(nets, config, batch.inputs, members)
    y = ddpg_target(batch, nets.actor_target, nets.critic_target, nets.box)
    critic_loss, td = critic_grad(nets.critic, batch, y)
    nets.critic_adam.step(members)
    if not actor_first:
        actor_loss = ddpg_actor_step(nets, config, batch.inputs, members)
    nets.soft_update(config.tau, members)
    return critic_loss, actor_loss, td


def ddpg_actor_step(
    nets: ActorCriticStacks, config: DDPGConfig, x: torch.Tensor, members: Sequence[int] | None
) -> torch.Tensor:
    """The actor's step of ``members`` (all when None), through the critic and not into it;
    returns each member's L_mu [M]."""
    loss = deterministic_actor_grad(nets.actor, nets.critic, x, nets.box, config.preact_l2)
    nets.actor_adam.step(members)
    return loss
