"""When two configs are the same trial, and what sets two configs apart.

A trial is its whole config but its length (``LENGTH``): a longer run of the same config is
the same trial, so ``--frames`` extends a run. Every other setting is part of the trial,
``schedule.checkpoint_every`` included: a run folder continues only the config it was started
with, and a different value is refused, naming the key, rather than kept silently. The other
questions are this one less some keys:

- the members of one population are the same trial but for their ``seed``
  (``population_key``: a sweep's ``--population`` packing, ``etgl train --resume`` of a
  population folder);
- a report pools runs as one method when they differ only in their seed, length and
  ``RECORDING``: when they evaluate and checkpoint, which changes no number a run learns
  (``METHOD_APART_FROM``, ``experiments/runs.py``).

Configs are compared as flat dotted keys (``values.flatten``, where an empty table is a
value): the same comparison decides and describes (``differences``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any

from pydantic import ValidationError

from etgl_cli.config.schema import RunConfig
from etgl_cli.config.values import flatten, toml_value
from etgl_cli.errors import UserError

LENGTH = frozenset({"schedule.frames"})
RECORDING = frozenset(
    {"schedule.checkpoint_every", "schedule.eval_every", "schedule.eval_episodes"}
)
SEED = frozenset({"seed"})
METHOD_APART_FROM = LENGTH | RECORDING | SEED
# What a resume may change in config.toml: --frames rewrites the length, --track the
# trackers (views of the run, not part of it: docs/concepts.md).
CHANGEABLE_ON_RESUME = LENGTH | {"track"}

_UNSET = object()


def _data(config: RunConfig | Mapping[str, Any]) -> Mapping[str, Any]:
    return config.model_dump(mode="json") if isinstance(config, RunConfig) else config


def trial_identity(
    config: RunConfig | Mapping[str, Any], apart_from: Iterable[str] = ()
) -> dict[str, Any]:
    """``config`` (a ``RunConfig`` or its JSON dump) as the trial it is: its flat settings but
    its length and the dotted keys ``apart_from``."""
    skip = LENGTH | set(apart_from)
    return {k: v for k, v in flatten(_data(config)).items() if k not in skip}


def trial_differences(
    before: RunConfig | Mapping[str, Any], after: RunConfig | Mapping[str, Any]
) -> list[str]:
    """What makes ``after`` another trial than ``before`` (``differences`` but the length);
    empty when they are the same trial."""
    return differences(before, after, ignore=LENGTH)


def same_trial(a: RunConfig | Mapping[str, Any], b: RunConfig | Mapping[str, Any]) -> bool:
    return not trial_differences(a, b)


def population_key(config: RunConfig | Mapping[str, Any]) -> str:
    """Equal for configs that can train as members of one population (all but the seed)."""
    return json.dumps(trial_identity(config, SEED), sort_keys=True)


def differences(
    before: RunConfig | Mapping[str, Any],
    after: RunConfig | Mapping[str, Any],
    ignore: Iterable[str] = (),
    one_sided: bool = True,
) -> list[str]:
    """Every dotted key whose value differs, as ``key (was X, now Y)`` in key order; keys in
    ``ignore`` may differ. ``one_sided=False``: a key only one side has is taken as an option
    added or retired since, not a difference."""
    old, new = _flat_pair(_data(before), _data(after))
    keys = old.keys() | new.keys() if one_sided else old.keys() & new.keys()
    skip = set(ignore)
    return [
        f"{key} (was {_shown(old.get(key, _UNSET))}, now {_shown(new.get(key, _UNSET))})"
        for key in sorted(keys - skip)
        if old.get(key, _UNSET) != new.get(key, _UNSET)
    ]


def _flat_pair(
    before: Mapping[str, Any], after: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Both sides flattened, a table empty on one side and filled on the other kept whole on
    both, so it reads as one change (``env.kwargs (was {}, now {continuing_task = false})``)."""
    old, new = flatten(before), flatten(after)
    for flat, other, other_data in ((old, new, after), (new, old, before)):
        for key in [k for k, v in flat.items() if v == {} and k not in other]:
            inner = [k for k in other if k.startswith(f"{key}.")]
            for k in inner:
                del other[k]
            if inner:
                other[key] = _at(other_data, key)
    return old, new


def _at(data: Mapping[str, Any], key: str) -> Any:
    for part in key.split("."):
        data = data[part]
    return data


def changes_since_saved(
    saved: Mapping[str, Any], config: RunConfig, changeable: Iterable[str] = ()
) -> list[str]:
    """What ``config`` changes of a config saved with a checkpoint (``differences``; keys in
    ``changeable`` may change). The saved config is read through today's ``RunConfig`` first,
    so an option added since, at its default, is no change; one that no longer validates (an
    option retired since, a plugin no longer installed) is compared as saved, a key only one
    side has taken as added or retired."""
    try:
        then: Mapping[str, Any] = RunConfig.model_validate(saved).model_dump(mode="json")
        one_sided = True
    except (ValidationError, UserError):
        then, one_sided = saved, False
    return differences(then, config, ignore=changeable, one_sided=one_sided)


def differences_text(changed: list[str], limit: int = 5) -> str:
    """The first ``limit`` of ``differences``, and how many more."""
    more = f"; and {len(changed) - limit} more" if len(changed) > limit else ""
    return "; ".join(changed[:limit]) + more


def _shown(value: Any) -> str:
    return "unset" if value is _UNSET else toml_value(value)
