"""What ``etgl coverage`` is asked for: its ``--budget`` and ``--explorers`` parsed, and the
``CoverageRequest`` they make with its other flags, which its tables and figures say they were
made from (``coverage_report.py``) and which ``coverage.CoveragePlan`` plans as trials.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from etgl_cli.errors import UserError, did_you_mean
from etgl_cli.experiments.catalogue import ExplorerChoice, installed
from etgl_cli.options import COUNT_FORMS, read_count, seeds_args

DEFAULT_STEP = 5  # ``5..50`` steps by 5, as Table 5.6's rows

# --------------------------------------------------------------------------- parsing

_BUDGET_HINT = (
    "Write a range such as 5..50 (steps of 5, as Table 5.6), a range with its step such as "
    "5..50:10, or a list such as 5,20,50; every budget is a whole number of at least 1 "
    f"(written as any count flag takes it: {COUNT_FORMS})."
)


def _whole(part: str, text: str, what: str = "budget") -> int:
    part = part.strip()
    value = read_count(part)
    if value is None:
        shown = f"'{part}'" if part else "an empty part"
        raise UserError(f"--budget '{text}': {shown} is not a whole-number {what}. {_BUDGET_HINT}")
    if value < 1:
        raise UserError(f"--budget '{text}': a {what} of {value} is not allowed. {_BUDGET_HINT}")
    return value


MAX_BUDGETS = 200  # budgets of one plan: above this a typo (a missing step) is likelier
PLANNING_FPS = 2_000  # frames/s of a typical trial here, to say what a refused plan would cost


def parse_budgets(text: str, trials_per_budget: int = 1, frames: int | None = None) -> list[int]:
    """``5..50`` -> 5, 10, ..., 50; ``5..50:10`` -> 5, 15, ..., 45; ``5,20,50`` -> [5, 20, 50].

    ``a..b[:step]`` counts from a by step (5 when left out, as Table 5.6's rows) up to b
    (included when a step lands on it); a list is sorted and may not repeat a budget. A
    malformed, reversed, empty or zero range, a zero budget or step, or a non-integer raises
    ``UserError``.
    """
    raw = text.strip()
    if not raw:
        raise UserError(f"--budget is empty. {_BUDGET_HINT}")
    if ".." in raw:
        low_text, _, rest = raw.partition("..")
        high_text, colon, step_text = rest.partition(":")
        low = _whole(low_text, raw)
        high = _whole(high_text, raw)
        step = _whole(step_text, raw, "step") if colon else DEFAULT_STEP
        if low > high:
            raise UserError(
                f"--budget '{raw}' is reversed ({low} > {high}); write {high}..{low}. "
                f"{_BUDGET_HINT}"
            )
        budgets = range(low, high + 1, step)  # sized before anything is built
        hint = f"Give a larger step (e.g. {low}..{high}:{max(step, (high - low) // 10 or 1)})."
        _check_size(raw, len(budgets), trials_per_budget, frames, hint)
        return list(budgets)
    if ":" in raw:
        raise UserError(f"--budget '{raw}': a step (':') needs a range (a..b:step). {_BUDGET_HINT}")
    _check_size(raw, raw.count(",") + 1, trials_per_budget, frames, "List fewer budgets.")
    values = [_whole(part, raw) for part in raw.split(",")]
    repeated = sorted({v for v in values if values.count(v) > 1})
    if repeated:
        raise UserError(
            f"--budget '{raw}' lists {', '.join(map(str, repeated))} more than once; give each "
            "budget once."
        )
    return sorted(values)


def _check_size(raw: str, count: int, per_budget: int, frames: int | None, hint: str) -> None:
    if count <= MAX_BUDGETS:
        return
    from etgl_cli.errors import cut_for_message

    trials = count * per_budget
    cost = (
        f", about {trials * frames / PLANNING_FPS / 3600:,.0f} CPU-hours at "
        f"{PLANNING_FPS:,} frames/s"
        if frames
        else ""
    )
    raise UserError(
        f"--budget '{cut_for_message(raw)}' gives {count:,} budgets, {trials:,} trials{cost}; "
        f"a coverage plan takes at most {MAX_BUDGETS} budgets. {hint}"
    )


def default_explorers() -> str:
    """The explorers run without ``--explorers``: what the installed catalogues name."""
    catalogue = installed()
    return ",".join(catalogue.defaults or list(catalogue.explorers))


def parse_explorers(text: str) -> list[ExplorerChoice]:
    """``et-greedy:env,ez-greedy`` -> their ``ExplorerChoice``; unknown or repeated: UserError."""
    explorers = installed().explorers
    known = ", ".join(explorers) or "none is installed"
    labels = [part.strip() for part in text.split(",")]
    if not any(labels):
        raise UserError(f"--explorers is empty; name one or more of: {known}.")
    chosen: list[ExplorerChoice] = []
    for label in labels:
        if label not in explorers:
            shown = f"'{label}'" if label else "an empty name"
            raise UserError(
                f"--explorers '{text}': {shown} is not an explorer of etgl coverage."
                f"{did_you_mean(label, explorers)} Known: {known} (comma-separated)."
            )
        if explorers[label] in chosen:
            raise UserError(f"--explorers '{text}' names '{label}' twice; name each once.")
        chosen.append(explorers[label])
    return chosen


# --------------------------------------------------------------------------- the request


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
