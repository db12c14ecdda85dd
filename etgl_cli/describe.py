"""What ``etgl strategies`` shows: every registered strategy, one kind, or one strategy in full.

``etgl strategies`` lists every kind (name, description, each option with its default and what
it means); ``etgl strategies KIND`` (``explorers``, ``explorer``, ``buffer``, ``algo`` ...)
shows every strategy of that kind in full; ``etgl strategies NAME`` shows one strategy (every
name it is registered under, when two kinds share it: ``ddpg`` is an algorithm and a preset).
In full means each option's type, default, range or choices, description, and the value the
preset gives it on each registered environment. Those values come from the preset through the
registry (``preset.strategy_defaults(env, section, name)``, or ``preset.defaults(env)`` for a
preset itself), never from a plugin module imported by name, so a third-party preset or env
shows up exactly like the built-ins.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo
from rich.console import Console, Group
from rich.table import Table
from rich.text import Text

from etgl_cli import registry
from etgl_cli.config import SECTIONS, flatten, preset_value_sets, toml_value
from etgl_cli.errors import UserError, did_you_mean

KIND_OF_SECTION: dict[str, str] = dict(SECTIONS)
SECTION_OF_KIND: dict[str, str] = {kind: section for section, kind in SECTIONS.items()}

# Words a user may type for a kind: the registry's kind, its singular, the config section.
KIND_ALIASES: dict[str, str] = {
    **{kind: kind for kind in registry.KINDS},
    **KIND_OF_SECTION,
    "environment": "envs",
    "environments": "envs",
    "algorithm": "algorithms",
    "explorer": "explorers",
    "buffer": "buffers",
    "return": "returns",
    "relabeller": "relabellers",
    "density": "densities",
    "preset": "presets",
}

_BOUNDS = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))


@dataclass(frozen=True)
class FieldFacts:
    """One option of a strategy's ``Config``, as text."""

    name: str
    type: str
    default: str
    range: str
    description: str
    presets: list[tuple[list[str], str]]  # (environments, value) groups; empty: none set
    # The preset's other value sets (``preset_values``), where they give other values.
    other_sets: list[tuple[str, list[tuple[list[str], str]]]]


# --------------------------------------------------------------------------- fields


def value_text(value: Any) -> str:
    """A value as written in a config file (``toml_value``); ``unset`` for None."""
    return "unset" if value is None else toml_value(value)


def _choices(annotation: Any) -> list[Any]:
    """The allowed literals of an annotation (``Literal[...]``, also inside a union)."""
    if typing.get_origin(annotation) is typing.Literal:
        return list(typing.get_args(annotation))
    found: list[Any] = []
    for arg in typing.get_args(annotation):
        found += _choices(arg)
    return found


def _bounds(metadata: Iterable[Any]) -> list[str]:
    parts = []
    lengths = {"min_length": None, "max_length": None}
    for item in metadata:
        for attr, sign in _BOUNDS:
            bound = getattr(item, attr, None)
            if bound is not None:
                parts.append(f"{sign} {bound:g}" if isinstance(bound, float) else f"{sign} {bound}")
        for attr in lengths:
            if getattr(item, attr, None) is not None:
                lengths[attr] = getattr(item, attr)
    low, high = lengths["min_length"], lengths["max_length"]
    if low is not None and high is not None:
        parts.append(f"{low} to {high} items")
    elif low is not None:
        parts.append(f"at least {low} items")
    elif high is not None:
        parts.append(f"at most {high} items")
    return parts


def _inner_bounds(annotation: Any) -> list[str]:
    """Bounds of the items of ``list[Annotated[int, Field(ge=1)]]`` or of a union member."""
    parts: list[str] = []
    for arg in typing.get_args(annotation):
        if typing.get_origin(arg) is typing.Annotated:
            for meta in typing.get_args(arg)[1:]:
                parts += _bounds(getattr(meta, "metadata", [meta]))
        else:
            parts += _inner_bounds(arg)
    return parts


