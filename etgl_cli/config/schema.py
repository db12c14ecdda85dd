"""The run config's schema: one pydantic model, plain data, TOML/JSON-serialisable.

Every strategy section (``env``, ``algo``, ``explorer``, ``buffer``, ``returns``, ``relabel``)
is ``{name = ..., <options>}`` and its options are validated by the strategy's own ``Config``
model from the registry, so a worker process can rebuild the whole trial from this config
alone. Also here: the limits a config is held to, and whether a schedule fits its frames.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

from etgl_cli import registry
from etgl_cli.config.explain import explain
from etgl_cli.config.values import echoed_value
from etgl_cli.errors import UserError
from etgl_cli.numerics import NUMERICS_TEXT, NumericsName

# Section of the run config -> registry kind that names its strategies.
SECTIONS: dict[str, str] = {
    "env": "envs",
    "algo": "algorithms",
    "explorer": "explorers",
    "buffer": "buffers",
    "returns": "returns",
    "relabel": "relabellers",
}

MAX_BATCH_SIZE = 65_536
MAX_UPDATES_PER_EPISODE = 100_000
"""C: 5,000 times the thesis's 20 (400 times the authors' Meta-World 250); minutes of updates
per episode on a CPU."""
MAX_PHASE_TRANSITIONS = 2**25
"""Transitions an update phase draws at once (C x batch_size, ~33.5M, ~0.5 GiB of indices and
goals): 100,000 updates of 256, or the authors' 250 of 512 some 260 times over."""
MAX_EVAL_EPISODES = 10_000
"""Episodes per evaluation: 1,000 times the thesis's 10."""
MAX_LAYER_WIDTH = 4096
MAX_HIDDEN_LAYERS = 8
MAX_TORCH_THREADS = 256  # a fixed cap, not this machine's cores: a run resumes elsewhere
MAX_HIDDEN_WEIGHTS = 2 * MAX_LAYER_WIDTH * MAX_LAYER_WIDTH
"""Weights between hidden layers: two 4096 x 4096 layers, about 1.5 GB once the networks,
their target copies, gradients and Adam's moments are counted (~11 floats a weight)."""


def applies_when(**conditions: tuple[Any, ...]) -> dict[str, Any]:
    """A field's ``json_schema_extra``: the field applies only while each named field of the
    same config holds one of the given values (``applies_when(model=("buffer",))``). A
    setting given by the user where it does not apply is refused (``refuse_inapplicable``),
    never ignored; a preset may carry it for every mode."""
    return {"applies_when": {field: list(values) for field, values in conditions.items()}}


class ConfigModel(BaseModel):
    """Base of every config model: unknown keys, loose types and non-finite numbers are errors.

    ``strict``: a bool is not a number and ``"5"`` is not 5 (``--set schedule.frames=true``
    must not train one frame); a float field still takes an int. ``allow_inf_nan=False``:
    inf and nan are refused where a number is meant (TOML has no null, and a non-finite
    setting would not survive the saved config.toml). A tuple field read from TOML (a list)
    needs ``Field(strict=False)``; its items stay strict. Strategies' ``Config`` models
    derive from it too (``from etgl_cli.config import ConfigModel``).
    """

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


def _hidden_weights_fit(sizes: list[int]) -> list[int]:
    weights = sum(a * b for a, b in itertools.pairwise(sizes))
    if weights > MAX_HIDDEN_WEIGHTS:
        raise ValueError(
            f"{weights:,} weights between hidden layers, more than {MAX_HIDDEN_WEIGHTS:,} "
            f"(two {MAX_LAYER_WIDTH} x {MAX_LAYER_WIDTH} layers); use fewer or narrower layers"
        )
    return sizes


