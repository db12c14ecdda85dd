"""What epsilon_z- and epsilon_t-greedy share: the epsilon schedule and the greedy step (their
config fields), and the explorer that, with probability epsilon, runs an option (an action
sequence, open-loop, or a real-time tree grown action by action), else takes a greedy step."""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.errors import UserError
from etgl_cli.protocols import ActionChoice, Obs, Policy, Transition
from etgl_cli.seeding import generator_state, set_generator_state

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext


class ScheduleFields(ConfigModel):
    """The epsilon schedule and the greedy step shared by epsilon_z- and epsilon_t-greedy."""

    epsilon: float = Field(1.0, ge=0.0, le=1.0, description="Initial exploration probability.")
    decay: float = Field(
        0.9999988, gt=0.0, le=1.0, description="epsilon *= decay after every decision."
    )
    floor: float = Field(0.01, ge=0.0, le=1.0, description="epsilon never decays below this.")
    decay_on: Literal["decisions", "every-step"] = Field(
        "decisions",
        description="decisions: epsilon decays after each of the explorer's decisions in "
        "training (the thesis); every-step: also after each warm-up step the actor takes "
        "and each evaluation step, as the authors' get_action decays on every call.",
    )
    greedy_action: Literal["mean", "sample"] = Field(
        "mean",
        description="What a step between options takes from an algorithm that acts "
        "stochastically in training (SAC): mean, its deterministic mean action (as "
        "evaluation takes); sample, a draw from its policy (as it acts with no explorer). "
        "Only with such an algorithm; deterministic ones (DDPG, TD3) have only the first.",
    )


def greedy_choice(obs: Obs, policy: Policy, sample: bool = False) -> ActionChoice:
    """A greedy step: the deterministic action (SAC: its mean, the behaviour policy's
    ``greedy``), or with ``sample`` the behaviour policy's own draw (SAC: a ~ pi)."""
    act = policy if sample else getattr(policy, "greedy", policy)
    return ActionChoice(np.asarray(act(obs), dtype=np.float32))


def refuse_sampling_a_deterministic_algorithm(config: ScheduleFields, ctx: BuildContext) -> None:
    """``greedy_action = "sample"`` needs an algorithm whose training policy is a distribution
    (a ``behaviour_policy``): elsewhere there is nothing to draw, and it would do nothing."""
    if config.greedy_action == "sample" and not hasattr(ctx.algorithm, "behaviour_policy"):
        raise UserError(
            "explorer.greedy_action = 'sample' draws the steps between options from an "
            "algorithm that acts stochastically in training (SAC: --algo sac); this run's "
            "algorithm acts deterministically, so it would do nothing. Remove "
            "explorer.greedy_action, or use --algo sac."
        )


class OptionQueue(deque):
    """The actions of an open-loop option not yet taken (float32 [act_dim] each)."""

    def next_choice(self) -> ActionChoice | None:
        """The option's next action, or None when it is done."""
        return ActionChoice(self.popleft(), exploratory=True) if self else None

    def start(self, option: np.ndarray) -> ActionChoice:
        """Run ``option`` float32 [L, act_dim] (L >= 1) in place of any under way: its first
        action now, the rest next."""
        self.clear()
        self.extend(option[1:])
        return ActionChoice(option[0], exploratory=True)

    def state(self, act_dim: int) -> np.ndarray:
        """The actions left, float32 [L, act_dim] (a checkpoint's ``queue``)."""
        return np.array(list(self), dtype=np.float32).reshape(-1, act_dim)

    def load(self, rows: Any) -> None:
        self.clear()
        self.extend(np.asarray(row, dtype=np.float32) for row in rows)


