"""The run config: one pydantic model, plain data, TOML/JSON-serialisable.

Sources, later ones winning: preset defaults (per environment) -> ``--config FILE`` (TOML or
YAML) -> ``--set dotted.key=value`` -> explicit flags. Every strategy section
(``env``, ``algo``, ``explorer``, ``buffer``, ``returns``) is ``{name = ..., <options>}`` and its
options are validated by the strategy's own ``Config`` model from the registry, so a worker
process can rebuild the whole trial from this config alone.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any, Literal

import tomllib
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

from etgl_cli import registry
from etgl_cli.errors import UserError, cut_for_message, did_you_mean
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
        got = "" if name is None else f" (got {_literal(name)})"
        raise UserError(
            f"The {section} section ([{section}] in a config file) needs a 'name'{got}: "
            f"one of {', '.join(registry.names(kind))}."
        )
    entry = registry.get(kind, name)
    try:
        typed = entry.config_model.model_validate(data)
    except ValidationError as err:
        raise UserError(_explain(err, f"{section}", entry.config_model, (kind, name))) from None
    # A Config that does not derive from ConfigModel may take inf or nan; the saved TOML
    # could not hold them (the JSON dump turns them into None, which is then dropped).
    for key, value in _non_finite(data, section):
        raise UserError(
            f"Invalid configuration: '{key}' = {_literal(value)} is not a finite number; "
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


def _owner(model: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel]:
    """The (nested) model that holds the field at ``loc``."""
    for part in loc:
        annotation = model.model_fields.get(str(part))
        sub = getattr(annotation, "annotation", None)
        if not (isinstance(sub, type) and issubclass(sub, BaseModel)):
            break
        model = sub
    return model


# pydantic names the member of a union that failed in the error's location
# (``("cap", "float")``, ``("cap", "literal['none']")``); these are not keys.
_UNION_TAG = re.compile(
    r"^(function-\w+|constrained-\w+|literal\[.*\]|"
    r"(float|int|str|bool|none|list|dict|tuple|set)(\[.*\])?)$"
)


def _key_path(loc: tuple[Any, ...]) -> tuple[Any, ...]:
    return tuple(p for p in loc if not (isinstance(p, str) and _UNION_TAG.match(p)))


def _literal(value: Any) -> str:
    """A value as it is written in TOML (``true``, ``"5"``, ``nan``), for messages; a long
    one is cut, saying how long it was."""
    return cut_for_message(_full_literal(value))


def _full_literal(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_literal(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _range_text(model: type[BaseModel], path: tuple[Any, ...]) -> str:
    """``" > 0 and <= 1"`` from the bounds of the field at ``path``, or ``""``."""
    if not path or not isinstance(path[-1], str):
        return ""
    info = _owner(model, path[:-1]).model_fields.get(path[-1])
    if info is None:
        return ""
    bounds = []
    for item in info.metadata:
        for attr, sign in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            bound = getattr(item, attr, None)
            if bound is not None:
                bounds.append(f"{sign} {bound}")
    return " " + " and ".join(bounds) if bounds else ""


def _type_hint(problem: dict[str, Any]) -> str:
    """Why a strict type check refused a value a user may expect to pass."""
    value = problem.get("input")
    if problem["type"] in ("int_type", "float_type", "int_from_float"):
        if isinstance(value, bool):
            return " (true and false are not numbers)"
        if isinstance(value, str) and _is_number(value):
            return " (write numbers without quotes)"
        if isinstance(value, float) and problem["type"] != "float_type":
            example = f", e.g. {int(value)}" if value.is_integer() and abs(value) < 1e18 else ""
            return f" (a whole number is written without a decimal point{example})"
    return ""


# The flag of ``etgl train`` that switches a section's strategy (others: --set NAME.name=).
_SECTION_FLAGS = {
    "algo": "--algo",
    "env": "--env",
    "explorer": "--explore",
    "buffer": "--buffer",
    "returns": "--returns",
}


def _strategies_with(strategy: tuple[str, str] | None, field: str) -> list[str]:
    """The other registered strategies of ``strategy``'s kind that have option ``field``."""
    if strategy is None:
        return []
    kind, name = strategy
    found = []
    for other in registry.names(kind):
        if other == name:
            continue
        try:
            fields = registry.get(kind, other).config_model.model_fields
        except UserError:  # a plugin that cannot load here has nothing to say
            continue
        if field in fields:
            found.append(other)
    return found


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _unknown_key_text(
    key: str,
    path: tuple[Any, ...],
    prefix: str,
    model: type[BaseModel],
    strategy: tuple[str, str] | None,
) -> str:
    """An unknown key: the keys its table knows, or the strategies of that kind that take it."""
    field = str(path[-1])
    owner, where = _owner(model, path[:-1]), ".".join(str(p) for p in (prefix, *path[:-1]) if p)
    where = cut_for_message(where)
    known = sorted(owner.model_fields)
    others = _strategies_with(strategy, field) if len(path) == 1 else []
    if strategy and others:
        flag = _SECTION_FLAGS.get(prefix, f"--set {prefix}.name=")
        flag += "" if flag.endswith("=") else " "
        return (
            f"'{key}' is an option of {', '.join(others)}, not {strategy[1]} (to use "
            f"it: {flag}{others[0]}). "
            + (
                f"Known keys of {where} ({strategy[1]}): {', '.join(known)}"
                if known
                else f"{where} ({strategy[1]}) takes no options"
            )
        )
    return (
        f"unknown key '{key}'.{did_you_mean(field, known)} "
        f"Known keys of {where or 'the run config'}: {', '.join(known)}"
    )