def range_text(info: FieldInfo) -> str:
    """``>= 1 and <= 100000``, ``one of "env", "buffer"``, or ``""``."""
    choices = _choices(info.annotation)
    bounds = _bounds(info.metadata)
    parts = [" and ".join(bounds)] if bounds else []
    inner = _inner_bounds(info.annotation)
    if inner:
        container = typing.get_origin(info.annotation) in (list, tuple)
        parts.append(("each item " if container else "") + " and ".join(inner))
    if choices:
        parts.append("one of " + ", ".join(value_text(c) for c in choices))
    return "; ".join(parts)


def type_text(annotation: Any) -> str:
    """A short type name: ``int``, ``float or list of float``, ``text``, ``table``."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return type_text(typing.get_args(annotation)[0])
    if origin is typing.Literal:
        return "choice"
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        text = " or ".join(dict.fromkeys(type_text(a) for a in members))
        optional = len(members) < len(typing.get_args(annotation))
        return text + (" (optional)" if optional else "")
    if (
        origin is tuple
        and typing.get_args(annotation)
        and Ellipsis not in typing.get_args(annotation)
    ):
        args = typing.get_args(annotation)
        kinds = " or ".join(dict.fromkeys(type_text(a) for a in args))
        return f"{len(args)} x {kinds}"
    if origin in (list, tuple):
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        inner = " or ".join(dict.fromkeys(type_text(a) for a in args)) if args else "value"
        return f"list of {inner}"
    if origin is dict or annotation is dict:
        return "table"
    names = {bool: "bool", int: "int", float: "float", str: "text"}
    if annotation in names:
        return names[annotation]
    return getattr(annotation, "__name__", str(annotation))


def config_model(entry: registry.Entry) -> type[BaseModel] | None:
    model = getattr(entry.obj, "Config", None)
    return model if isinstance(model, type) and issubclass(model, BaseModel) else None


def env_names() -> list[str]:
    """Registered environment names a preset gives values for (a family is not one env)."""
    return [
        n for n in registry.names("envs") if not registry.is_family(registry.get("envs", n).obj)
    ]


def group_by_value(values: dict[str, Any]) -> list[tuple[list[str], str]]:
    """``{env: value}`` -> ``[(envs with that value, value text)]``, in first-seen order."""
    groups: dict[str, list[str]] = {}
    for env, value in values.items():
        groups.setdefault(value_text(value), []).append(env)
    return [(envs, text) for text, envs in groups.items()]


def _defaults(maker: Any, env: str, value_set: str | None) -> dict[str, Any]:
    return maker.defaults(env, value_set) if value_set else maker.defaults(env)


def preset_field_values(
    kind: str, name: str, preset: str, value_set: str | None = None
) -> dict[str, dict[str, Any]]:
    """``{field: {env: value}}``: what ``preset`` gives strategy ``name`` on each env.

    Where the preset itself uses the strategy, its own section (``preset.defaults(env)``, with
    the preset's options, e.g. etgl-model's ``model = "env"``); otherwise the values it would
    give the strategy if a flag switched to it (``preset.strategy_defaults``).
    """
    section = SECTION_OF_KIND.get(kind)
    if section is None:
        return {}
    maker = registry.get("presets", preset).obj()
    out: dict[str, dict[str, Any]] = {}
    extra = (value_set,) if value_set else ()
    for env in env_names():
        own = _defaults(maker, env, value_set).get(section)
        if isinstance(own, dict) and own.get("name") == name:
            values = {k: v for k, v in own.items() if k != "name"}
        else:
            values = maker.strategy_defaults(env, section, name, *extra)
        for field, value in values.items():
            out.setdefault(field, {})[env] = value
    return out


def field_facts(entry: registry.Entry, preset: str) -> list[FieldFacts]:
    """Every option of ``entry``'s ``Config``, with the preset's per-env values."""
    model = config_model(entry)
    if model is None:
        return []
    by_env = preset_field_values(entry.kind, entry.name, preset)
    others = {
        value_set: preset_field_values(entry.kind, entry.name, preset, value_set)
        for value_set in preset_value_sets(registry.get("presets", preset).obj())[1:]
    }
    facts = []
    for field, info in model.model_fields.items():
        default = info.get_default(call_default_factory=True)
        mine = group_by_value(by_env.get(field, {}))
        other_sets = [
            (value_set, groups)
            for value_set, values in others.items()
            if (groups := group_by_value(values.get(field, {}))) and groups != mine
        ]
        facts.append(
            FieldFacts(
                name=field,
                type=type_text(info.annotation),
                default="required" if info.is_required() else value_text(default),
                range=range_text(info),
                description=info.description or "",
                presets=mine,
                other_sets=other_sets,
            )
        )
    return facts


# --------------------------------------------------------------------------- rendering


def _first_sentence(text: str) -> str:
    head, sep, _ = text.partition(". ")
    return head + ("." if sep else "")


def _groups_text(groups: list[tuple[list[str], str]], every: int) -> str:
    if len(groups) == 1 and len(groups[0][0]) == every:
        return f"every env: {groups[0][1]}"
    return "; ".join(f"{', '.join(envs)}: {value}" for envs, value in groups)


def field_rows(facts: list[FieldFacts], preset: str, env_count: int) -> Table:
    """The options as a two-column grid: the name, then type, default, range, description
    and the preset's per-env values (wrapped under each other, never under the name)."""
    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="bold cyan", no_wrap=True)
    grid.add_column()
    for fact in facts:
        text = Text(f"{fact.type}, default {fact.default}")
        if fact.range:
            text.append(f", {fact.range}")
        if fact.description:
            text.append(f"\n{fact.description}")
        if fact.presets:
            text.append(f"\npreset {preset}: ", style="green")
            text.append(_groups_text(fact.presets, env_count))
        for value_set, groups in fact.other_sets:
            text.append(f"\npreset {preset} with preset_values={value_set}: ", style="green")
            text.append(_groups_text(groups, env_count))
        grid.add_row(fact.name, text)
    return grid


