"""``etgl train``'s config from its flags, and ``--quick``'s rescaling of it to its frames."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from etgl_cli.config import RunConfig, build_config, refuse_misfit_schedule
from etgl_cli.config.schema import ScheduleMisfit
from etgl_cli.errors import UserError


def train_config(
    flags: dict[str, Any], sets: list[str], file: Path | None, track: str | None, quick: bool
) -> RunConfig:
    """The run config from train's ``flags`` (``build_config``'s), ``--set`` items and
    ``--config`` file; with ``quick``, what the preset ties to the thesis's 6M frames rescaled
    to its frames (300k unless --frames says), as ``compare --quick`` rescales a trial."""
    from etgl_cli.experiments.quick import QUICK_FRAMES, quick_sets

    if quick and file is not None:
        raise UserError(
            f"--quick rescales the preset's thesis settings to --frames, but --config "
            f"'{file}' gives settings of its own (perhaps already for its frames); leave one "
            "of them out."
        )
    if quick:
        flags = {**flags, "frames": flags.get("frames") or QUICK_FRAMES}
    config = build_config(**flags, sets=sets, config_file=file, track=track)
    if not quick:
        return config
    return build_config(**flags, sets=[*sets, *quick_sets(config, sets)], track=track)


@contextmanager
def quick_offered(applies: bool) -> Iterator[None]:
    """A schedule too long for its frames, refused inside, is refused with ``--quick`` as its
    first fix where it ``applies`` (a config from the presets, without --quick); the checks
    before it (the env, the strategies) keep their own messages."""
    from etgl_cli.experiments.quick import QUICK_FIX

    try:
        yield
    except ScheduleMisfit as misfit:
        if not applies:
            raise
        refuse_misfit_schedule(misfit.schedule, first_fix=QUICK_FIX)