def _explain(
    err: ValidationError,
    prefix: str,
    model: type[BaseModel],
    strategy: tuple[str, str] | None = None,
) -> str:
    """One paragraph for a pydantic error: which key, what was given, what is allowed.

    ``strategy`` (kind, name) is the strategy whose options failed: an unknown key that is
    an option of another strategy of that kind says so.
    """
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for problem in err.errors():
        groups.setdefault(_key_path(problem["loc"]), []).append(problem)
    parts = []
    for path, problems in groups.items():
        key = prefix
        for part in path:  # algo.hidden[0]
            key = f"{key}[{part}]" if isinstance(part, int) else f"{key}.{part}" if key else part
        key = cut_for_message(key)
        first = problems[0]
        value = first.get("input")
        if first["type"] == "extra_forbidden":
            parts.append(_unknown_key_text(key, path, prefix, model, strategy))
        elif first["type"] == "missing":
            parts.append(f"'{key}' is required")
        elif any(p["type"] == "finite_number" for p in problems):
            what = "not a number" if math.isnan(value) else "not a finite number"
            parts.append(
                f"'{key}' = {_literal(value)} is {what}; give a finite number"
                f"{_range_text(model, path)}"
            )
        else:
            messages = list(dict.fromkeys(p["msg"] for p in problems))
            text = messages[0] + "".join(
                " or " + m.removeprefix("Input should be ") for m in messages[1:]
            )
            parts.append(f"'{key}' = {_literal(value)}: {text}{_type_hint(first)}")
    return "Invalid configuration: " + "; ".join(parts) + "."


# --------------------------------------------------------------------------- sources


