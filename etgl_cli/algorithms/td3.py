"""Goal-conditioned TD3 (Fujimoto, van Hoof and Meger 2018, "Addressing Function Approximation
Error in Actor-Critic Methods").

DDPG (``ddpg.py``) with three changes. One update on a mini-batch of target specs
(``etgl_cli.returns``: R, the bootstrap input s_k with its goal, and the bootstrap discount)::

    eps    = clip(N(0, (sigma * h)^2), -c * h, c * h)          h: half-width of the action box
    a'     = clip(mu'(s_k, g) + eps, action box)               target-policy smoothing
    y      = R + discount * min(Q'_1, Q'_2)(s_k, g, a')        (mean over K windows: avg-n)
    L_Q    = sum_i mean_j w_j (y_j - Q_i(s_j, g_j, a_j))^2     twin critics
    every ``policy_delay``-th update (the 2nd, 4th, ... for delay 2), and only then:
    L_mu   = -mean_j Q_1(s_j, g_j, mu(s_j, g_j))              delayed actor step
    theta' <- tau * theta + (1 - tau) * theta'                 actor and both critic targets

``discount`` already holds gamma^k, or 0 where the window reached the goal (no bootstrap,
so no smoothing matters there); n-step, longest and avg-n windows need no special case: the
smoothed action is drawn at each window's own bootstrap state. sigma and c are in units of
the action box's half-width h, as Fujimoto et al. state them for actions in [-1, 1] (and as
Stable-Baselines3 applies them), so 0.2 / 0.5 mean the same on any box.

Episode start, termination and truncation are the return estimator's business (the discount);
the algorithm keeps no per-episode state. Acting is deterministic, mu(s, g), through a numpy
copy refreshed after each update phase (``policy()``); explorers add their own noise.

Random streams: the smoothing noise comes from the algorithm's own ``torch.Generator`` seeded
with ``ctx.seed_for("algo")`` and saved in ``state_dict`` with the networks, their targets, the
optimisers and the update counter (which decides when the next actor step falls), so a
resumed run continues bit-identically.

Reported statistics: ``critic_loss`` (summed over the twins), ``actor_loss`` (the latest actor
step's; before the first one, the actor objective at the current parameters), and
``td_error`` of Q_1 (PER's priorities).

Deviations: none in the update rule. Fujimoto et al. use a replay ratio of one update per
step; here the schedule decides (``schedule.updates_per_episode`` by default).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import torch
from pydantic import Field

from etgl_cli.algorithms.common import (
    PREACT_L2_TEXT,
    DeterministicActorCritic,
    TwinCritic,
    generator_state,
    set_generator_state,
    update_generator,
)
from etgl_cli.algorithms.losses import (
    Batch,
    critic_grad,
    deterministic_actor_grad,
    deterministic_objective,
    td3_target,
)
from etgl_cli.algorithms.stacked import ActorCriticStacks
from etgl_cli.config import LAYER_SIZES_TEXT, ConfigModel, LayerSizes
from etgl_cli.protocols import Targets

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class TD3Config(ConfigModel):
    """Options of ``--algo td3`` (unknown keys refused)."""

    hidden: LayerSizes = Field(
        [128, 128, 128], description=f"{LAYER_SIZES_TEXT} The actor and each critic."
    )
    actor_lr: float = Field(1e-4, gt=0, description="Actor Adam learning rate.")
    critic_lr: float = Field(1e-3, gt=0, description="Critic Adam learning rate (both twins).")
    tau: float = Field(0.01, gt=0, le=1, description="Soft target update rate.")
    target_noise: float = Field(
        0.2,
        ge=0,
        description="Std of the target-policy smoothing noise, in half-widths of the action box.",
    )
    noise_clip: float = Field(
        0.5, ge=0, description="Smoothing noise is clipped to +-this many half-widths."
    )
    policy_delay: int = Field(
        2, ge=1, description="One actor and target update every this many critic updates."
    )
    preact_l2: float = Field(0.0, ge=0, description=PREACT_L2_TEXT)


class TD3(DeterministicActorCritic):
    """Goal-conditioned TD3: twin critics, target-policy smoothing, delayed actor updates."""

    Config = TD3Config
    critic: TwinCritic
    critic_target: TwinCritic

    def __init__(self, config: TD3Config, ctx: BuildContext) -> None:
        super().__init__(config, ctx, TwinCritic)
        self.low = torch.as_tensor(ctx.action_low, dtype=torch.float32)
        self.high = torch.as_tensor(ctx.action_high, dtype=torch.float32)
        half_width = self.actor.scale
        self.noise_std = config.target_noise * half_width
        self.noise_limit = config.noise_clip * half_width
        self._noise_floor = -self.noise_limit
        self.generator = update_generator(ctx)
        self._actor_loss: torch.Tensor | None = None

    def smoothing_noise(self, shape: tuple[int, ...]) -> torch.Tensor:
        """clip(N(0, (sigma h)^2), -c h, c h), drawn from the algorithm's own stream."""
        noise = torch.randn(shape, generator=self.generator) * self.noise_std
        return torch.maximum(torch.minimum(noise, self.noise_limit), self._noise_floor)

    def target_values(self, targets: Targets) -> torch.Tensor:
        """y = R + discount * min_i Q'_i(s_k, g, clip(mu'(s_k, g) + eps)), mean over K."""
        batch = Batch.of(targets)
        return td3_target(batch, *self._target_parts(batch))[0]

    def _target_parts(self, batch: Batch) -> tuple[Any, ...]:
        noise = self.smoothing_noise((batch.bootstrap.shape[1], self.actor.scale.shape[0]))
        nets = self.stacks
        return nets.actor_target, nets.critic_target, noise[None], nets.box, (self.low, self.high)

    @torch.inference_mode()  # no autograd bookkeeping per call (stacked.py)
    def update(self, targets: Targets) -> dict[str, Any]:
        batch = Batch.of(targets)
        y = td3_target(batch, *self._target_parts(batch))
        self.updates += 1
        actor_step = self.updates % self.config.policy_delay == 0
        critic_loss, actor_loss, td = td3_update(
            self.stacks, self.config, batch, y, None, None if actor_step else []
        )
        if actor_loss is not None:
            self._actor_loss = actor_loss[0]
        elif self._actor_loss is None:  # no actor step yet: report the objective as it stands
            self._actor_loss = td3_objective(self.stacks, batch.inputs)[0]
        return {"critic_loss": critic_loss[0], "actor_loss": self._actor_loss, "td_error": td[0]}

    def state_dict(self) -> dict[str, Any]:
        return {
            **super().state_dict(),
            "generator": generator_state(self.generator),
            "actor_loss": None if self._actor_loss is None else float(self._actor_loss),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        set_generator_state(self.generator, state["generator"])
        loss = state["actor_loss"]
        self._actor_loss = None if loss is None else torch.tensor(loss, dtype=torch.float32)


def td3_update(
    nets: ActorCriticStacks,
    config: TD3Config,
    batch: Batch,
    y: torch.Tensor,
    members: Sequence[int] | None,
    actor_members: Sequence[int] | None,
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """One TD3 update on the stacked ``batch`` towards its targets ``y``: both critics' step
    for ``members``, and the delayed actor step with the soft target update for
    ``actor_members`` (all when None; [] for none). Returns each member's L_Q [M], L_mu [M]
    (None without an actor step) and Q_1's TD errors [M, B]."""
    critic_loss, td = critic_grad(nets.critic, batch, y)
    nets.critic_adam.step(members)
    if actor_members is not None and not actor_members:
        return critic_loss, None, td
    x, q1 = batch.inputs, nets.critic.every_other()  # L_mu on Q_1 alone: half the work
    actor_loss = deterministic_actor_grad(nets.actor, q1, x, nets.box, config.preact_l2)
    nets.actor_adam.step(actor_members)
    nets.soft_update(config.tau, actor_members)
    return critic_loss, actor_loss, td


def td3_objective(nets: ActorCriticStacks, x: torch.Tensor) -> torch.Tensor:
    """L_mu on Q_1 without its penalty, no gradient: what TD3 reports before its first actor
    step."""
    return deterministic_objective(nets.actor, nets.critic.every_other(), x, nets.box)
