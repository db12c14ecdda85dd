"""Methods and studies: a method is a config over a base preset (a preset, a variant of a
registered study, or an entry of a variants file, ``--variants FILE``); a study is a named list
of methods that plugins register under the ``etgl.studies`` entry-point group.

A variants file (TOML, YAML or JSON) holds one table per method, its keys config settings over
a base preset::

    ["my-n40"]                        # a method: settings over a preset
    preset = "etgl-model"             # the base (default etgl-model)
    description = "ETGL, N = 40"      # optional, shown in the plan
    explorer.budget = 40              # any config setting (dotted keys or tables)
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from etgl_cli.errors import UserError, closest_names, cut_for_message

VARIANT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+=-]*$")  # a folder name on every system


# --------------------------------------------------------------------------- methods


@dataclass(frozen=True)
class Method:
    """One method of a plan: config settings over a base preset."""

    name: str
    data: dict[str, Any] = field(hash=False)  # {"preset": base, ...settings}
    description: str = ""
    source: str = "preset"  # "preset", "etgl ablate" or "variants FILE"

    @property
    def base(self) -> str:
        from etgl_cli import registry

        return str(self.data.get("preset") or registry.default("preset"))

    def changes(self) -> str:
        """The method's own settings over its base, as ``dotted.key=value`` pairs."""
        from etgl_cli.config import flatten, toml_value

        pairs = [f"{k}={toml_value(v)}" for k, v in flatten(self.data).items() if k != "preset"]
        return ", ".join(pairs) or "-"


def preset_method(name: str) -> Method:
    from etgl_cli import registry

    entry = registry.get("presets", name)
    return Method(name, {"preset": name}, entry.description, "preset")


# Keys a method may not set: the command sets them from its flags ("env" as a name, e.g.
# env = "umaze"; the env's own options, env.blocks = "original", are a method's to set).
METHOD_OWNED = {
    "seed": "--seeds",
    "env": "--env",
    "env.name": "--env",
    "schedule.frames": "--frames",
}
VARIANT_EXTRA_KEYS = {"description"}
MAX_NAME = 100  # a trial id adds _s<seed>, and ids hold at most 128 characters


def load_variants(path: Path, env: str) -> dict[str, Method]:
    """The methods of a variants file, each checked by resolving its config on ``env``.

    Unknown keys, keys the command owns, a name a preset already has, or a config that does
    not validate raise ``UserError`` naming the file, the variant and the key.
    """
    from etgl_cli import config as cfg
    from etgl_cli import registry

    data = cfg.load_config_file(path, "Variants file")
    if not data:
        raise UserError(
            f"--variants {path} holds no variants; write one table per method, e.g. "
            f'[my-variant] with preset = "{registry.default("preset")}" and a '
            "section.key = value line per setting it changes."
        )
    presets = set(registry.names("presets"))
    builtin = set(study_variants())
    methods: dict[str, Method] = {}
    for name, body in data.items():
        where = f"--variants {path}, variant '{name}'"
        if not isinstance(body, dict):
            raise UserError(
                f"{where}: a variant is a table of settings (e.g. [{name}] then "
                f"explorer.budget = 40), not {cfg.echoed_value(body)}."
            )
        _check_variant_name(name, methods, where)
        if name in presets or name in builtin:
            what = "a preset" if name in presets else "a built-in variant of etgl ablate"
            raise UserError(
                f"{where}: '{name}' is already {what}; give the variant its own name (a base "
                'preset goes in preset = "...").'
            )
        description = body.get("description", "")
        if not isinstance(description, str):
            raise UserError(f"{where}: description must be a string.")
        settings = {k: v for k, v in body.items() if k not in VARIANT_EXTRA_KEYS}
        for key in cfg.flatten(settings):
            if key in METHOD_OWNED:
                raise UserError(
                    f"{where}: '{key}' is set by the command itself ({METHOD_OWNED[key]}); "
                    "remove it from the variant."
                )
        settings.setdefault("preset", registry.default("preset"))
        try:
            cfg.resolve(file_data=settings, flag_data={"env": {"name": env}})
        except UserError as err:
            raise UserError(f"{where}: {err}") from None
        methods[name] = Method(name, settings, description, f"variants {path}")
    return methods