def load_config_file(path: Path, what: str = "Config file") -> dict[str, Any]:
    """Read a TOML (``.toml``), YAML (``.yaml``/``.yml``) or JSON file of settings; ``what``
    names it in messages (a variants file is not a config file)."""
    if not path.exists():
        raise UserError(f"{what} '{path}' does not exist.")
    if not path.is_file():
        kind = "a folder" if path.is_dir() else "not a regular file (a device, pipe or socket)"
        raise UserError(f"{what} '{path}' is {kind}; give a TOML, YAML or JSON file.")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise UserError(f"{what} '{path}' cannot be read: {err.strerror}.") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise UserError(
            f"{what} '{path}' is not UTF-8 text (byte {err.start} is {raw[err.start]:#04x}); "
            f"give a {_format(path)} file saved as UTF-8, such as a run folder's config.toml."
        ) from None
    try:
        if path.suffix in (".yaml", ".yml"):
            data = yaml.load(text, Loader=_YamlLoader) or {}  # a SafeLoader
        elif path.suffix == ".json":
            data = json.loads(text, object_pairs_hook=_json_object)
        else:
            data = tomllib.loads(text)  # TOML refuses a duplicate key itself
    except (tomllib.TOMLDecodeError, yaml.YAMLError, json.JSONDecodeError, DuplicateKey) as err:
        msg = str(err).splitlines()[0]
        raise UserError(f"{what} '{path}' is not valid {_format(path)}: {msg}.") from None
    if not isinstance(data, dict):
        raise UserError(
            f"{what} '{path}' must hold a table of settings, not {type(data).__name__}."
        )
    return data


class DuplicateKey(ValueError):
    """A key given twice in one table: the last would win silently, so it is refused."""


def _json_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise DuplicateKey(f"the key '{key}' is given twice in one object")
        out[key] = value
    return out


class _YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading ``1e-4`` as a float (YAML 1.2) rather than a string,
    and refusing a key given twice in one mapping (PyYAML keeps the last silently).

    YAML 1.1, which PyYAML follows, needs a dot in a float (``1.0e-4``); a string would now
    be refused where a number is meant, since config types are strict. Merge keys
    (``<<: *defaults``) work as in YAML 1.1: a key of the mapping itself wins over a merged one.
    """

    def construct_mapping(self, node: Any, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # merged by SafeLoader below (its keys may repeat this mapping's)
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise DuplicateKey(
                    f"the key '{key}' is given twice in one mapping "
                    f"(line {key_node.start_mark.line + 1})"
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?"
        r"|[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)"
        r"|\.[0-9_]+(?:[eE][-+]?[0-9]+)?"
        r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
    ),
    list("-+0123456789."),
)


def _format(path: Path) -> str:
    return {".yaml": "YAML", ".yml": "YAML", ".json": "JSON"}.get(path.suffix, "TOML")


def parse_set(assignments: list[str]) -> dict[str, Any]:
    """``["explorer.sigma=0.3", "seed=2"]`` -> nested dict; values parse as TOML literals."""
    out: dict[str, Any] = {}
    for item in assignments:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise UserError(
                f"--set '{cut_for_message(item)}' is malformed: write dotted.key=value, e.g. "
                "--set explorer.sigma=0.3 or --set schedule.frames=50000."
            )
        set_dotted(out, key, parse_value(raw.strip()))
    return out


# ``1e5``, ``2E+6``: digits and a non-negative exponent, no decimal point: a whole number.
_WHOLE_EXPONENT = re.compile(r"^[+-]?[0-9][0-9_]*[eE]\+?([0-9]+)$")


def parse_value(raw: str) -> Any:
    """``3`` -> 3, ``0.5`` -> 0.5, ``true`` -> True, ``[1, 2]`` -> [1, 2], else the string.
    ``1e5`` is the whole number 100000 (TOML reads it as a float, which a count refuses); a
    number field takes it either way."""
    whole = _WHOLE_EXPONENT.match(raw)
    if whole and int(whole.group(1)) <= 308:  # past 1e308 it is inf, refused as not finite
        from decimal import Decimal

        return int(Decimal(raw.replace("_", "")))
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def set_dotted(target: dict[str, Any], key: str, value: Any) -> None:
    *parents, leaf = key.split(".")
    node = target
    for part in parents:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise UserError(
                f"--set '{cut_for_message(key)}': '{cut_for_message(part)}' is a value, not a "
                "section."
            )
        node = child
    node[leaf] = value


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Deep merge; a strategy section whose ``name`` changes drops the old options."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        old = out.get(key)
        if isinstance(value, dict) and isinstance(old, dict):
            if key in SECTIONS and "name" in value and value["name"] != old.get("name"):
                out[key] = copy.deepcopy(value)
            else:
                out[key] = merge(old, value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _pick(name: str, *sources: dict[str, Any]) -> Any:
    """The last source that sets top-level key or section ``name`` (sections: their name)."""
    found = None
    for source in sources:
        value = source.get(name)
        if isinstance(value, dict):
            value = value.get("name")
        if value is not None:
            found = value
    return found


def _check_name(source: dict[str, Any], key: str, kind: str) -> None:
    """``preset`` and the env's ``name`` must be non-empty strings; say which value is not."""
    value = source.get(key)
    where = key
    if isinstance(value, dict):
        value, where = value.get("name"), f"{key}.name"
    if value is None or (isinstance(value, str) and value.strip()):
        return
    if key == "env":
        env = registry.default("env")
        example = f'--env {env}, or name = "{env}" under [env] in a config file'
    else:
        default = registry.default("preset")
        example = f'--preset {default}, or preset = "{default}" in a config file'
    raise UserError(
        f"'{where}' = {_literal(value)} is not a name: give the name as a string, e.g. "
        f"{example} (one of: {', '.join(registry.names(kind))})."
    )


