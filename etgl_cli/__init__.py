"""etgl: ETGL-DDPG's components as pluggable strategies for goal-conditioned DDPG."""

__version__ = "0.1.0"
