"""What ``etgl coverage`` measures, as plugins declare it: the explorers it compares (each a
preset and the explorer switched in over it) and the published values it prints beside its
own (the thesis's Table 5.6 for the built-ins). A plugin registers a ``CoverageCatalogue``
under the ``etgl.coverage`` entry-point group; the catalogues installed are merged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache


@dataclass(frozen=True)
class ExplorerChoice:
    """One column of a coverage table: the preset a trial starts from and the explorer it runs."""

    label: str
    preset: str
    explorer: str | None  # the explorer switched in over the preset's; None keeps the preset's
    description: str


@dataclass(frozen=True)
class CoverageCatalogue:
    """Explorer choices, the ones run without ``--explorers`` (``defaults``), and reference
    coverage values by env, explorer label and budget N, with where they come from."""

    explorers: list[ExplorerChoice]
    defaults: list[str] = field(default_factory=list)
    reference: dict[str, dict[str, dict[int, float]]] = field(default_factory=dict)
    reference_source: str = ""
    reference_label: str = "reference"  # the reference values' column header in the table


@dataclass(frozen=True)
class Catalogue:
    """Every installed catalogue merged (the first to declare a label or an env keeps it)."""

    explorers: dict[str, ExplorerChoice]
    defaults: list[str]
    reference: dict[str, dict[str, dict[int, float]]]
    sources: dict[str, str]  # env -> where its reference values come from
    labels: dict[str, str]  # env -> the reference values' column header

    def reference_value(self, env: str, label: str, budget: int) -> float | None:
        return self.reference.get(env, {}).get(label, {}).get(budget)


@cache
def installed() -> Catalogue:
    from importlib.metadata import entry_points

    explorers: dict[str, ExplorerChoice] = {}
    defaults: list[str] = []
    reference: dict[str, dict[str, dict[int, float]]] = {}
    sources: dict[str, str] = {}
    labels: dict[str, str] = {}
    for point in sorted(entry_points(group="etgl.coverage"), key=lambda ep: ep.name):
        try:
            found = point.load()
        except ImportError:  # a plugin whose optional dependency is missing
            continue
        if not isinstance(found, CoverageCatalogue):
            continue
        for choice in found.explorers:
            explorers.setdefault(choice.label, choice)
        defaults += [label for label in found.defaults if label not in defaults]
        for env, columns in found.reference.items():
            if env not in reference:
                reference[env], sources[env] = columns, found.reference_source
                labels[env] = found.reference_label
    return Catalogue(explorers, defaults, reference, sources, labels)
