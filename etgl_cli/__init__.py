"""etgl: ETGL-DDPG's components as pluggable strategies for goal-conditioned DDPG."""

from etgl_cli import numerics as _numerics

_numerics.apply_requested()  # first: the pins must precede numpy and torch (numerics.py)

__version__ = "0.1.0"
