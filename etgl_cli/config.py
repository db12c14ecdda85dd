"""The run config: one pydantic model, plain data, TOML/JSON-serialisable.

Sources, later ones winning: preset defaults (per environment) -> ``--config FILE`` (TOML or
YAML) -> ``--set dotted.key=value`` -> explicit flags. Every strategy section
(``env``, ``algo``, ``explorer``, ``buffer``, ``returns``) is ``{name = ..., <options>}`` and its
options are validated by the strategy's own ``Config`` model from the registry, so a worker
process can rebuild the whole trial from this config alone.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any, Literal

import tomllib
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from etgl_cli import registry
from etgl_cli.errors import UserError, did_you_mean

# Section of the run config -> registry kind that names its strategies.
SECTIONS: dict[str, str] = {
    "env": "envs",
    "algo": "algorithms",
    "explorer": "explorers",
    "buffer": "buffers",
    "returns": "returns",
    "relabel": "relabellers",
}

DEFAULT_PRESET = "etgl-model"
DEFAULT_ENV = "wallmaze"


class ScheduleConfig(BaseModel):
    """How long to train, when to update and when to evaluate (thesis Algorithms 2-3)."""

    model_config = ConfigDict(extra="forbid")

    frames: int = Field(
        6_000_000, ge=1, description="Training frames (real, stored environment steps)."
    )
    warmup: int = Field(200_000, ge=0, description="Frames collected before the first update.")
    updates_per_episode: int = Field(
        20, ge=0, description="Gradient updates C after each episode (once warm-up is over)."
    )
    update_scale: Literal["episode", "frames"] = Field(
        "episode",
        description="'episode': C updates after every episode (thesis Algorithm 3); 'frames': "
        "C updates per horizon of stored frames, carried over between episodes, so short "
        "episodes (real-time trees, early successes) do not multiply the updates.",
    )
    batch_size: int = Field(128, ge=1, description="Transitions per mini-batch.")
    eval_every: int = Field(100_000, ge=1, description="Evaluate every this many frames.")
    eval_episodes: int = Field(
        10, ge=1, description="Episodes of the deterministic policy per evaluation."
    )


class RunConfig(BaseModel):
    """Everything one trial needs; ``etgl train --print-config`` shows it as TOML."""

    model_config = ConfigDict(extra="forbid")

    preset: str = Field(DEFAULT_PRESET, description="Preset the defaults came from.")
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
    torch_threads: int = Field(1, ge=1, description="Torch threads per process.")
    tensorboard: bool = Field(False, description="Also write TensorBoard event files.")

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
    if not isinstance(name, str) or not name:
        raise UserError(
            f"The [{section}] section needs a 'name' (one of: {', '.join(registry.names(kind))})."
        )
    entry = registry.get(kind, name)
    try:
        typed = entry.config_model.model_validate(data)
    except ValidationError as err:
        raise UserError(_explain(err, f"{section}", entry.config_model)) from None
    return {"name": name, **typed.model_dump(mode="json", exclude_none=True)}


def _owner(model: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel]:
    """The (nested) model that holds the field at ``loc``."""
    for part in loc:
        annotation = model.model_fields.get(str(part))
        sub = getattr(annotation, "annotation", None)
        if not (isinstance(sub, type) and issubclass(sub, BaseModel)):
            break
        model = sub
    return model


def _explain(err: ValidationError, prefix: str, model: type[BaseModel]) -> str:
    """One paragraph for a pydantic error: which key, what was given, what is allowed."""
    parts = []
    for problem in err.errors():
        loc = ".".join(str(p) for p in problem["loc"])
        key = f"{prefix}.{loc}" if prefix else loc
        if problem["type"] == "extra_forbidden":
            field = str(problem["loc"][-1])
            owner, where = (
                _owner(model, problem["loc"][:-1]),
                ".".join(str(p) for p in (prefix, *problem["loc"][:-1]) if p),
            )
            known = sorted(owner.model_fields)
            parts.append(
                f"unknown key '{key}'.{did_you_mean(field, known)} "
                f"Known keys of {where or 'the run config'}: {', '.join(known)}"
            )
        elif problem["type"] == "missing":
            parts.append(f"'{key}' is required")
        else:
            parts.append(f"'{key}' = {problem.get('input')!r}: {problem['msg']}")
    return "Invalid configuration: " + "; ".join(parts) + "."


# --------------------------------------------------------------------------- sources


def load_config_file(path: Path) -> dict[str, Any]:
    """Read a TOML (``.toml``) or YAML (``.yaml``/``.yml``) config file."""
    if not path.is_file():
        raise UserError(f"Config file '{path}' does not exist or is not a file.")
    try:
        text = path.read_text()
    except OSError as err:
        raise UserError(f"Config file '{path}' cannot be read: {err.strerror}.") from None
    try:
        if path.suffix in (".yaml", ".yml"):
            data = yaml.safe_load(text) or {}
        elif path.suffix == ".json":
            data = json.loads(text)
        else:
            data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, yaml.YAMLError, json.JSONDecodeError) as err:
        msg = str(err).splitlines()[0]
        raise UserError(f"Config file '{path}' is not valid {_format(path)}: {msg}.") from None
    if not isinstance(data, dict):
        raise UserError(
            f"Config file '{path}' must hold a table of settings, not {type(data).__name__}."
        )
    return data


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
                f"--set '{item}' is malformed: write dotted.key=value, e.g. "
                "--set explorer.sigma=0.3 or --set schedule.frames=50000."
            )
        set_dotted(out, key, parse_value(raw.strip()))
    return out


def parse_value(raw: str) -> Any:
    """``3`` -> 3, ``0.5`` -> 0.5, ``true`` -> True, ``[1, 2]`` -> [1, 2], else the string."""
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
            raise UserError(f"--set '{key}': '{part}' is a value, not a section.")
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
    unknown = set(file_data) | set(set_data) | set(flag_data)
    unknown -= set(RunConfig.model_fields)
    if unknown:
        key = sorted(unknown)[0]
        raise UserError(
            f"Unknown setting '{key}'.{did_you_mean(key, RunConfig.model_fields)} "
            f"Top-level settings: {', '.join(RunConfig.model_fields)}."
        )
    preset_name = _pick("preset", file_data, set_data, flag_data) or DEFAULT_PRESET
    env_name = _pick("env", file_data, set_data, flag_data) or DEFAULT_ENV
    if not isinstance(preset_name, str) or not isinstance(env_name, str):
        raise UserError("'preset' and 'env' must be names (strings).")
    preset = registry.get("presets", preset_name).obj()
    base = preset.defaults(env_name)
    base["preset"] = preset_name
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
        return RunConfig.model_validate(data)
    except ValidationError as err:
        raise UserError(_explain(err, "", RunConfig)) from None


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
        defaults = preset.strategy_defaults(env_name, section, new["name"])
        source[section] = {**defaults, **new}
    return source


def dump_for_file(config: RunConfig) -> str:
    """The resolved config as TOML, as saved in the run folder (feed it back with --config)."""
    return config.to_toml()
