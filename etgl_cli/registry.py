"""Strategies, environments, algorithms and presets, found by name through entry points.

Each kind is one entry-point group (``etgl.explorers``, ``etgl.buffers`` ...). An entry point
names a class with a pydantic ``Config`` (unknown fields forbidden, every field described)
and a docstring whose first line describes it. Classes are imported only when asked for by
name, so ``etgl --help`` imports no strategy, no torch and no MuJoCo. The built-in strategies in
``etgl_plugins`` register exactly like a third-party package: the core never imports them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from pydantic import BaseModel

from etgl_cli.errors import UserError, cut_for_message, did_you_mean

KINDS: dict[str, str] = {
    "envs": "environment",
    "algorithms": "algorithm",
    "explorers": "explorer",
    "buffers": "buffer",
    "returns": "return estimator",
    "relabellers": "goal relabeller",
    "densities": "density estimator",
    "presets": "preset",
}

FAMILY_SEP = ":"  # FAMILY:ID names one env of a family (an env class with a ``family`` text)


@dataclass(frozen=True)
class Entry:
    kind: str
    name: str
    obj: Any

    @property
    def config_model(self) -> type[BaseModel]:
        return self.obj.Config

    @property
    def description(self) -> str:
        doc = (self.obj.__doc__ or "").strip()
        return doc.splitlines()[0] if doc else ""

    @property
    def requires(self) -> frozenset[str]:
        """Env capabilities this strategy needs (see ``protocols.env_capabilities``)."""
        return frozenset(getattr(self.obj, "requires", ()))


@cache
def _entry_points(kind: str) -> dict[str, EntryPoint]:
    if kind not in KINDS:
        raise KeyError(kind)
    return {ep.name: ep for ep in entry_points(group=f"etgl.{kind}")}


def names(kind: str) -> list[str]:
    """Registered names of one kind, sorted."""
    return sorted(_entry_points(kind))


def env_family(name: str) -> tuple[str, str] | None:
    """``(family, id)`` for an env name of the form FAMILY:ID, else None."""
    family, sep, ident = name.partition(FAMILY_SEP)
    return (family, ident) if sep else None


def is_family(obj: Any) -> bool:
    """An env class that stands for many envs, each named FAMILY:ID (``gym:ID``)."""
    return isinstance(getattr(obj, "family", None), str)


def _family_member(name: str) -> Entry:
    family, ident = env_family(name) or ("", "")
    families = [n for n in names("envs") if is_family(get("envs", n).obj)]
    known = ", ".join(f"{f}:ID" for f in families) or "none"
    shown = cut_for_message(name)
    if family not in _entry_points("envs"):
        raise UserError(
            f"Environment '{shown}' names an env of the family '{cut_for_message(family)}', "
            f"which no installed plugin registers; families: {known}."
        )
    if not is_family(get("envs", family).obj):
        raise UserError(
            f"Environment '{shown}': '{family}' is one environment, not a family of them "
            f"(FAMILY:ID); use --env {family}, or one of the families: {known}."
        )
    if not ident:
        raise UserError(f"Environment '{shown}' names no env of its family; write {family}:ID.")
    return Entry("envs", name, get("envs", family).obj)


@cache
def get(kind: str, name: str) -> Entry:
    """Load the entry ``name`` of ``kind`` or raise a ``UserError`` listing the choices."""
    if kind == "envs" and FAMILY_SEP in name:
        return _family_member(name)
    available = _entry_points(kind)
    if name not in available:
        choices = ", ".join(names(kind)) or "(none registered)"
        hint = did_you_mean(name, names(kind), prefer=_default_of(kind))
        raise UserError(
            f"Unknown {KINDS[kind]} '{cut_for_message(name)}'.{hint} "
            f"Registered {KINDS[kind]}s: {choices}."
        )
    try:
        obj = available[name].load()
    except ImportError as err:  # a plugin whose optional dependency is missing
        raise UserError(
            f"The {KINDS[kind]} '{name}' could not be loaded ({err}). Install what it needs "
            "(see the README's optional extras) or pick another one."
        ) from err
    return Entry(kind, name, obj)


def _default_of(kind: str) -> str | None:
    """The plugins' default of ``kind`` where they declare one (presets, envs): the likeliest
    meaning of a name it begins."""
    if kind not in ("presets", "envs"):
        return None
    try:
        return default(kind.removesuffix("s"))
    except UserError:
        return None


@cache
def default(what: str) -> str:
    """A default a plugin declares under the ``etgl.defaults`` entry points (``preset``,
    ``env``, ``compare_methods``): the core names no plugin itself."""
    points = sorted(
        (ep for ep in entry_points(group="etgl.defaults") if ep.name == what),
        key=lambda ep: ep.value,
    )
    if not points:
        raise UserError(
            f"No installed plugin declares a default {what.replace('_', ' ')} (the "
            "etgl.defaults entry points; is etgl installed with its built-in plugins?); give "
            "it explicitly."
        )
    return str(points[0].load())


def examples(command: str) -> list[str]:
    """Command lines for ``etgl COMMAND --help`` that plugins declare (the ``examples`` entry
    of ``etgl.defaults``: a dict of command -> lines; "" is the root), every plugin's."""
    found: list[str] = []
    points = sorted(entry_points(group="etgl.defaults"), key=lambda ep: ep.value)
    for point in (ep for ep in points if ep.name == "examples"):
        try:
            table = point.load()
        except Exception:  # a broken plugin costs its examples, never the CLI
            continue
        if isinstance(table, dict):
            found += [str(line) for line in table.get(command, ())]
    return found


def envs_offering(method: str) -> list[str]:
    """Registered environments whose class has ``method`` (e.g. ``coverage_spec``); plugins
    whose optional dependency is missing are skipped."""
    found = []
    for name in names("envs"):
        try:
            entry = get("envs", name)
        except UserError:
            continue
        if callable(getattr(entry.obj, method, None)):
            found.append(name)
    return found


def check_capabilities(entry: Entry, env_name: str, capabilities: frozenset[str]) -> None:
    """Stop before the first frame when a strategy needs what the env lacks."""
    missing = entry.requires - capabilities
    if missing:
        raise UserError(
            f"The {KINDS[entry.kind]} '{entry.name}' needs the environment capability "
            f"{', '.join(sorted(missing))}, which '{env_name}' does not offer (it offers: "
            f"{', '.join(sorted(capabilities)) or 'none'}). Pick an environment that has it, "
            "or a strategy that does not need it."
        )
