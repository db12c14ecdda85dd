"""Goal-conditioned SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications"),
with automatic entropy temperature; the thesis's SAC baseline (Fig. 5.2, Table 5.1).

The decisions behind it, with what was measured for them: docs/design-notes.md
("SAC").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from pydantic import Field, model_validator

from etgl_cli.algorithms.common import (
    ActorCritic,
    BoxScaled,
    NumpyMLP,
    TwinCritic,
    generator_state,
    linear_stack,
    mlp,
    obs_input,
    relu_mlp,
    set_generator_state,
    update_generator,
)
from etgl_cli.algorithms.losses import (
    Batch,
    GaussianHead,
    alpha_loss_grad,
    critic_grad,
    sac_actor_grad,
    sac_target,
    squashed_gaussian,
)
from etgl_cli.algorithms.stacked import ActorCriticStacks, FlatAdam, FlatParameter
from etgl_cli.config import LAYER_SIZES_TEXT, ConfigModel, LayerSizes
from etgl_cli.protocols import Obs, Targets
from etgl_cli.seeding import generator_state as np_generator_state
from etgl_cli.seeding import set_generator_state as set_np_generator_state

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class SACConfig(ConfigModel):
    """Options of ``--algo sac`` (unknown keys refused)."""

    hidden: LayerSizes = Field(
        [128, 128, 128], description=f"{LAYER_SIZES_TEXT} The actor and each critic."
    )
    actor_lr: float = Field(3e-4, gt=0, description="Actor Adam learning rate (Table 5.1).")
    critic_lr: float = Field(
        3e-4, gt=0, description="Critic Adam learning rate, both twins (Table 5.1)."
    )
    alpha_lr: float = Field(
        3e-4, gt=0, description="Adam learning rate of log_alpha, the entropy temperature."
    )
    tau: float = Field(5e-3, gt=0, le=1, description="Soft target update rate (Table 5.1).")
    init_alpha: float = Field(1.0, gt=0, description="Entropy temperature alpha at the start.")
    autotune: bool = Field(
        True, description="Learn alpha towards the target entropy; false keeps init_alpha."
    )
    target_entropy: float | None = Field(
        None,
        description="Entropy the temperature aims for, in nats of the env's action units; "
        "None means -|A| on the [-1, 1] box, i.e. -|A| + sum(log half-width) here.",
    )
    log_std_min: float = Field(-20.0, description="Lower clamp of the actor's log-std.")
    log_std_max: float = Field(2.0, description="Upper clamp of the actor's log-std.")

    @model_validator(mode="after")
    def _log_std_range(self) -> SACConfig:
        if self.log_std_min >= self.log_std_max:
            raise ValueError(
                f"log_std_min ({self.log_std_min}) must be below log_std_max ({self.log_std_max})"
            )
        return self


class GaussianActor(BoxScaled):
    """pi(a|s, g): tanh-squashed Gaussian scaled to the action box (see the module doc)."""

    def __init__(
        self,
        in_dim: int,
        act_dim: int,
        hidden: list[int],
        low: np.ndarray,
        high: np.ndarray,
        log_std_range: tuple[float, float],
    ) -> None:
        super().__init__(low, high)
        self.act_dim = act_dim
        self.log_std_range = log_std_range
        self.net = mlp([in_dim, *hidden, 2 * act_dim])
        self.stack = linear_stack(self.net)
        self.register_buffer("log_scale_sum", self.scale.log().sum())

    def head(self) -> GaussianHead:
        """The output's mean and log-std columns, the clamp, the box (live views)."""
        box = (self.scale, self.offset)
        return GaussianHead(self.act_dim, self.log_std_range, box, self.log_scale_sum)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and (clamped) log-std of u."""
        mean, log_std = relu_mlp(self.net, x).split(self.act_dim, dim=-1)
        return mean, log_std.clamp(*self.log_std_range)

    def sample(self, x: torch.Tensor, xi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """a = tanh(m + exp(l) xi) * h + o and log pi(a|s, g), for given standard normals xi."""
        drawn = squashed_gaussian(relu_mlp(self.net, x), xi, self.head())
        return drawn.action, drawn.log_prob

    def mean_action(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self(x)[0]) * self.scale + self.offset


class NumpyGaussianActor(NumpyMLP):
    """The SAC actor in numpy: ``__call__`` is the mean action, ``sample`` draws from pi."""

    def __init__(self, actor: GaussianActor, rng: np.random.Generator) -> None:
        self.rng = rng
        self.act_dim = actor.act_dim
        self.log_std_min, self.log_std_max = actor.log_std_range
        self.refresh(actor)

    def refresh(self, actor: GaussianActor) -> None:
        self.refresh_weights(actor.net)
        self.scale = actor.scale.numpy().copy()
        self.offset = actor.offset.numpy().copy()

    def __call__(self, obs: Obs) -> np.ndarray:
        """The deterministic (mean) action tanh(m) * h + o."""
        mean = self.trunk(obs_input(obs))[: self.act_dim]
        return np.tanh(mean) * self.scale + self.offset

    def sample(self, obs: Obs) -> np.ndarray:
        """a = tanh(m + exp(l) xi) * h + o, xi from the algorithm's acting stream."""
        out = self.trunk(obs_input(obs))
        log_std = np.clip(out[self.act_dim :], self.log_std_min, self.log_std_max)
        xi = self.rng.standard_normal(self.act_dim).astype(np.float32)
        u = out[: self.act_dim] + np.exp(log_std) * xi
        return np.tanh(u) * self.scale + self.offset


class BehaviourPolicy:
    """SAC's training policy: a call draws a ~ pi(.|s, g); ``greedy`` gives the mean action."""

    def __init__(self, actor: NumpyGaussianActor) -> None:
        self.greedy = actor

    def __call__(self, obs: Obs) -> np.ndarray:
        return self.greedy.sample(obs)


