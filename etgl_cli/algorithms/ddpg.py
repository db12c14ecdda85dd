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
phase (a per-step torch forward costs ~5x more); the update uses fused Adam, foreach target
updates, no critic gradients during the actor step, and no ``.item()`` syncs. The networks and
the frame live in ``common.py``, the target and losses in ``losses.py`` (a population's
stacked update computes them with the same functions), shared with TD3 and SAC.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import torch
from pydantic import Field

from etgl_cli.algorithms.common import (
    PREACT_L2_TEXT,
    Critic,
    DeterministicActorCritic,
    frozen,
    soft_update,
)
from etgl_cli.algorithms.losses import Batch, actor_objective, critic_loss, ddpg_target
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

    @torch.no_grad()
    def target_values(self, targets: Targets) -> torch.Tensor:
        """y = R + discount * Q'(s_boot, g, mu'(s_boot, g)), averaged over K windows."""
        return self._target_values(Batch.of(targets))

    def _target_values(self, batch: Batch) -> torch.Tensor:
        return ddpg_target(batch, self.actor_target.with_preactivation, self.critic_target)

    def update(self, targets: Targets) -> dict[str, Any]:
        batch = Batch.of(targets)
        actor_first = self.config.update_order == "actor-first"
        if actor_first:
            actor_loss = self._actor_step(batch.inputs)
        with torch.no_grad():
            y = self._target_values(batch)
        loss, td = critic_loss(y, self.critic(batch.inputs, batch.actions), batch.weights)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        if not actor_first:
            actor_loss = self._actor_step(batch.inputs)

        soft_update(self._target, self._online, self.config.tau)
        self.updates += 1
        return {
            "critic_loss": loss.detach(),
            "actor_loss": actor_loss.detach(),
            "td_error": td.detach(),
        }

    def _actor_step(self, x: torch.Tensor) -> torch.Tensor:
        with frozen(self._critic_params):
            actor_loss = actor_objective(
                self.critic, self.actor.with_preactivation, x, self.config.preact_l2
            )
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_opt.step()
        return actor_loss
