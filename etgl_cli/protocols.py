"""The small interfaces every component plugs in through.

Data flows one way: env -> explorer -> transition -> buffer -> return estimator -> update.
The episode loop (``etgl_cli.loop.run_trial``) is the only caller, and reads like this::

    obs, _ = env.reset(seed=...)
    explorer.begin_episode(obs)
    while True:
        choice = explorer.act(obs, policy)            # policy: the actor's numpy inference copy
        next_obs, reward, terminated, truncated, info = env.step(choice.action)
        transition = Transition(obs, choice.action, reward, next_obs, terminated, truncated)
        if choice.stored:                             # tree traversal steps are not frames
            episode.append(transition)
        explorer.observe(transition, stored=choice.stored)
        if terminated or truncated: break
        obs = next_obs
    buffer.add_episode(episode.finish())
    for sample in buffer.sample_batches(C, batch_size, progress):   # after warm-up
        targets = returns.targets(sample)
        stats = algorithm.update(targets)
        buffer.feedback(sample, stats)                 # PER priorities; a no-op elsewhere
    algorithm.sync_inference()

Every component owns a ``numpy.random.Generator`` spawned from the run seed under its own key
and exposes ``state_dict()`` / ``load_state_dict()`` returning plain data (arrays, numbers,
generator states), so a checkpoint is the union of them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, Protocol, overload, runtime_checkable

import numpy as np

Obs = dict[str, np.ndarray]
"""A goal-conditioned observation: ``observation``, ``achieved_goal``, ``desired_goal``."""


class Transition(NamedTuple):
    """One real environment step, as the loop hands it to the explorer and the episode."""

    obs: Obs
    action: np.ndarray
    reward: float
    next_obs: Obs
    terminated: bool
    truncated: bool


class ActionChoice(NamedTuple):
    """What an explorer asks the loop to do next.

    ``stored=False`` marks a real-time tree traversal step: the loop executes it, does not
    store it and counts it apart from training frames. ``exploratory`` marks actions that did
    not come from the policy (RS-DRB routes those to its exploration buffer).
    """

    action: np.ndarray
    stored: bool = True
    exploratory: bool = False


class Policy(Protocol):
    """The deterministic actor, numpy-fast: ``policy(obs) -> action`` for one observation."""

    def __call__(self, obs: Obs) -> np.ndarray: ...


class Stateful(Protocol):
    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


# --------------------------------------------------------------------------- environments


@runtime_checkable
class GoalEnv(Protocol):
    """A Gymnasium env with dict observations and vectorised goal functions.

    ``compute_reward`` and ``compute_terminated`` broadcast over leading batch dimensions
    (HER and the return estimators call them on ``[batch, window, goal_dim]`` arrays).
    """

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any: ...

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any: ...


@runtime_checkable
class ModelAccess(Protocol):
    """A perfect model of the environment, usable without touching the running episode.

    States are flat float64 arrays; ``simulate`` steps a batch of them (one row each) and
    returns the next states and their achieved goals. ``rng`` feeds any noise the dynamics
    have (Wall-maze's push-back), so the tree search owns the random stream.
    """

    def get_state(self) -> np.ndarray: ...

    def set_state(self, state: np.ndarray) -> None: ...

    def simulate(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]: ...


@runtime_checkable
class Reversible(Protocol):
    """Assumption 1 of the thesis: every move can be walked back (real-time trees).

    ``action_towards(state, target)`` gives one action that moves the agent from ``state``
    towards ``target`` (both as ``get_state`` returns them); the explorer steers with it
    step by step from the states it observes.
    """

    reversible: bool

    def action_towards(self, state: np.ndarray, target_state: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class CoverageSpec:
    """Reachability data for coverage: a grid of ``cell``-sided squares (or cubes) over ``bounds``.

    ``bounds`` holds a (min, max) pair per axis, 2 or 3 axes: ``(x_min, x_max, y_min, y_max)``
    or with ``z_min, z_max``. ``free[i, j(, k)]`` says whether the cell with lower corner
    ``(bounds[0] + i * cell, bounds[2] + j * cell(, bounds[4] + k * cell))`` is reachable.
    ``point`` names the vector whose first numbers place a stored step: its ``achieved_goal``
    (the mazes) or its ``observation`` (a manipulator's hand, where the goal is an object's).
    """

    bounds: tuple[float, ...]
    cell: float
    free: np.ndarray
    point: Literal["achieved_goal", "observation"] = "achieved_goal"

    def __post_init__(self) -> None:
        if len(self.bounds) not in (4, 6):
            raise ValueError(f"coverage bounds are 2 or 3 (min, max) pairs, got {self.bounds}")
        if np.ndim(self.free) != self.dims:
            raise ValueError(
                f"a coverage grid over {self.dims} axes needs a {self.dims}-D free array, "
                f"got shape {np.shape(self.free)}"
            )
        if self.point not in ("achieved_goal", "observation"):
            raise ValueError(f"coverage point must be achieved_goal or observation: {self.point}")

    @property
    def dims(self) -> int:
        """The grid's axes: 2 (x, y) or 3 (x, y, z)."""
        return len(self.bounds) // 2


@runtime_checkable
class HasCoverage(Protocol):
    def coverage_spec(self) -> CoverageSpec: ...


def env_capabilities(env: Any) -> frozenset[str]:
    """The capability names an environment offers; strategies declare the ones they need."""
    base = getattr(env, "unwrapped", env)
    caps: set[str] = set()
    if isinstance(base, GoalEnv):
        caps.add("goals")
    if isinstance(base, ModelAccess):
        caps.add("model")
    if getattr(base, "reversible", False) and callable(getattr(base, "action_towards", None)):
        caps.add("reversible")
    if isinstance(base, HasCoverage):
        caps.add("coverage")
    return frozenset(caps)


# --------------------------------------------------------------------------- explorers


class Explorer(Stateful, Protocol):
    """Chooses the actions the agent takes in the real environment (thesis Algorithm 2)."""

    def begin_episode(self, obs: Obs) -> None: ...

    def act(self, obs: Obs, policy: Policy) -> ActionChoice: ...

    def observe(self, transition: Transition, stored: bool) -> None: ...

    def stats(self) -> dict[str, float]:
        """Numbers worth showing and logging (e.g. ``epsilon``); may be empty."""
        ...


@runtime_checkable
class CountsOtherSteps(Protocol):
    """An explorer told of the steps taken without asking it: the actor's during warm-up
    (``schedule.warmup_acting = "actor"``) and the evaluation episodes' (the authors' epsilon
    decays on those as well)."""

    def other_steps(self, steps: int) -> None: ...


@runtime_checkable
class HasVariants(Protocol):
    """A strategy class one of whose options names a variant of it, shown after its name
    (epsilon_t-greedy's tree model: ``et-greedy:env``); a run that changes that option has
    switched strategy rather than set an option of it."""

    variant_option: str


@runtime_checkable
class SweepsBudget(Protocol):
    """An explorer class that ``etgl coverage`` can run at a budget N: the explorer's own
    settings that N stands for (the built-ins: a tree budget, a longest option)."""

    @classmethod
    def budget_settings(cls, budget: int) -> dict[str, Any]: ...


@runtime_checkable
class ExploresPurely(Protocol):
    """An explorer class whose settings can make every one of its decisions explore, for
    ``etgl coverage --pure`` (the built-ins: epsilon = 1 throughout). An explorer without them
    acts as its settings say (every action of ``--pure`` is the explorer's anyway)."""

    @classmethod
    def pure_settings(cls) -> dict[str, Any]: ...


@runtime_checkable
class ScalesWithFrames(Protocol):
    """An explorer class with settings tied to the training length: ``--quick`` asks it for
    their values in a run ``shorter_by`` (thesis frames / frames) times shorter, given the
    explorer's settings for the thesis's length."""

    @classmethod
    def rescaled_settings(cls, options: Mapping[str, Any], shorter_by: float) -> dict[str, Any]: ...


@runtime_checkable
class ShowsProgress(Protocol):
    """An explorer whose stats the live progress line of ``etgl train`` shows: stats key ->
    the short label shown before its value (e.g. ``{"epsilon": "eps"}``)."""

    progress_columns: Mapping[str, str]


# --------------------------------------------------------------------------- replay


@dataclass
class Sample:
    """A mini-batch of transition slots in one storage, with the goals to learn them for.

    ``goals`` equals the stored desired goals unless a relabeller changed some of them
    (``relabelled`` marks those rows); returns for relabelled rows are re-evaluated along the
    window with the env's ``compute_reward`` / ``compute_terminated``.
    """

    storage: Any  # etgl_cli.storage.EpisodeStorage
    slots: np.ndarray  # int64 [batch]
    goals: np.ndarray  # float32 [batch, goal_dim]
    relabelled: np.ndarray  # bool [batch]
    weights: np.ndarray | None = None  # importance weights (PER); None means uniform
    source: str = ""  # which storage of a multi-storage buffer (e.g. "D_beta", "D_e")


class ReplayBuffer(Stateful, Protocol):
    """Storage(s) + retention + sampler: receives whole episodes, yields mini-batches."""

    def add_episode(self, episode: Any) -> None:  # etgl_cli.storage.Episode
        ...

    def sample_batches(self, count: int, batch_size: int, progress: float) -> Sequence[Sample]:
        """``count`` mini-batches for one update phase; ``progress`` in [0, 1] is frames
        done / total frames (GDRB's tau_e). Sampling never changes what is stored. A list
        draws them all now; ``LazyBatches`` draws each when the loop reads it, after the
        update (and ``feedback``) on the one before: PER's priorities reach the next batch."""
        ...

    def feedback(self, sample: Sample, td_error: np.ndarray | None) -> None:
        """After an update on ``sample``; PER updates priorities, others ignore it."""
        ...

    def __len__(self) -> int: ...


class LazyBatches(Sequence[Sample]):
    """An update phase's ``count`` mini-batches, each drawn by ``draw()`` when it is first
    read (in order). The loop reads batch i+1 after its update on batch i, so a buffer whose
    draws depend on the feedback (PER) samples as after each update."""

    def __init__(self, count: int, draw: Callable[[], Sample]) -> None:
        self.count = count
        self.draw = draw
        self.drawn: list[Sample] = []

    def __len__(self) -> int:
        return self.count

    @overload
    def __getitem__(self, index: int) -> Sample: ...

    @overload
    def __getitem__(self, index: slice) -> list[Sample]: ...

    def __getitem__(self, index: int | slice) -> Sample | list[Sample]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(self.count))]
        if not -self.count <= index < self.count:
            raise IndexError(f"batch {index} of a phase of {self.count}")
        index %= self.count
        while len(self.drawn) <= index:
            self.drawn.append(self.draw())
        return self.drawn[index]