LayerSizes = Annotated[
    list[Annotated[int, Field(ge=1, le=MAX_LAYER_WIDTH)]],
    Field(min_length=1, max_length=MAX_HIDDEN_LAYERS),
    AfterValidator(_hidden_weights_fit),
]
"""Hidden layer sizes of a network: 1 to 8 layers of 1 to 4096 units, at most
``MAX_HIDDEN_WEIGHTS`` weights between them (so a typo cannot ask for 40 GB of weights)."""
LAYER_SIZES_TEXT = (
    f"Hidden layer sizes: 1 to {MAX_HIDDEN_LAYERS} layers of 1 to {MAX_LAYER_WIDTH} units, "
    f"at most {MAX_HIDDEN_WEIGHTS:,} weights between hidden layers."
)


class CoverageConfig(ConfigModel):
    """How coverage is read from a run's visit grid (thesis 5.3; etgl_cli/coverage.py)."""

    threshold: int | None = Field(
        None,
        ge=1,
        description="Visits K for a cell to count as visited; unset: the env's own "
        "coverage_threshold (the built-in envs declare Table 5.5's) or 200.",
    )
    scale_threshold: bool = Field(
        False,
        description="Use K x frames / 1e6 (frames: the run's frame budget), so a reduced run "
        "reads coverage on the scale of Table 5.6's 1M frames.",
    )


class ScheduleConfig(ConfigModel):
    """How long to train, when to update and when to evaluate (thesis Algorithms 2-3)."""

    frames: int = Field(
        6_000_000, ge=1, description="Training frames (real, stored environment steps)."
    )
    warmup: int = Field(200_000, ge=0, description="Frames collected before the first update.")
    updates_per_episode: int = Field(
        20,
        ge=0,
        le=MAX_UPDATES_PER_EPISODE,
        description="Gradient updates C after each episode (once warm-up is over; not with "
        f"update_every); at most {MAX_UPDATES_PER_EPISODE:,}, and C x batch_size at most "
        f"{MAX_PHASE_TRANSITIONS:,} (an update phase draws its batches at once).",
        json_schema_extra=applies_when(update_every=(None,)),
    )
    update_scale: Literal["episode", "frames"] = Field(
        "episode",
        description="'episode': C updates after every episode (thesis Algorithm 3); 'frames': "
        "C updates per horizon of stored frames, carried over between episodes, so short "
        "episodes (real-time trees, early successes) do not multiply the updates (not with "
        "update_every).",
        json_schema_extra=applies_when(update_every=(None,)),
    )
    update_every: int | None = Field(
        None,
        ge=1,
        description="When set: one update per this many stored frames (SAC's 'every 12 steps', "
        "Table 5.1), run after each episode and carried over between episodes, in place of "
        "updates_per_episode. Unset: updates_per_episode decides.",
    )
    warmup_acting: Literal["explorer", "actor"] = Field(
        "explorer",
        description="Who acts during warm-up: 'explorer' (the configured explorer, as the "
        "thesis text reads) or 'actor' (the untrained actor without noise, as the authors' "
        "code does).",
    )
    batch_size: int = Field(
        128,
        ge=1,
        le=MAX_BATCH_SIZE,
        description=f"Transitions per mini-batch (at most {MAX_BATCH_SIZE:,}: one update of a "
        "larger batch takes seconds on a CPU, and longest-return windows hold batch x horizon "
        "steps); every buffer storage must hold at least this many.",
    )
    eval_every: int = Field(100_000, ge=1, description="Evaluate every this many frames.")
    checkpoint_every: int = Field(
        250_000,
        ge=1,
        description="Write checkpoint.pt every this many frames (at the next episode "
        "boundary), and always at the end; a run resumes from its last checkpoint.",
    )
    eval_episodes: int = Field(
        10,
        ge=1,
        le=MAX_EVAL_EPISODES,
        description="Episodes of the deterministic policy per evaluation (at most "
        f"{MAX_EVAL_EPISODES:,}; `etgl evaluate` runs more, after training).",
    )
    eval_actor: Literal["online", "target"] = Field(
        "online",
        description="Which actor evaluations run: online (the thesis) or target, the "
        "Polyak-averaged copy (DDPG, TD3), which does not follow the online actor's swings "
        "from one update phase to the next. Training acts with the online actor either way.",
    )
    video_every: int | None = Field(
        None,
        ge=1,
        description="Record one greedy episode into videos/ at the first evaluation at or "
        "after every this many frames (off when unset); on a fresh env, so no number changes.",
    )
    video_format: Literal["gif", "mp4"] = Field(
        "gif", description="Format of those videos (mp4 needs the 'video' extra)."
    )

    @model_validator(mode="after")
    def _bound_update_phase(self) -> ScheduleConfig:
        drawn = self.updates_per_episode * self.batch_size
        if self.update_every is None and drawn > MAX_PHASE_TRANSITIONS:
            raise UserError(
                f"schedule.updates_per_episode = {self.updates_per_episode:,} updates of "
                f"schedule.batch_size = {self.batch_size:,} draw {drawn:,} transitions per "
                f"update phase, all at once; etgl takes at most {MAX_PHASE_TRANSITIONS:,} "
                "(some 0.5 GiB of sampled indices and goals beside the buffer). Lower one of "
                "them."
            )
        return self


