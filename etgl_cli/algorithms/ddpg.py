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
updates, no critic gradients during the actor step, and no ``.item()`` syncs. The networks
and these update pieces live in ``common.py``, shared with TD3 and SAC.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import torch
from pydantic import Field

from etgl_cli.algorithms.common import (
    PREACT_L2_TEXT,
    Actor,
    Critic,
    NumpyActor,
    actor_objective,
    adam,
    flat_bootstrap,
    frozen,
    load_module_states,
    mean_over_windows,
    module_states,
    seeded_init,
    soft_update,
    squared_td,
    target_copy,
)
from etgl_cli.config import LAYER_SIZES_TEXT, ConfigModel, LayerSizes
from etgl_cli.protocols import Targets

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

# What a checkpoint holds besides the update counter: networks, targets, optimisers.
MODULES = ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt")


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


class DDPG:
    """Goal-conditioned DDPG: deterministic actor, Q critic, soft target networks."""

    Config = DDPGConfig

    def __init__(self, config: DDPGConfig, ctx: BuildContext) -> None:
        self.config = config
        self.gamma = ctx.gamma
        in_dim = ctx.obs_dim + ctx.goal_dim
        act_dim = ctx.act_dim
        low, high = ctx.action_low, ctx.action_high
        with seeded_init(ctx):
            self.actor = Actor(in_dim, act_dim, config.hidden, low, high)
            self.critic = Critic(in_dim, act_dim, config.hidden)
        self.actor_target = target_copy(self.actor)
        self.critic_target = target_copy(self.critic)
        self.actor_opt = adam(self.actor.parameters(), config.actor_lr)
        self.critic_opt = adam(self.critic.parameters(), config.critic_lr)
        self._online = [*self.actor.parameters(), *self.critic.parameters()]
        self._target = [*self.actor_target.parameters(), *self.critic_target.parameters()]
        self._critic_params = list(self.critic.parameters())
        self._inference = NumpyActor(self.actor)
        self.updates = 0

    def policy(self) -> NumpyActor:
        return self._inference

    def sync_inference(self) -> None:
        self._inference.refresh(self.actor)

    def target_policy(self) -> NumpyActor:
        """The target (Polyak-averaged) actor's deterministic policy, as it is now."""
        return NumpyActor(self.actor_target)

    @torch.no_grad()
    def target_values(self, targets: Targets) -> torch.Tensor:
        """y = R + discount * Q'(s_boot, g, mu'(s_boot, g)), averaged over K windows."""
        ret = torch.from_numpy(targets.ret)
        discount = torch.from_numpy(targets.discount)
        flat = flat_bootstrap(targets.bootstrap_input)
        q_next = self.critic_target(flat, self.actor_target(flat)).reshape(ret.shape)
        return mean_over_windows(ret + discount * q_next)

    def update(self, targets: Targets) -> dict[str, Any]:
        x = torch.from_numpy(targets.inputs)
        a = torch.from_numpy(targets.actions)
        actor_first = self.config.update_order == "actor-first"
        if actor_first:
            actor_loss = self._actor_step(x)
        y = self.target_values(targets)
        td = y - self.critic(x, a)
        critic_loss = squared_td(td, targets.weights)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        if not actor_first:
            actor_loss = self._actor_step(x)

        soft_update(self._target, self._online, self.config.tau)
        self.updates += 1
        return {
            "critic_loss": critic_loss.detach(),
            "actor_loss": actor_loss.detach(),
            "td_error": td.detach(),
        }

    def _actor_step(self, x: torch.Tensor) -> torch.Tensor:
        with frozen(self._critic_params):
            actor_loss = actor_objective(self.critic, self.actor, x, self.config.preact_l2)
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_opt.step()
        return actor_loss

    @torch.no_grad()
    def policy_change(self, inputs: np.ndarray) -> float:
        """Mean |mu(s, g) - mu'(s, g)| on ``inputs``: how much the policy still changes."""
        x = torch.from_numpy(inputs)
        return float((self.actor(x) - self.actor_target(x)).abs().mean())

    def state_dict(self) -> dict[str, Any]:
        return {**module_states(self, MODULES), "updates": self.updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_module_states(self, MODULES, state)
        self.updates = int(state["updates"])
        self.sync_inference()