def _refuse_unknown_top_level(keys: set[str]) -> None:
    """A top-level key that is no setting, with a hint where it is a dotted key of YAML/JSON."""
    unknown = keys - set(RunConfig.model_fields)
    if unknown:
        key = sorted(unknown)[0]
        section, dot, rest = key.partition(".")
        shown, rest = cut_for_message(key), cut_for_message(rest)
        if dot and section in RunConfig.model_fields:  # YAML and JSON keys do not nest by dots
            raise UserError(
                f"Unknown setting '{shown}': in a YAML or JSON file a dotted key is one name, "
                f"not a path; nest it instead ({section}: then {rest}: on the next line, "
                f'indented; in JSON {{"{section}": {{"{rest}": ...}}}}). TOML and --set read dots '
                "as paths."
            )
        raise UserError(
            f"Unknown setting '{shown}'.{did_you_mean(key, RunConfig.model_fields)} "
            f"Top-level settings: {', '.join(RunConfig.model_fields)}."
        )


def validate_config(data: dict[str, Any]) -> RunConfig:
    """A whole config (a run folder's config.toml) as a ``RunConfig``, or ``UserError`` in
    one paragraph (an unknown table, a bad value), as for a config built from flags."""
    _refuse_unknown_top_level(set(data))
    try:
        return RunConfig.model_validate(data)
    except ValidationError as err:
        raise UserError(_explain(err, "", RunConfig)) from None


def resolve(
    *,
    file_data: dict[str, Any] | None = None,
    set_data: dict[str, Any] | None = None,
    flag_data: dict[str, Any] | None = None,
) -> RunConfig:
    """Build the run config from its sources (preset -> file -> --set -> flags)."""
    file_data = file_data or {}
    set_data = set_data or {}
    flag_data = flag_data or {}
    _refuse_unknown_top_level(set(file_data) | set(set_data) | set(flag_data))
    # ``env = "umaze"`` (or ``--set explorer=gaussian``) names a section's strategy.
    file_data, set_data, flag_data = (
        {k: {"name": v} if k in SECTIONS and isinstance(v, str) else v for k, v in src.items()}
        for src in (file_data, set_data, flag_data)
    )
    for source in (file_data, set_data, flag_data):
        _check_name(source, "preset", "presets")
        _check_name(source, "env", "envs")
    preset_name = _pick("preset", file_data, set_data, flag_data) or registry.default("preset")
    env_name = _pick("env", file_data, set_data, flag_data) or registry.default("env")
    preset = registry.get("presets", preset_name).obj()
    value_set = _value_set(preset, preset_name, file_data, set_data, flag_data)
    base = preset.defaults(env_name, value_set) if value_set else preset.defaults(env_name)
    base["preset"] = preset_name
    base["preset_values"] = value_set
    base.setdefault("env", {})
    base["env"] = {"name": env_name, **{k: v for k, v in base["env"].items() if k != "name"}}
    data = base
    # A strategy named by a flag (--explore, --buffer, --returns) switches its section first,
    # so that file or --set options for that section apply to the new strategy instead of
    # being dropped when the flag switches it after them
    # (``--explore et-greedy --set explorer.model=buffer``).
    switches = {k: v for k, v in flag_data.items() if k in SECTIONS and set(v) == {"name"}}
    data = merge(data, _with_strategy_defaults(preset, env_name, data, switches))
    for source in (file_data, set_data, flag_data):
        data = merge(data, _with_strategy_defaults(preset, env_name, data, source))
    try:
        config = RunConfig.model_validate(data)
    except ValidationError as err:
        raise UserError(_explain(err, "", RunConfig)) from None
    extra = (value_set,) if value_set else ()

    def preset_section(section: str, name: str | None) -> dict[str, Any]:
        if section not in SECTIONS:
            return dict(base.get(section) or {})
        if base.get(section, {}).get("name") == name:
            return dict(base[section])
        return dict(preset.strategy_defaults(env_name, section, name, *extra))

    refuse_inapplicable(config, (file_data, set_data, flag_data), preset_section)
    return config