class RunConfig(ConfigModel):
    """Everything one trial needs; ``etgl train --print-config`` shows it as TOML."""

    preset: str = Field(
        default_factory=lambda: registry.default("preset"),
        description="Preset the defaults came from.",
    )
    preset_values: str | None = Field(
        None,
        description="Which of the preset's value sets filled what the config does not set "
        "(default: the preset's first); each preset lists its own and the rows they change "
        "(`etgl strategies presets`).",
    )
    seed: int = Field(0, ge=0, description="Run seed; every component's stream derives from it.")
    gamma: float = Field(0.99, gt=0.0, le=1.0, description="Discount factor.")
    env: dict[str, Any] = Field(description="Environment: name and its options.")
    algo: dict[str, Any] = Field(description="Base algorithm: name and its options.")
    explorer: dict[str, Any] = Field(description="Explorer: name and its options.")
    buffer: dict[str, Any] = Field(description="Replay buffer: name and its options.")
    returns: dict[str, Any] = Field(description="Return estimator: name and its options.")
    relabel: dict[str, Any] = Field(
        default_factory=lambda: {"name": "none"},
        description="Goal relabelling of sampled transitions (HER): name and its options.",
    )
    schedule: ScheduleConfig = Field(default_factory=ScheduleConfig)
    coverage: CoverageConfig = Field(
        default_factory=CoverageConfig,
        description="Coverage (thesis 5.3): visits K per cell, optionally scaled by frames.",
    )
    torch_threads: int = Field(
        1,
        ge=1,
        le=MAX_TORCH_THREADS,
        description=f"Torch threads per process (at most {MAX_TORCH_THREADS}: past a few, "
        "more threads only slow the small networks down; a sweep runs one per trial).",
    )
    numerics: NumericsName = Field("native", description=NUMERICS_TEXT)
    tensorboard: bool = Field(False, description="Also write TensorBoard event files.")
    track: list[Literal["wandb", "mlflow"]] = Field(
        default_factory=list,
        description="Experiment trackers that also get the run's config and curves: wandb "
        "(offline unless WANDB_MODE or an API key says otherwise), mlflow (a file store in the "
        "run folder unless MLFLOW_TRACKING_URI names a server).",
    )

    @model_validator(mode="after")
    def _validate_sections(self) -> RunConfig:
        for section, kind in SECTIONS.items():
            setattr(self, section, validate_section(section, kind, getattr(self, section)))
        return self

    def options(self, section: str) -> BaseModel:
        """The typed config of one strategy section."""
        data = dict(getattr(self, section))
        entry = registry.get(SECTIONS[section], data.pop("name"))
        return entry.config_model.model_validate(data)

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.model_dump(mode="json", exclude_none=True))