def strategy_panel(entry: registry.Entry, preset: str) -> Group:
    """One strategy in full: description, where it lives, each option."""
    label = registry.KINDS[entry.kind]
    head = Text()
    head.append(f"{entry.name}", style="bold")
    head.append(f"  ({label}; {entry.kind})\n", style="dim")
    head.append(entry.description or "-")
    doc = (entry.obj.__doc__ or "").strip().split("\n\n")
    rest = " ".join(doc[0].split()[len(entry.description.split()) :]) if doc else ""
    if rest:
        head.append(f" {rest}")
    head.append(f"\nclass {entry.obj.__module__}:{entry.obj.__qualname__}", style="dim")
    if entry.requires:
        head.append(f"\nneeds env capabilities: {', '.join(sorted(entry.requires))}")
    usage = _usage(entry)
    if usage:
        head.append(f"\nuse: {usage}")
    parts: list[Any] = [head]
    if entry.kind == "presets":
        parts.append(preset_table(entry))
        return Group(*parts)
    facts = field_facts(entry, preset)
    if not facts:
        parts.append(Text("options: none", style="dim"))
    else:
        envs = len(env_names())
        parts.append(Text("options:", style="dim"))
        parts.append(field_rows(facts, preset, envs))
    return Group(*parts)


# How ``etgl train`` picks a strategy of each kind.
_FLAGS = {
    "envs": "--env",
    "explorers": "--explore",
    "buffers": "--buffer",
    "returns": "--returns",
    "algorithms": "--algo",
    "presets": "--preset",
    "relabellers": "--set relabel.name=",
    "densities": "--set explorer.density.name=",
}


def _usage(entry: registry.Entry) -> str:
    flag = _FLAGS.get(entry.kind)
    if flag is None:
        return ""
    return f"etgl train {flag}{'' if flag.endswith('=') else ' '}{entry.name}"