def _check_variant_name(name: str, earlier: dict[str, Method], where: str) -> None:
    """A variant's name names its trials' folders: a letter or digit first, folder-safe
    characters only, and unlike any earlier variant's but in case."""
    from etgl_cli.experiments.sweep import trial_id

    # The folder-safe form, from its first letter or digit: itself a valid name ('../evil'
    # suggests 'evil', never '..-evil', which would be refused in turn).
    folder = trial_id(name)
    ident = re.sub(r"^[^A-Za-z0-9]+", "", folder)
    if not ident or len(ident) > MAX_NAME:
        raise UserError(
            f"{where}: the name cannot name the trials' folders; give it a letter or digit "
            f"and at most {MAX_NAME} characters (e.g. etgl-n40)."
        )
    if not VARIANT_NAME.match(name):
        shown = cut_for_message(name)
        named = (
            f"would be named '{folder}_s0' and so on, not after '{shown}'"
            if folder == ident
            else f"cannot be named after '{shown}'"
        )
        raise UserError(
            f"{where}: its trials' folders {named}; name variants with letters, digits and "
            f". _ + = - only, starting with a letter or digit (e.g. '{ident}')."
        )
    same_folder = next((other for other in earlier if other.lower() == name.lower()), None)
    if same_folder is not None:
        raise UserError(
            f"{where}: '{name}' and '{same_folder}' differ only in case, so their folders "
            "would be one on a case-insensitive filesystem (macOS, Windows); rename one."
        )


def known_methods(variants: dict[str, Method]) -> dict[str, Method]:
    """Every name ``--methods`` takes: presets, built-in ablation variants, the file's."""
    from etgl_cli import registry

    found: dict[str, Method] = {}
    for name in registry.names("presets"):
        found[name] = preset_method(name)
    for name, method in study_variants().items():
        found.setdefault(name, method)
    found.update(variants)
    return found


def parse_methods(text: str, variants: dict[str, Method]) -> list[Method]:
    """``etgl-model,ddpg`` -> their ``Method``; an unknown or repeated name is a UserError."""
    from etgl_cli import registry

    known = known_methods(variants)
    names = [part.strip() for part in text.split(",")]
    if not any(names):
        raise UserError(f"--methods is empty; name one or more of: {', '.join(known)}.")
    chosen: list[Method] = []
    for name in names:
        if name not in known:
            shown = f"'{name}'" if name else "an empty name"
            kinds = "presets, ablation variants and the variants file's"
            if not variants:
                kinds = "presets and ablation variants (or a --variants FILE's names)"
            raise UserError(
                f"--methods '{text}': {shown} is not a method."
                f"{closest_names(name, known, prefer=registry.default('preset'))} "
                f"Methods: {kinds}: {', '.join(known)}."
            )
        if any(m.name == name for m in chosen):
            raise UserError(f"--methods '{text}' names '{name}' twice; name each once.")
        chosen.append(known[name])
    return chosen


# --------------------------------------------------------------------------- studies


@dataclass(frozen=True)
class Study:
    """A named list of methods ``etgl ablate --study NAME`` runs, registered by a plugin under
    the ``etgl.studies`` entry-point group (the built-in ones reproduce thesis figures).
    ``default``: the study ``etgl ablate`` runs when given none."""

    name: str
    figure: str
    methods: list[Method]
    default: bool = False


def registered_studies() -> dict[str, Study]:
    """Every study the installed plugins register, by name (a plugin whose study cannot be
    loaded is left out: its name is not offered)."""
    return dict(_studies())


@cache
def _studies() -> tuple[tuple[str, Study], ...]:
    from importlib.metadata import entry_points

    found: dict[str, Study] = {}
    for point in sorted(entry_points(group="etgl.studies"), key=lambda ep: ep.name):
        try:
            study = point.load()
        except ImportError:
            continue
        if isinstance(study, Study):
            found[point.name] = study
    return tuple(found.items())


def study_variants() -> dict[str, Method]:
    """Every variant of every registered study, by name (``etgl compare --methods`` takes
    them); a preset's own name stays the preset's."""
    found: dict[str, Method] = {}
    for study in registered_studies().values():
        for method in study.methods:
            found.setdefault(method.name, method)
    return found
