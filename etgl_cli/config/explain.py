"""A pydantic ``ValidationError`` explained in one paragraph: which key, what was given, what is
allowed (the bounds of the field, why a strict type refused it), and for an unknown key the
keys its table knows or the other strategies of that kind that take it."""

from __future__ import annotations

import math
import re
from typing import Any

from pydantic import BaseModel, ValidationError

from etgl_cli import registry
from etgl_cli.config.values import echoed_value
from etgl_cli.errors import UserError, cut_for_message, did_you_mean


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


def explain(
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
                f"'{key}' = {echoed_value(value)} is {what}; give a finite number"
                f"{_range_text(model, path)}"
            )
        else:
            messages = list(dict.fromkeys(p["msg"] for p in problems))
            text = messages[0] + "".join(
                " or " + m.removeprefix("Input should be ") for m in messages[1:]
            )
            parts.append(f"'{key}' = {echoed_value(value)}: {text}{_type_hint(first)}")
    return "Invalid configuration: " + "; ".join(parts) + "."
