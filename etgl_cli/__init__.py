"""etgl: ETGL-DDPG's components as pluggable strategies for goal-conditioned DDPG."""

from etgl_cli import numerics as _numerics

_numerics.apply_requested()  # first: the pins must precede numpy and torch (numerics.py)

from etgl_cli.errors import ArgumentError, ObservationError, UserError  # noqa: E402

__version__ = "0.1.0"
__all__ = ["ArgumentError", "ObservationError", "UserError", "load", "make_config", "train"]


def load(run_dir, actor=None, checkpoint="last"):  # type: ignore[no-untyped-def]
    """The trained agent of a run folder (``etgl_cli.api.load``; imports torch when called)."""
    from etgl_cli.api import load as _load

    return _load(run_dir, actor, checkpoint)


def make_config(**flags):  # type: ignore[no-untyped-def]
    """A run config from ``etgl train``'s flags by name (``etgl_cli.api.make_config``)."""
    from etgl_cli.api import make_config as _make_config

    return _make_config(**flags)


def train(config, run_dir):  # type: ignore[no-untyped-def]
    """Train one agent into a new run folder; returns its result (``etgl_cli.api.train``)."""
    from etgl_cli.api import train as _train

    return _train(config, run_dir)
