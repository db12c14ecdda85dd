"""Gaussian action noise: a = clip(mu(s, g) + N(0, sigma^2), action box) (DDPG's explorer).

sigma is one number or one per action dimension: N(0, 0.2) on Wall-maze, N(0, (0.3, 0.05)) on
the MuJoCo environments (thesis Tables 5.1 and 5.3). With ``noise_probability`` p < 1 a step
gets noise with probability p and is otherwise the actor's greedy action mu(s, g); p = 1 (the
default) is DDPG's noise on every step, and then no extra random number is drawn.

Exploratory steps: a noisy action (p drew noise and some sigma > 0) comes marked
``exploratory=True``, a greedy one does not. That is the split RS-DRB (Zhang et al.) makes
between exploration and exploitation transitions: its exploration buffer takes the noisy
steps, its exploitation buffer the greedy ones. With noise on every step (p = 1) every step is
exploratory, so RS-DRB's exploitation buffer stays empty and RS-DRB samples only its
exploration (reservoir) buffer; set p < 1 to fill both.

Stateless across episodes apart from its random stream; nothing happens at episode start,
termination or truncation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field, field_validator

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import ActionChoice, Obs, Policy, Transition
from etgl_cli.seeding import generator_state, set_generator_state

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class GaussianConfig(ConfigModel):
    sigma: float | list[float] = Field(
        0.2, description="Noise standard deviation: one value, or one per action dimension."
    )
    noise_probability: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="Probability that a step's action gets noise (exploratory); the others "
        "are the actor's greedy action. 1 = DDPG (noise on every step); RS-DRB needs < 1 to "
        "fill its exploitation buffer.",
    )

    @field_validator("sigma")
    @classmethod
    def _positive(cls, value: float | list[float]) -> float | list[float]:
        values = value if isinstance(value, list) else [value]
        if not values or any(v < 0 for v in values):
            raise ValueError("sigma must be >= 0 (one value or one per action dimension)")
        return value


class GaussianNoise:
    """Gaussian noise on the deterministic actor's action, clipped to the action box."""

    Config = GaussianConfig

    def __init__(self, config: GaussianConfig, ctx: BuildContext) -> None:
        sigma = np.asarray(config.sigma, dtype=np.float32)
        if sigma.ndim == 1 and sigma.shape[0] != ctx.act_dim:
            from etgl_cli.errors import UserError

            raise UserError(
                f"explorer.sigma has {sigma.shape[0]} values but the action has {ctx.act_dim} "
                "dimensions; give one value, or one per dimension."
            )
        self.sigma = np.broadcast_to(sigma, (ctx.act_dim,)).astype(np.float32)
        self.noisy = bool((self.sigma > 0).any())  # sigma = 0 leaves the greedy action
        self.noise_probability = float(config.noise_probability)
        self.low, self.high = ctx.action_low, ctx.action_high
        self.rng = ctx.rng("explorer")

    def begin_episode(self, obs: Obs) -> None:
        pass

    def act(self, obs: Obs, policy: Policy) -> ActionChoice:
        # p = 1 draws no coin, so DDPG's stream (and its numbers) stay as they were.
        if self.noise_probability < 1.0 and self.rng.random() >= self.noise_probability:
            greedy = getattr(policy, "greedy", policy)  # SAC: its mean action
            return ActionChoice(np.clip(greedy(obs), self.low, self.high))
        noise = self.rng.standard_normal(self.sigma.shape[0]).astype(np.float32) * self.sigma
        action = np.clip(policy(obs) + noise, self.low, self.high)
        return ActionChoice(action, exploratory=self.noisy)

    def observe(self, transition: Transition, stored: bool) -> None:
        pass

    def stats(self) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {"rng": generator_state(self.rng)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        set_generator_state(self.rng, state["rng"])
