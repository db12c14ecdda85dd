"""The quick protocol (``--quick``): the thesis's experiments shrunk to a laptop's budget.

The thesis trains every agent 6M frames, 10 seeds, evaluating every 1e5 frames (Figs 5.2-5.6).
``--quick`` trains ``QUICK_FRAMES`` (300k) frames and ``QUICK_SEEDS`` (3) seeds unless
``--frames`` / ``--seeds`` say otherwise, and rescales what is tied to the frame budget F so
that a quick run goes through the same stages at the same share of its training:

- the explorer's settings tied to the training length, as the explorer declares them
  (``protocols.ScalesWithFrames``: ``rescaled_settings(options, 6e6 / F)``); the built-in
  epsilon_t- and epsilon_z-greedy rescale their per-decision epsilon decay,
  ``decay_quick = decay ** (6e6 / F)``, so epsilon after a share p of the run is the thesis's
  epsilon after the same share p (the decisions per frame being the same);
- warm-up: ``warmup * F / 6e6`` (200k -> 10k at 300k frames), at least
  ``min(QUICK_WARMUP_FLOOR, F // 10)`` so a few dozen episodes are stored before the first
  update even on a tiny budget;
- replay capacities (every buffer key ``capacity`` or ``*_capacity``): ``capacity * F / 6e6``,
  at least ``QUICK_CAPACITY_FLOOR`` (or the capacity itself, if smaller) and a batch, so a
  buffer holds the same share of the training's frames (FIFO's 1e6 of 6M: a sixth) and
  retention (GDRB's reservoir vs FIFO D_beta) still decides something; unscaled, nothing is
  ever evicted in 300k frames;
- evaluation every ``F // QUICK_EVALUATIONS`` frames (30 points per curve; the thesis has 60;
  fewer keep evaluation a small share of a short run);
- coverage threshold: ``coverage.scale_threshold = true`` (K x F / 1e6, Table 5.5's K being
  tied to Table 5.6's 1M frames).

Everything else (learning rates, updates per episode, tree budget N, batch size, epsilon's
floor) keeps the thesis's values. Settings a variant gives are thesis-protocol values and are
rescaled too; settings given with ``--set`` are taken as they are (``--set`` has the last word).
Every table and figure made from quick trials says "quick protocol" in its title.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from etgl_cli.config import RunConfig

THESIS_FRAMES = 6_000_000
THESIS_SEEDS = 10
THESIS_EVAL_EVERY = 100_000
QUICK_FRAMES = 300_000
QUICK_SEEDS = 3
QUICK_EVALUATIONS = 30
QUICK_WARMUP_FLOOR = 5_000
QUICK_CAPACITY_FLOOR = 5_000

# The first fix a refusal of a schedule too long for its frames offers, where --quick applies.
QUICK_FIX = "give --quick (warm-up and evaluation scaled to --frames), "

QUICK_SUMMARY = (
    "quick protocol: epsilon decay ** (6M / frames), warm-up and replay capacities x "
    "frames / 6M (floors 5k, the warm-up's at most frames / 10), evaluation every frames / 30, "
    "coverage K x frames / 1M"
)


def scaled_warmup(warmup: int, frames: int) -> int:
    """The thesis's warm-up at ``frames``: ``warmup * frames / 6e6``, with the floor."""
    floor = min(QUICK_WARMUP_FLOOR, frames // 10)
    return max(round(warmup * frames / THESIS_FRAMES), floor)


def scaled_capacity(capacity: int, frames: int, batch_size: int) -> int:
    """A replay capacity at ``frames``: ``capacity * frames / 6e6``, with the floor (never
    above the capacity itself, never below a batch)."""
    floor = min(QUICK_CAPACITY_FLOOR, capacity)
    return max(round(capacity * frames / THESIS_FRAMES), floor, batch_size)


def quick_settings(config: RunConfig, frames: int, fixed: set[str]) -> dict[str, Any]:
    """The settings ``--quick`` changes in ``config`` (a thesis-protocol config), as nested
    data for ``config.resolve``; dotted keys in ``fixed`` (given with ``--set``) are left out.
    """
    out: dict[str, Any] = {}

    def put(dotted: str, value: Any) -> None:
        if dotted in fixed:
            return
        section, key = dotted.split(".")
        out.setdefault(section, {})[key] = value

    from etgl_cli import registry
    from etgl_cli.protocols import ScalesWithFrames

    explorer = registry.get("explorers", str(config.explorer["name"])).obj
    if isinstance(explorer, ScalesWithFrames):
        rescaled = explorer.rescaled_settings(config.explorer, THESIS_FRAMES / frames)
        for key, value in rescaled.items():
            put(f"explorer.{key}", value)
    put("schedule.warmup", scaled_warmup(config.schedule.warmup, frames))
    put("schedule.eval_every", max(1, frames // QUICK_EVALUATIONS))
    for key, value in config.buffer.items():
        if (key == "capacity" or key.endswith("_capacity")) and type(value) is int:
            put(f"buffer.{key}", scaled_capacity(value, frames, config.schedule.batch_size))
    put("coverage.scale_threshold", True)
    return out


# What a note on an unscaled run names: evaluation's rhythm and the coverage scale are a
# run's own choice, not settings that go wrong at another budget.
_NOT_NOTED = {"schedule.eval_every", "coverage.scale_threshold"}


def quick_changes(config: RunConfig, sets: Sequence[str]) -> dict[str, Any]:
    """What ``quick_settings`` changes in ``config`` at its own frames, by dotted key (the keys
    the ``--set`` items ``sets`` give keep their values)."""
    from etgl_cli.config import flatten, parse_set

    fixed = set(flatten(parse_set(list(sets))))
    return flatten(quick_settings(config, config.schedule.frames, fixed))


def quick_sets(config: RunConfig, sets: Sequence[str]) -> list[str]:
    """``etgl train --quick``: ``quick_changes`` as ``--set`` items to go after ``sets``."""
    from etgl_cli.config import toml_value

    return [f"{key}={toml_value(value)}" for key, value in quick_changes(config, sets).items()]


def unscaled_note(config: RunConfig, sets: Sequence[str]) -> str | None:
    """A run shorter than the thesis's with the presets' settings for 6M frames (epsilon's
    decay, warm-up, replay capacities): one line naming them and ``--quick``; else None."""
    frames = config.schedule.frames
    if frames >= THESIS_FRAMES:
        return None
    keys = [key for key in quick_changes(config, sets) if key not in _NOT_NOTED]
    if not keys:
        return None
    why = ""
    if any(key.startswith("explorer.") for key in keys):  # an explorer's schedule is among them
        why = f": the explorer's schedule runs as over {THESIS_FRAMES:,} frames"
    return (
        f"note: {frames:,} frames with the preset's settings for the thesis's "
        f"{THESIS_FRAMES:,} ({', '.join(keys)} not rescaled{why}); --quick rescales them to "
        "--frames."
    )


def protocol_text(protocol: str, frames: int | None, configs: Sequence[RunConfig] = ()) -> str:
    """How trials of ``protocol`` ("quick", "thesis", or anything else) were made; runs no
    sweep recorded a protocol for are said by their ``configs``' schedule."""
    shown = f"{frames:,}" if frames else "?"
    if protocol == "quick":
        return (
            f"quick protocol ({shown} frames; {QUICK_SUMMARY.removeprefix('quick protocol: ')}); "
            f"not the thesis's {THESIS_FRAMES:,} frames x {THESIS_SEEDS} seeds"
        )
    if protocol == "thesis":
        if frames == THESIS_FRAMES:
            return (
                f"thesis protocol ({THESIS_FRAMES:,} frames, the presets' settings of Tables "
                f"5.1-5.3, evaluation every {THESIS_EVAL_EVERY:,})"
            )
        return (
            f"thesis settings at {shown} frames (not rescaled: warm-up, epsilon decay and "
            f"buffer sizes are the thesis's for {THESIS_FRAMES:,} frames; --quick rescales them)"
        )
    if configs:
        return f"the runs' own settings (not etgl compare's or ablate's): {settings_text(configs)}"
    return "not recorded (runs not made by etgl compare or etgl ablate)"


def settings_text(configs: Sequence[RunConfig], short: bool = False) -> str:
    """The schedule runs were trained with, where no sweep recorded their protocol (runs of
    ``etgl train``): frames, warm-up, evaluations; a setting the runs differ in names each
    value (``short``: frames and evaluations only, for a title)."""
    from etgl_cli.wording import plural

    def each(key: str) -> str:
        values = sorted({getattr(c.schedule, key) for c in configs})
        return " or ".join(f"{v:,}" if isinstance(v, int) else str(v) for v in values)

    frames, every = each("frames"), each("eval_every")
    episodes = {c.schedule.eval_episodes for c in configs}
    counted = plural(min(episodes), "episode") if len(episodes) == 1 else None
    counted = counted or f"{each('eval_episodes')} episodes"
    if short:
        return f"{frames} frames, evaluation every {every} frames ({counted})"
    return (
        f"{frames} frames, warm-up {each('warmup')}, evaluation every {every} frames "
        f"({counted}, {each('eval_actor')} actor)"
    )


def protocol_title(protocol: str, planned: list[int], configs: Sequence[RunConfig] = ()) -> str:
    """The words a title carries: "quick protocol", "thesis protocol", ..., or for runs no
    sweep recorded a protocol for, their ``configs``' frames and evaluations."""
    frames = ", ".join(f"{p:,}" for p in planned)
    if protocol == "quick":
        return f"quick protocol ({frames} frames)"
    if protocol == "thesis":
        if planned == [THESIS_FRAMES]:
            return "thesis protocol"
        return f"thesis settings at {frames} frames (not the thesis's protocol)"
    if configs:
        return f"the runs' own settings: {settings_text(configs, short=True)}"
    return f"protocol not recorded ({frames} frames)"