def validate_section(section: str, kind: str, data: dict[str, Any]) -> dict[str, Any]:
    """Check a section's options against its strategy's ``Config``; return them normalised."""
    data = dict(data)
    name = data.pop("name", None)
    if not isinstance(name, str) or not name.strip():
        got = "" if name is None else f" (got {echoed_value(name)})"
        raise UserError(
            f"The {section} section ([{section}] in a config file) needs a 'name'{got}: "
            f"one of {', '.join(registry.names(kind))}."
        )
    entry = registry.get(kind, name)
    try:
        typed = entry.config_model.model_validate(data)
    except ValidationError as err:
        raise UserError(explain(err, f"{section}", entry.config_model, (kind, name))) from None
    # A Config that does not derive from ConfigModel may take inf or nan; the saved TOML
    # could not hold them (the JSON dump turns them into None, which is then dropped).
    for key, value in _non_finite(data, section):
        raise UserError(
            f"Invalid configuration: '{key}' = {echoed_value(value)} is not a finite number; "
            "etgl settings are finite numbers (config.toml could not hold it)."
        )
    return {"name": name, **typed.model_dump(mode="json", exclude_none=True)}


def _non_finite(value: Any, key: str) -> Iterator[tuple[str, float]]:
    """Every inf or nan inside ``value`` (nested tables and lists), with its dotted key."""
    if isinstance(value, float) and not math.isfinite(value):
        yield key, value
    elif isinstance(value, dict):
        for name, item in value.items():
            yield from _non_finite(item, f"{key}.{name}" if key else str(name))
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            yield from _non_finite(item, f"{key}[{i}]")


def dump_for_file(config: RunConfig) -> str:
    """The resolved config as TOML, as saved in the run folder (feed it back with --config)."""
    return config.to_toml()


def schedule_misfits(schedule: ScheduleConfig) -> list[tuple[str, str]]:
    """What in a schedule does not fit its frames, each as (what happens, the setting that
    fits it); empty when it fits. A warm-up as long as the run while updates are asked for
    trains nothing (``updates_per_episode = 0``, as coverage runs set, asks for none); an
    evaluation interval longer than the run leaves only the closing evaluation."""
    frames, tenth = schedule.frames, max(1, schedule.frames // 10)
    problems = []
    updates = schedule.update_every is not None or schedule.updates_per_episode > 0
    if updates and schedule.warmup >= frames:
        problems.append(
            (
                f"its warm-up (schedule.warmup = {schedule.warmup:,} frames) is not shorter "
                "than the run, so it would make no update and train nothing",
                f"--set schedule.warmup={tenth}",
            )
        )
    if schedule.eval_every > frames:
        problems.append(
            (
                f"its evaluation interval (schedule.eval_every = {schedule.eval_every:,}) is "
                "longer than the run, so it would evaluate only once, at its end",
                f"--set schedule.eval_every={tenth}",
            )
        )
    return problems


class ScheduleMisfit(UserError):
    """A schedule too long for its frames (``refuse_misfit_schedule``), its ``schedule`` kept
    so that a command can refuse it again with a fix of its own first (train's --quick)."""

    def __init__(self, message: str, schedule: ScheduleConfig) -> None:
        super().__init__(message)
        self.schedule = schedule


def refuse_misfit_schedule(
    schedule: ScheduleConfig, what: str = "The run", first_fix: str = ""
) -> None:
    """Exit 2 with one paragraph when ``schedule_misfits`` finds anything: the numbers, and the
    flags that fix it (``first_fix``, e.g. a sweep's --quick, offered before the others)."""
    problems = schedule_misfits(schedule)
    if not problems:
        return
    longer = 2 * max(
        schedule.eval_every if "eval_every" in fix else schedule.warmup for _, fix in problems
    )
    raise ScheduleMisfit(
        f"{what} is {schedule.frames:,} frames long but "
        f"{'; and '.join(text for text, _ in problems)}. To fix it, {first_fix}train longer "
        f"(--frames {longer} or more), or fit the schedule to the run "
        f"({' '.join(fix for _, fix in problems)}: a tenth of it).",
        schedule,
    )