class OptionExplorer:
    """Decisions with probability epsilon of an option, else the greedy action.

    The loop that calls it: ``act`` asks ``continue_option`` for the next action of the
    option under way; with none, one decision: with probability epsilon ``start_option``
    begins one (and returns its first action), else the greedy action. Subclasses implement
    those two; ``OpenLoopExplorer`` does it for options that are action sequences.
    """

    progress_columns: ClassVar[dict[str, str]] = {"epsilon": "eps"}  # etgl train's live line

    @classmethod
    def pure_settings(cls) -> dict[str, Any]:
        """Every decision explores (``etgl coverage --pure``): epsilon = 1 throughout."""
        return {"epsilon": 1.0, "decay": 1.0, "floor": 1.0}

    @classmethod
    def rescaled_settings(cls, options: Mapping[str, Any], shorter_by: float) -> dict[str, Any]:
        """The decay in a run ``shorter_by`` times shorter (``--quick``): ``decay **
        shorter_by``, so epsilon after a share p of the run, ``decay ** (p * decisions)``, is
        the thesis's after the same share (the decisions per frame being the same)."""
        return {"decay": float(options["decay"] ** shorter_by)}

    def __init__(self, config: ScheduleFields, ctx: BuildContext) -> None:
        refuse_sampling_a_deterministic_algorithm(config, ctx)
        self.sample_greedy = config.greedy_action == "sample"
        self.epsilon = float(config.epsilon)
        self.decay = float(config.decay)
        self.floor = float(config.floor)
        self.decays_elsewhere = config.decay_on == "every-step"
        self.low = np.asarray(ctx.action_low, dtype=np.float32)
        self.high = np.asarray(ctx.action_high, dtype=np.float32)
        self.act_dim = int(ctx.act_dim)
        self.span = self.high.astype(np.float64) - self.low
        self.rng = ctx.rng("explorer")
        self.options = 0
        self.decisions = 0

    # ----------------------------------------------------------------- the schedule

    def decide(self) -> bool:
        """One decision: True = explore (probability epsilon); then epsilon decays once."""
        explore = bool(self.rng.random() < self.epsilon)
        self.epsilon = max(self.epsilon * self.decay, self.floor)
        self.decisions += 1
        if explore:
            self.options += 1
        return explore

    def other_steps(self, steps: int) -> None:
        """Steps taken without a decision here (warm-up by the actor, evaluation): epsilon
        decays once for each with ``decay_on = "every-step"``."""
        if not self.decays_elsewhere:
            return
        epsilon, decay, floor = self.epsilon, self.decay, self.floor
        for _ in range(steps):  # one by one, as decide(): the same floats
            epsilon = max(epsilon * decay, floor)
        self.epsilon = epsilon

    def random_action(self) -> np.ndarray:
        """Uniform in the action box (low + span * U[0, 1); ~5x faster than rng.uniform)."""
        return (self.low + self.span * self.rng.random(self.act_dim)).astype(np.float32)

    # ----------------------------------------------------------------- options

    def continue_option(self, obs: Obs) -> ActionChoice | None:
        """The next action of the option under way, or None when none is."""
        raise NotImplementedError

    def start_option(self, obs: Obs) -> ActionChoice:
        """A new option from ``obs`` (the decision was to explore): its first action."""
        raise NotImplementedError

    # ----------------------------------------------------------------- Explorer protocol

    def begin_episode(self, obs: Obs) -> None:
        pass

    def act(self, obs: Obs, policy: Policy) -> ActionChoice:
        choice = self.continue_option(obs)
        if choice is None and self.decide():
            choice = self.start_option(obs)
        return greedy_choice(obs, policy, self.sample_greedy) if choice is None else choice

    def observe(self, transition: Transition, stored: bool) -> None:
        pass

    def stats(self) -> dict[str, float]:
        return {"epsilon": self.epsilon, "options": float(self.options)}

    def state_dict(self) -> dict[str, Any]:
        return {
            "rng": generator_state(self.rng),
            "epsilon": self.epsilon,
            "options": self.options,
            "decisions": self.decisions,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        set_generator_state(self.rng, state["rng"])
        self.epsilon = float(state["epsilon"])
        self.options = int(state["options"])
        self.decisions = int(state["decisions"])


class OpenLoopExplorer(OptionExplorer):
    """An option explorer whose options are action sequences run open-loop.

    Subclasses implement ``make_option(obs) -> float32 [L, act_dim]`` (L >= 1).
    """

    def __init__(self, config: ScheduleFields, ctx: BuildContext) -> None:
        super().__init__(config, ctx)
        self.queue = OptionQueue()

    def make_option(self, obs: Obs) -> np.ndarray:
        raise NotImplementedError

    def continue_option(self, obs: Obs) -> ActionChoice | None:
        return self.queue.next_choice()

    def start_option(self, obs: Obs) -> ActionChoice:
        return self.queue.start(self.make_option(obs))

    def begin_episode(self, obs: Obs) -> None:
        self.queue.clear()

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "queue": self.queue.state(self.act_dim)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.queue.load(state["queue"])