@dataclass
class Targets:
    """The parts of y = R + discount * V'(bootstrap_obs, goal), per sampled transition.

    With K > 1 windows per transition (avg-n), ``ret``, ``discount`` and ``bootstrap_input``
    carry a leading K axis after the batch axis and the algorithm averages the K targets.
    ``inputs``/``bootstrap_input`` are network inputs: observation concatenated with goal.
    """

    inputs: np.ndarray  # float32 [B, obs+goal]
    actions: np.ndarray  # float32 [B, act]
    ret: np.ndarray  # float32 [B] or [B, K]
    discount: np.ndarray  # float32 [B] or [B, K]; 0 where the window ends in success
    bootstrap_input: np.ndarray  # float32 [B, obs+goal] or [B, K, obs+goal]
    weights: np.ndarray | None = None


class ReturnEstimator(Protocol):
    """Turns sampled slots (and their goals) into target specs (design.md section 3)."""

    def targets(self, sample: Sample) -> Targets: ...


class GoalRelabeller(Stateful, Protocol):
    """Changes the goals of some sampled transitions (HER); composes with any buffer."""

    def relabel(self, sample: Sample) -> Sample: ...


@runtime_checkable
class RewardBonus(Protocol):
    """An explorer that also shapes rewards at update time (count-based bonus, Eq. 3.2)."""

    def reward_bonus(self, next_achieved_goal: np.ndarray) -> np.ndarray: ...


# --------------------------------------------------------------------------- algorithms


class Algorithm(Stateful, Protocol):
    """The learner: networks, optimisers and the update rule."""

    def policy(self) -> Policy:
        """The deterministic actor's inference copy (refreshed by ``sync_inference``): what
        evaluation and noise-free warm-up use."""
        ...

    # Optional: ``behaviour_policy() -> Policy``, what the explorer gets in training when the
    # algorithm acts stochastically (SAC samples from pi); its ``greedy`` attribute is the
    # deterministic policy, which explorers take for their greedy steps. Without it the
    # trial hands the explorer ``policy()``.

    def update(self, targets: Targets) -> dict[str, Any]:
        """One gradient step; returns statistics (tensors allowed: no ``.item()`` syncs)."""
        ...

    def sync_inference(self) -> None: ...
