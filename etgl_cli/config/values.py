"""Settings as text and as dotted keys: ``--set`` items read into nested tables, nested tables
flattened to dotted keys, and a value written back as TOML (``toml_value``), the one form in
which etgl shows a setting's value (messages, plans, ``etgl strategies``)."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping
from typing import Any

import tomllib

from etgl_cli.errors import UserError, cut_for_message


def toml_value(value: Any) -> str:
    """A value as TOML writes it: ``true``, ``0.5``, ``"grid"``, ``[128, 128]``,
    ``{cell = 0.5}``, ``inf``; ``null`` (YAML's and JSON's) for None, which TOML lacks."""
    return _written(value, toml_value)


def echoed_value(value: Any) -> str:
    """``toml_value`` as a message echoes a user's value: a long one (or a long item of a
    list or table) is cut, saying how long it was."""
    return cut_for_message(_written(value, echoed_value))


def _written(value: Any, item: Callable[[Any], str]) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(item(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {item(v)}" for k, v in value.items()) + "}"
    return repr(value)


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables as dotted keys: ``{"explorer": {"budget": 20}}`` ->
    ``{"explorer.budget": 20}``; lists stay values.

    An empty table is a value at its own key (``{"env": {"kwargs": {}}}`` ->
    ``{"env.kwargs": {}}``), so flattening loses no key: a config with ``kwargs = {}`` and
    one without ``kwargs`` flatten apart, and every difference between two configs is a
    difference between their flat forms (``identity.differences``)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping) and value:
            out.update(flatten(value, dotted))
        else:
            out[dotted] = value
    return out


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
    """Set ``a.b.c`` in nested ``target``, making the tables on the way."""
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
