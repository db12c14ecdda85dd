"""The defaults the built-in plugins declare for the core (``etgl.defaults`` entry points): the
preset and env a run uses when none is given, and ``etgl compare``'s methods (thesis Figs
5.2-5.3: ETGL-DDPG with both models, DDPG, DDPG + HER, DDPG + intrinsic motivation, DDPG +
epsilon_z-greedy, SAC)."""

PRESET = "etgl-model"
ENV = "wallmaze"
COMPARE_METHODS = "etgl-model,etgl-buffer,ddpg,ddpg-her,ddpg-count,ddpg-ez,sac"