def refuse_inapplicable(
    config: RunConfig,
    sources: tuple[dict[str, Any], ...],
    preset_section: Any = None,
) -> None:
    """Exit 2 for a setting the user gave (file, --set, flags) whose field says it does not
    apply to the config's other values (``applies_when``). A value equal to the preset's own
    (``preset_section(section, name)``; else the field's default) changes nothing and passes,
    so a run's saved config.toml can be fed back whole."""
    given: dict[str, set[str]] = {}
    for source in sources:
        for section, body in source.items():
            if isinstance(body, dict):
                given.setdefault(section, set()).update(body)
    for section in sorted(given):
        if section == "schedule":
            model: type[BaseModel] = ScheduleConfig
            values = config.schedule.model_dump()
        elif section in SECTIONS:
            values = dict(getattr(config, section))
            model = registry.get(SECTIONS[section], values["name"]).config_model
        else:
            continue
        preset = preset_section(section, values.get("name")) if preset_section else {}
        for key in sorted(given[section]):
            field = model.model_fields.get(key)
            extra = field.json_schema_extra if field is not None else None
            conditions = extra.get("applies_when") if isinstance(extra, dict) else None
            if not conditions or values.get(key) == preset.get(key, field.default):
                continue
            for other, allowed in conditions.items():
                if values.get(other) not in allowed:
                    raise UserError(_inapplicable(section, key, other, allowed, values.get(other)))


def _inapplicable(section: str, key: str, other: str, allowed: list[Any], now: Any) -> str:
    def shown(value: Any) -> str:
        return "unset" if value is None else _literal(value)

    wanted = " or ".join(shown(v) for v in allowed)
    fix = (
        f"set {section}.{other}={_literal(allowed[0])} too"
        if allowed[0] is not None
        else f"drop {section}.{other} (a preset may set it: see --print-config)"
    )
    return (
        f"{section}.{key} applies only when {section}.{other} is {wanted} (here it is "
        f"{shown(now)}), so it would do nothing; remove {section}.{key}, or {fix}."
    )


def parse_track(text: str, resuming: bool = False) -> list[str]:
    """``--track wandb,mlflow,tensorboard`` -> the names, each known, none twice. No name at
    all (``--track ""``) means untracked: refused on a new run (leave --track out), taken by
    ``--resume`` (continue without the run's trackers)."""
    known = ("tensorboard", "wandb", "mlflow")
    names = [part.strip().lower() for part in text.split(",") if part.strip()]
    if not names and not resuming:
        raise UserError(
            f"--track '{cut_for_message(text)}' names no tracker; leave --track out to train "
            "without one, or name them (e.g. --track wandb,mlflow). With --resume, --track '' "
            "continues a tracked run without its trackers."
        )
    for name in names:
        if name not in known:
            raise UserError(
                f"--track '{cut_for_message(text)}': '{cut_for_message(name)}' is not a "
                f"tracker; use any of {', '.join(known)}, "
                "comma-separated (e.g. --track wandb,mlflow)."
            )
    return list(dict.fromkeys(names))


