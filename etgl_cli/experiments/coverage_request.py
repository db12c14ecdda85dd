"""What ``etgl coverage`` is asked for: the ``CoverageRequest`` its flags make, which its
tables and figures say they were made from (``coverage_report.py``) and which
``coverage.CoveragePlan`` plans as trials.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from etgl_cli.options import seeds_args

if TYPE_CHECKING:
    from etgl_cli.experiments.catalogue import ExplorerChoice


@dataclass(frozen=True)
class CoverageRequest:
    """What ``etgl coverage`` was asked for (also what its outputs say they were made from);
    ``coverage.CoveragePlan`` is one planned as a ``plan.TrialPlan``."""

    env: str
    budgets: list[int]
    explorers: list[ExplorerChoice]
    frames: int
    seeds: int
    pure: bool
    scale_threshold: bool
    sets: list[str] = field(default_factory=list)

    @property
    def protocol(self) -> str:
        return "pure" if self.pure else "thesis"

    def command(self) -> list[str]:
        """The command line that makes this request (written into every table and figure)."""
        args = ["etgl", "coverage", "--env", self.env, "--budget"]
        args += [",".join(map(str, self.budgets)), "--explorers"]
        args += [",".join(c.label for c in self.explorers), "--frames", str(self.frames)]
        args += seeds_args(self.seeds)
        if self.pure:
            args.append("--pure")
        if self.scale_threshold:
            args.append("--scale-threshold")
        for item in self.sets:
            args += ["--set", item]
        return args
