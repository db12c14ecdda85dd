"""Count-based intrinsic motivation (thesis Eq. 3.2): Gaussian action noise plus a visit bonus.

Acting is the ``gaussian`` explorer's (a = clip(mu(s, g) + N(0, sigma^2), action box)). At
update time the return estimators add, to the reward of every step of a target's window,

    b(s') = min(beta * N(cell(s'))^-1/2, cap),    N(c) = initial_count + increment * visits(c)

where s' is the step's next achieved goal and visits(c) counts the agent's real, stored steps
whose next achieved goal fell in cell c over the whole training (the ``density``, a grid of
0.5 cells by default). Thesis Table 5.3: beta = 25 (Wall-maze) / 5 (MuJoCo); a visit adds
0.001 / 0.01 / 0.1 (Wall-maze / U-maze / Point-push). The authors' code starts every count at
0.01 and caps the bonus at 0.1 (spec, code).

How the cap and beta interact: the bonus is below the cap only once N >= (beta / cap)^2, i.e.
62,500 count units for beta = 25 (62.5M visits of one cell at increment 0.001) and 2,500 for
beta = 5 (250k visits at 0.01, 25k at 0.1). With the thesis's values the bonus is therefore
a flat +0.1 on nearly every step and beta barely matters; ``cap = "none"`` removes the cap
(beta / sqrt(0.01) = 10 beta for an unvisited cell). "No cap" is the string ``"none"``, not
None or inf: TOML has no null, and the run's config.toml must say it so that feeding it back
with ``--config`` gives the same run (``--set explorer.cap=none`` works too).

The bonus is computed when a batch is sampled, from the counts at that time, so older
transitions get the bonus of their cell as it is now. Nothing happens at episode start,
termination or truncation apart from the Gaussian explorer's behaviour (none).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import Field, field_validator

from etgl_cli.protocols import Transition
from etgl_cli.seeding import generator_state, set_generator_state
from etgl_plugins.densities import DEFAULT_DENSITY, validate_density_spec
from etgl_plugins.explorers.gaussian import GaussianConfig, GaussianNoise

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class CountBonusConfig(GaussianConfig):
    beta: float = Field(25.0, ge=0.0, description="Bonus scale beta (25 Wall-maze, 5 MuJoCo).")
    increment: float = Field(
        0.001, gt=0.0, description="Count added per visit (0.001 / 0.01 / 0.1, Table 5.3)."
    )
    initial_count: float = Field(
        0.01, gt=0.0, description="Count every cell starts with (authors' code)."
    )
    cap: Annotated[float, Field(gt=0.0)] | Literal["none"] = Field(
        0.1, description='Largest bonus per step (authors\' code: 0.1); "none" = no cap.'
    )
    density: dict[str, Any] = Field(
        default_factory=lambda: dict(DEFAULT_DENSITY),
        description="Cell counts N: a density estimator {name, ...options} (grid, simhash).",
    )

    @field_validator("density", mode="before")
    @classmethod
    def _density(cls, value: Any) -> dict[str, Any]:
        return validate_density_spec(value)


class CountBonus(GaussianNoise):
    """Gaussian noise + count-based intrinsic reward min(beta N^-1/2, cap) (Eq. 3.2)."""

    Config = CountBonusConfig

    def __init__(self, config: CountBonusConfig, ctx: BuildContext) -> None:
        super().__init__(config, ctx)
        self.beta = float(config.beta)
        self.increment = float(config.increment)
        self.initial_count = float(config.initial_count)
        self.cap = None if config.cap == "none" else float(config.cap)
        self.density = ctx.build("densities", config.density)

    def observe(self, transition: Transition, stored: bool) -> None:
        if stored:
            self.density.increment(transition.next_obs["achieved_goal"][None], self.increment)

    def reward_bonus(self, next_achieved_goal: np.ndarray) -> np.ndarray:
        """The bonus of next achieved goals [B, K, g] (any leading shape) -> float32 [B, K]."""
        counts = self.initial_count + self.density.value(next_achieved_goal)
        bonus = self.beta / np.sqrt(counts)
        if self.cap is not None:
            np.minimum(bonus, self.cap, out=bonus)
        return bonus.astype(np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {"rng": generator_state(self.rng), "density": self.density.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        set_generator_state(self.rng, state["rng"])
        self.density.load_state_dict(state["density"])
