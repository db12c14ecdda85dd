"""The run config from its sources, later ones winning: the preset's defaults (per environment
and value set) -> a config file -> ``--set dotted.key=value`` -> explicit flags; then the
settings given where they do not apply are refused (``refuse_inapplicable``)."""

from __future__ import annotations

import copy
from typing import Any

from pydantic import BaseModel, ValidationError

from etgl_cli import registry
from etgl_cli.config.explain import explain
from etgl_cli.config.schema import SECTIONS, RunConfig, ScheduleConfig
from etgl_cli.config.value_sets import chosen_value_set
from etgl_cli.config.values import echoed_value
from etgl_cli.errors import UserError, cut_for_message, did_you_mean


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
        f"'{where}' = {echoed_value(value)} is not a name: give the name as a string, e.g. "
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
        raise UserError(explain(err, "", RunConfig)) from None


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
    value_set = chosen_value_set(preset, preset_name, file_data, set_data, flag_data)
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
        raise UserError(explain(err, "", RunConfig)) from None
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
        return "unset" if value is None else echoed_value(value)

    wanted = " or ".join(shown(v) for v in allowed)
    fix = (
        f"set {section}.{other}={echoed_value(allowed[0])} too"
        if allowed[0] is not None
        else f"drop {section}.{other} (a preset may set it: see --print-config)"
    )
    return (
        f"{section}.{key} applies only when {section}.{other} is {wanted} (here it is "
        f"{shown(now)}), so it would do nothing; remove {section}.{key}, or {fix}."
    )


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