def preset_table(entry: registry.Entry) -> Table:
    """Every setting a preset makes, with its value per env (envs grouped where equal)."""
    maker = entry.obj()
    envs = env_names()
    sets = preset_value_sets(maker)
    per_set = {
        value_set: {env: flatten(_defaults(maker, env, value_set)) for env in envs}
        for value_set in (sets or (None,))
    }
    per_env = next(iter(per_set.values()))
    keys = list(dict.fromkeys(k for values in per_env.values() for k in values))
    title = f"{entry.name}: settings per environment"
    if sets:
        title += f" (preset_values={sets[0]}; other value sets in the rows they change)"
    table = Table(title=title, show_lines=False)
    table.add_column("setting", style="bold", no_wrap=True)
    table.add_column("value per environment")
    for key in keys:
        if key == "preset_values":
            continue
        text = ""
        shown = None
        for value_set, by_env in per_set.items():
            values = {env: by_env[env][key] for env in envs if key in by_env[env]}
            groups = _groups_text(group_by_value(values), len(envs))
            if shown is None:
                text, shown = groups, groups
            elif groups != shown:
                text += f"\n{value_set}: {groups}"
        table.add_row(key, text)
    return table


def overview_table(kind: str) -> Table | None:
    """One kind as a table: name, description, each option as ``name = default: meaning``."""
    names = registry.names(kind)
    if not names:
        return None
    flag = _FLAGS.get(kind)
    title = f"{registry.KINDS[kind]}s" + (f" ({flag} NAME)" if flag else "")
    table = Table(title=title, show_lines=True, expand=True)
    table.add_column("name", style="bold", no_wrap=True)
    table.add_column("description", ratio=2)
    table.add_column("options (default: meaning)", ratio=3)
    for name in names:
        try:
            entry = registry.get(kind, name)
        except UserError as err:  # a plugin whose optional dependency is missing
            table.add_row(name, f"(cannot load here: {err})", "-")
            continue
        model = config_model(entry)
        lines = []
        for field, info in (model.model_fields if model else {}).items():
            default = value_text(info.get_default(call_default_factory=True))
            meaning = _first_sentence(info.description or "")
            lines.append(f"{field} = {default}" + (f": {meaning}" if meaning else ""))
        table.add_row(name, entry.description, "\n".join(lines) or "-")
    return table


def resolve_kind(word: str) -> str | None:
    return KIND_ALIASES.get(word.strip().lower())


def matches(name: str) -> list[registry.Entry]:
    """Every registered strategy called ``name``, over all kinds (envs included)."""
    found = []
    for kind in registry.KINDS:
        if name in registry.names(kind) or (kind == "envs" and registry.env_family(name)):
            found.append(registry.get(kind, name))
    return found


def describe(target: str | None, preset: str | None, console: Console) -> None:
    """Print the overview, one kind, or one strategy (``UserError`` for an unknown name)."""
    preset = preset or registry.default("preset")
    registry.get("presets", preset)  # an unknown preset is a UserError naming the choices
    if target is None:
        for kind in registry.KINDS:
            if kind == "envs":
                continue
            table = overview_table(kind)
            if table is not None:
                console.print(table)
        names = registry.names("explorers")
        one = f" (e.g. {names[0]})" if names else ""
        console.print(
            "One kind in full: etgl strategies KIND (e.g. explorers); one strategy: "
            f"etgl strategies NAME{one}. Environments: etgl envs.",
            highlight=False,
        )
        return
    kind = resolve_kind(target)
    if kind is not None:
        for name in registry.names(kind):
            try:
                entry = registry.get(kind, name)
            except UserError as err:
                console.print(Text(f"{name}: cannot load here ({err})"))
                continue
            console.print(strategy_panel(entry, preset))
            console.print()
        return
    found = matches(target)
    if not found:
        words = sorted({n for k in registry.KINDS for n in registry.names(k)} | set(KIND_ALIASES))
        raise UserError(
            f"No strategy or kind is called '{target}'.{did_you_mean(target, words)} "
            f"Kinds: {', '.join(k for k in registry.KINDS)}; `etgl strategies` lists every "
            "registered name."
        )
    for i, entry in enumerate(found):
        if i:
            console.print()
        console.print(strategy_panel(entry, preset))
