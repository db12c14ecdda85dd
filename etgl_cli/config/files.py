"""Reading a file of settings: TOML (``.toml``), YAML (``.yaml``/``.yml``) or JSON, each refusing
a key given twice and anything that is not a table of settings, in one paragraph."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import tomllib
import yaml

from etgl_cli.errors import UserError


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