def build_config(
    *,
    env: str | None = None,
    explore: str | None = None,
    buffer: str | None = None,
    returns: str | None = None,
    algo: str | None = None,
    preset: str | None = None,
    frames: int | None = None,
    seed: int | None = None,
    eval_every: int | None = None,
    checkpoint_every: int | None = None,
    tensorboard: bool = False,
    sets: list[str] | None = None,
    config_file: Path | None = None,
    track: str | None = None,
) -> RunConfig:
    """The run config from ``etgl train``'s flags: preset, file, ``--set`` and the flags, in
    that order (the flags win)."""
    file_data = load_config_file(config_file) if config_file else {}
    set_data = parse_set(sets or [])
    flags: dict[str, Any] = {}
    for section, name in (
        ("env", env),
        ("explorer", explore),
        ("buffer", buffer),
        ("returns", returns),
        ("algo", algo),
    ):
        if name is not None:
            flags[section] = {"name": name}
    if preset is not None:
        flags["preset"] = preset
    if seed is not None:
        flags["seed"] = seed
    if tensorboard:
        flags["tensorboard"] = True
    if track is not None:
        names = parse_track(track)
        flags["tensorboard"] = flags.get("tensorboard", False) or "tensorboard" in names
        flags["track"] = [n for n in names if n != "tensorboard"]
    schedule = {
        k: v
        for k, v in (
            ("frames", frames),
            ("eval_every", eval_every),
            ("checkpoint_every", checkpoint_every),
        )
        if v is not None
    }
    if schedule:
        flags["schedule"] = schedule
    return resolve(file_data=file_data, set_data=set_data, flag_data=flags)


def preset_value_sets(preset: Any) -> tuple[str, ...]:
    """A preset's value sets (``preset_values``), the first its default; () for none."""
    return tuple(getattr(preset, "value_sets", ()))


def _value_set(preset: Any, preset_name: str, *sources: dict[str, Any]) -> str | None:
    """The preset value set a config asks for (``preset_values``), else the preset's first;
    ``None`` for a preset that has no value sets."""
    offered = preset_value_sets(preset)
    asked = None
    for source in sources:
        if source.get("preset_values") is not None:
            asked = source["preset_values"]
    if asked is None:
        return offered[0] if offered else None
    if not isinstance(asked, str) or asked not in offered:
        sets = f"one of: {', '.join(offered)}" if offered else "it has none"
        raise UserError(
            f"preset_values = {_literal(asked)} is not a value set of preset '{preset_name}' "
            f"({sets}). 'fidelity' reproduces the thesis's figures; 'thesis-text' is Tables "
            "5.1-5.3 as printed (e.g. --set preset_values=thesis-text)."
        )
    return asked


def _with_strategy_defaults(
    preset: Any, env_name: str, current: dict[str, Any], source: dict[str, Any]
) -> dict[str, Any]:
    """When a source switches a strategy, start from the preset's values for that strategy.

    So ``--preset etgl-model --env umaze --explore ez-greedy`` gets ez-greedy's U-maze
    settings from the preset, not its generic defaults.
    """
    source = copy.deepcopy(source)
    for section in SECTIONS:
        new = source.get(section)
        if not isinstance(new, dict) or "name" not in new:
            continue
        if new["name"] == current.get(section, {}).get("name"):
            continue
        value_set = current.get("preset_values")
        extra = (value_set,) if value_set else ()
        defaults = preset.strategy_defaults(env_name, section, new["name"], *extra)
        source[section] = {**defaults, **new}
    return source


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
    raise UserError(
        f"{what} is {schedule.frames:,} frames long but "
        f"{'; and '.join(text for text, _ in problems)}. To fix it, {first_fix}train longer "
        f"(--frames {longer} or more), or fit the schedule to the run "
        f"({' '.join(fix for _, fix in problems)}: a tenth of it)."
    )