class SAC(ActorCritic):
    """Goal-conditioned SAC: squashed Gaussian actor, twin critics, learned temperature."""

    Config = SACConfig
    # (actor_average: the checkpoint's name for the actor's Polyak average, actor_target)
    MODULES = ("actor", "critic", "critic_target", "actor_average", "critic_opt", "actor_opt")
    actor: GaussianActor
    actor_target: GaussianActor
    critic: TwinCritic
    critic_target: TwinCritic

    def __init__(self, config: SACConfig, ctx: BuildContext) -> None:
        # log_alpha, a view of a stack of one number (what a population stacks and Adam steps)
        self.temperature = torch.tensor([math.log(config.init_alpha)])
        self.log_alpha = FlatParameter(self.temperature[0], requires_grad=config.autotune)
        self.alpha_adam = FlatAdam(
            self.temperature, torch.zeros_like(self.temperature), config.alpha_lr, 1
        )
        alpha_group = ((self.alpha_adam, [self.log_alpha]),)
        super().__init__(
            config,
            ctx,
            (GaussianActor, TwinCritic),
            actor_args=((config.log_std_min, config.log_std_max),),
            actor_groups=alpha_group if config.autotune else (),
        )
        # log pi is a density in the env's action units; -|A| is the rule for the [-1, 1]
        # box, so the default target moves with the box (-|A| + sum log h), keeping alpha's
        # equilibrium that of Stable-Baselines3 / Haarnoja et al. whatever the action box.
        default_target = -float(ctx.act_dim) + float(self.actor.log_scale_sum)
        self.target_entropy = (
            default_target if config.target_entropy is None else float(config.target_entropy)
        )
        self.generator = update_generator(ctx)
        self.act_rng = ctx.rng("algo.act")
        self._inference = NumpyGaussianActor(self.actor, self.act_rng)
        self._behaviour = BehaviourPolicy(self._inference)
        self.head = self.actor.head()

    @property
    def actor_average(self) -> GaussianActor:
        """The actor's Polyak average: SAC bootstraps through no target actor, only
        ``policy_change`` (RS-DRB) reads it."""
        return self.actor_target

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    def policy(self) -> NumpyGaussianActor:
        """The deterministic (mean) action: evaluation, greedy explorer steps."""
        return self._inference

    def behaviour_policy(self) -> BehaviourPolicy:
        """Training acting: draws from pi; ``.greedy`` is ``policy()``."""
        return self._behaviour

    def _xi(self, rows: int) -> torch.Tensor:
        return torch.randn((rows, self.actor.act_dim), generator=self.generator)

    def target_values(self, targets: Targets) -> torch.Tensor:
        """y = R + discount * (min_i Q'_i(s_k, a') - alpha log pi(a'|s_k)), a' ~ pi(.|s_k)."""
        batch = Batch.of(targets)
        xi = self._xi(batch.bootstrap.shape[1])[None]
        alpha = self.temperature.exp()[:, None]
        return sac_target(batch, self.actor.stack, self.critic_target.stack, self.head, alpha, xi)[
            0
        ]

    @torch.inference_mode()  # no autograd bookkeeping per call (stacked.py)
    def update(self, targets: Targets) -> dict[str, Any]:
        alpha_adam = self.alpha_adam if self.config.autotune else None
        stats = sac_update(
            self.stacks,
            (self.temperature, alpha_adam, self.target_entropy),
            self.head,
            self.config.tau,
            Batch.of(targets),
            lambda rows: self._xi(rows)[None],
        )
        self.updates += 1
        return {key: value[0] for key, value in stats.items()}

    def state_dict(self) -> dict[str, Any]:
        return {
            **super().state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "generator": generator_state(self.generator),
            "act_rng": np_generator_state(self.act_rng),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        set_generator_state(self.generator, state["generator"])
        set_np_generator_state(self.act_rng, state["act_rng"])


def sac_update(
    nets: ActorCriticStacks,
    temperature: tuple[torch.Tensor, FlatAdam | None, float],
    head: GaussianHead,
    tau: float,
    batch: Batch,
    draw: Callable[[int], torch.Tensor],
    members: Sequence[int] | None = None,
) -> dict[str, torch.Tensor]:
    """One SAC update of ``members`` (all when None) on their stacked ``batch``: both critics'
    step, the actor's, the temperature's where it is learned (``temperature``: log_alpha [M],
    its Adam or None, the target entropy), the soft target update. ``draw(rows)`` gives each
    member's standard normals [M, rows, |A|] (the target's, then the actor's). Returns each
    member's statistics, [M] or [M, B] (TD errors)."""
    log_alpha, alpha_adam, target_entropy = temperature
    alpha = log_alpha.exp()[:, None]  # [M, 1]
    y = sac_target(
        batch, nets.actor, nets.critic_target, head, alpha, draw(batch.bootstrap.shape[1])
    )
    critic_loss, td = critic_grad(nets.critic, batch, y)
    nets.critic_adam.step(members)
    x = batch.inputs
    actor_loss, log_prob = sac_actor_grad(nets.actor, nets.critic, x, draw(x.shape[1]), alpha, head)
    nets.actor_adam.step(members)
    alpha_loss, alpha_grad = alpha_loss_grad(log_alpha, log_prob, target_entropy)
    if alpha_adam is not None:
        alpha_adam.grad.copy_(alpha_grad)
        alpha_adam.step(members)
    nets.soft_update(tau, members)
    return {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "alpha_loss": alpha_loss,
        "alpha": alpha[:, 0],
        "entropy": -log_prob.mean(dim=-1),
        "td_error": td,
    }
