"""Ornstein-Uhlenbeck action noise (Lillicrap et al. 2016, the original DDPG's explorer).

The noise x follows a discretised Ornstein-Uhlenbeck process, one step per real environment
step, and is added to the deterministic actor's action:

    x_{t+1} = x_t + theta * (mu - x_t) * dt + sigma * sqrt(dt) * N(0, I)
    a_t     = clip(mu(s_t, g) + x_{t+1}, action box)

With theta = 0.15, sigma = 0.2, dt = 0.01 and mu = 0 (the values of OpenAI Baselines' DDPG),
x drifts slowly, so consecutive actions are correlated: a temporally extended exploration, like
epsilon_z-greedy's repeated actions but smooth.

Episode start: x is reset to ``x0`` (0 by default), so no episode inherits the last one's drift.
Termination and truncation: nothing happens (the next episode starts with a reset). Every action
is exploratory (noise on every step), as DDPG's Gaussian noise.

This module is an example of an etgl explorer plugin, in its own package: a pydantic ``Config``
(deriving from ``etgl_cli.config.ConfigModel``: unknown keys and loose types are refused, every
field described), a class with the ``etgl_cli.protocols.Explorer`` methods, its own random
stream (``ctx.rng("explorer")``) and a ``state_dict`` that a checkpoint can hold, registered
through the ``etgl.explorers`` entry point in ``pyproject.toml``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.errors import UserError
from etgl_cli.protocols import ActionChoice, Obs, Policy, Transition
from etgl_cli.seeding import generator_state, set_generator_state

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

__all__ = ["OUConfig", "OUNoise"]


class OUConfig(ConfigModel):
    """Settings of the Ornstein-Uhlenbeck noise."""

    theta: float = Field(0.15, ge=0.0, description="Mean reversion rate theta.")
    sigma: float | list[float] = Field(
        0.2, description="Volatility sigma: one value, or one per action dimension."
    )
    mu: float = Field(0.0, description="Long-run mean of the noise.")
    dt: float = Field(0.01, gt=0.0, le=1.0, description="Time step of the discretisation.")
    x0: float = Field(0.0, description="Noise value at every episode start.")


class OUNoise:
    """Ornstein-Uhlenbeck noise on the actor's action (temporally correlated), clipped."""

    Config = OUConfig

    def __init__(self, config: OUConfig, ctx: BuildContext) -> None:
        sigma = np.asarray(config.sigma, dtype=np.float64)
        if sigma.ndim == 1 and sigma.shape[0] != ctx.act_dim:
            raise UserError(
                f"explorer.sigma has {sigma.shape[0]} values but the action has {ctx.act_dim} "
                "dimensions; give one value, or one per dimension."
            )
        if np.any(sigma < 0):
            raise UserError(f"explorer.sigma = {config.sigma} must be >= 0.")
        self.sigma = np.broadcast_to(sigma, (ctx.act_dim,)).copy()
        self.theta, self.mu, self.dt, self.x0 = config.theta, config.mu, config.dt, config.x0
        self.low = np.asarray(ctx.action_low, dtype=np.float32)
        self.high = np.asarray(ctx.action_high, dtype=np.float32)
        self.rng = ctx.rng("explorer")  # this component's own stream, spawned from the run seed
        self.x = np.full(ctx.act_dim, self.x0, dtype=np.float64)

    def begin_episode(self, obs: Obs) -> None:
        self.x[:] = self.x0

    def act(self, obs: Obs, policy: Policy) -> ActionChoice:
        noise = self.rng.standard_normal(self.x.shape[0])
        self.x += (
            self.theta * (self.mu - self.x) * self.dt + self.sigma * math.sqrt(self.dt) * noise
        )
        action = np.clip(policy(obs) + self.x.astype(np.float32), self.low, self.high)
        return ActionChoice(action.astype(np.float32), exploratory=True)

    def observe(self, transition: Transition, stored: bool) -> None:
        pass  # the noise does not depend on what happened

    def stats(self) -> dict[str, float]:
        """Logged per episode and evaluation (a column of episodes.csv and metrics.csv)."""
        return {"ou_noise_norm": float(np.linalg.norm(self.x))}

    def state_dict(self) -> dict[str, Any]:
        return {"x": self.x.copy(), "rng": generator_state(self.rng)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.x = np.asarray(state["x"], dtype=np.float64).copy()
        set_generator_state(self.rng, state["rng"])
