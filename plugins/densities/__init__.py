"""Density estimators over achieved goals: visit counts phi (tree search) and N (count bonus).

Every estimator has a pydantic ``Config`` and the small interface below, and is built through
the registry kind ``densities`` (``ctx.build("densities", {"name": "grid", "cell": 0.5})``)::

    density.increment(points, amount=1.0)   # points [N, g]: add ``amount`` to their cells
    density.value(points) -> counts          # points [..., g] -> float64 counts [...]
    density.state_dict() / load_state_dict(state)

Explorers increment it on every real, stored step of the agent (``observe(stored=True)``) and
never from a model or tree simulation.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from pydantic import ValidationError

DEFAULT_DENSITY: dict[str, Any] = {"name": "grid", "cell": 0.5}
"""Thesis Table 5.5: 0.5 x 0.5 cells on every environment."""


class Density(Protocol):
    """Visit counts over goal-space cells."""

    def increment(self, points: np.ndarray, amount: float = 1.0) -> None: ...

    def value(self, points: np.ndarray) -> np.ndarray: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


def validate_density_spec(value: Any) -> dict[str, Any]:
    """Check a nested ``{name, ...options}`` density spec against the registry; normalise it.

    An unknown name raises the registry's ``UserError`` (exit 2, listing the registered
    estimators); bad options raise ``ValueError`` so pydantic reports them under the field.
    """
    from etgl_cli import registry

    if not isinstance(value, dict) or not isinstance(value.get("name"), str):
        raise ValueError(
            "a density is a table with a 'name' (e.g. {name = 'grid', cell = 0.5}); "
            f"registered: {', '.join(registry.names('densities'))}"
        )
    data = dict(value)
    name = data.pop("name")
    entry = registry.get("densities", name)
    try:
        typed = entry.config_model.model_validate(data)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or name}: {e['msg']}" for e in err.errors()
        )
        raise ValueError(f"density '{name}': {problems}") from None
    return {"name": name, **typed.model_dump(mode="json")}
