"""A preset's value sets (a config's ``preset_values``): named alternatives for the values a
preset gives, which the preset declares itself (``value_sets``: the names, the first the
default, or a mapping from each name to a line saying what it holds; the built-in presets'
are in ``plugins/presets/tables.py``). The core names no value set: it offers what the preset
declares."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from etgl_cli.config.values import echoed_value
from etgl_cli.errors import UserError


def preset_value_sets(preset: Any) -> tuple[str, ...]:
    """A preset's value sets (``preset_values``), the first its default; () for none."""
    return tuple(str(name) for name in getattr(preset, "value_sets", ()))


def value_set_notes(preset: Any) -> dict[str, str]:
    """Each value set of a preset with the line the preset declares for it ("" for none)."""
    declared = getattr(preset, "value_sets", ())
    if isinstance(declared, Mapping):
        return {str(name): str(note) for name, note in declared.items()}
    return {str(name): "" for name in declared}


def chosen_value_set(preset: Any, preset_name: str, *sources: dict[str, Any]) -> str | None:
    """The preset value set a config asks for (``preset_values``, the last source that sets it
    winning), else the preset's first; ``None`` for a preset that has no value sets."""
    offered = preset_value_sets(preset)
    asked = None
    for source in sources:
        if source.get("preset_values") is not None:
            asked = source["preset_values"]
    if asked is None:
        return offered[0] if offered else None
    if not isinstance(asked, str) or asked not in offered:
        raise UserError(_not_a_value_set(preset, preset_name, asked))
    return asked


def _not_a_value_set(preset: Any, preset_name: str, asked: Any) -> str:
    notes = value_set_notes(preset)
    start = f"preset_values = {echoed_value(asked)} is not a value set of preset '{preset_name}'"
    if not notes:
        return f"{start}, which has none; leave preset_values out."
    listed = ", ".join(f"{name} ({note})" if note else name for name, note in notes.items())
    return (
        f"{start}; its value sets are {listed}, the first the default "
        f"(e.g. --set preset_values={list(notes)[-1]})."
    )
