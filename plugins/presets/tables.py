"""Per-environment hyperparameters of thesis Tables 5.1-5.3, shared by every preset.

``STRATEGY_VALUES(env)[section][name]`` holds the thesis's values for one strategy on one
environment, so a preset that switches a strategy (or a user who does, with ``--explore``)
gets that strategy's per-environment settings: ``--preset ddpg --env umaze --explore
et-greedy`` uses N = 40 and the U-maze decay. Environments not listed (a user's own,
``gym:ID``) get the MuJoCo column.
"""

from __future__ import annotations

import copy
from typing import Any, ClassVar

WALLMAZE_FAMILY = ("wallmaze", "wallmaze-s1", "wallmaze-s2")


def family(env: str) -> str:
    """``wallmaze`` for Wall-maze and its variants, ``pointpush``, ``umaze``; else ``mujoco``."""
    if env in WALLMAZE_FAMILY:
        return "wallmaze"
    return env if env in ("umaze", "pointpush") else "mujoco"


def _by_env(wallmaze: Any, umaze: Any, pointpush: Any, other: Any = None) -> dict[str, Any]:
    return {
        "wallmaze": wallmaze,
        "umaze": umaze,
        "pointpush": pointpush,
        "mujoco": pointpush if other is None else other,
    }


# Table 5.2 (ETGL-DDPG) and the authors' code (delta, epsilon floor).
ETGL_UPDATES = _by_env(10, 10, 20)
ETGL_DECAY = _by_env(0.9999988, 0.9999988, 0.9999992)
ETGL_BUDGET = _by_env(20, 40, 40)
BM_DELTA = _by_env(0.1, 0.2, 0.2)
GDRB_BETA_CAPACITY = _by_env(500_000, 500_000, 1_000_000)
GDRB_E_CAPACITY = 50_000
# Table 5.3 (DDPG variants) and 5.1.
ACTION_NOISE = _by_env(0.2, [0.3, 0.05], [0.3, 0.05])
HER_K = _by_env(5, 4, 4)
COUNT_BETA = _by_env(25.0, 5.0, 5.0)
COUNT_INCREMENT = _by_env(0.001, 0.01, 0.1)
EZ_BUDGET = _by_env(10, 15, 15)
DDPG_UPDATES = 20

DDPG_ALGO = {
    "name": "ddpg",
    "hidden": [128, 128, 128],
    "actor_lr": 1e-4,
    "critic_lr": 1e-3,
    "tau": 0.01,
}
SCHEDULE = {
    "frames": 6_000_000,
    "warmup": 200_000,
    "batch_size": 128,
    "eval_every": 100_000,
    "eval_episodes": 10,
}


def strategy_values(env: str) -> dict[str, dict[str, dict[str, Any]]]:
    """The thesis's settings of every strategy on ``env``, by section and strategy name."""
    f = family(env)
    density = {"name": "grid", "cell": 0.5}
    return {
        "explorer": {
            "gaussian": {"sigma": ACTION_NOISE[f]},
            "et-greedy": {
                "budget": ETGL_BUDGET[f],
                "decay": ETGL_DECAY[f],
                "floor": 0.01,
                "delta": BM_DELTA[f],
                "density": density,
            },
            "ez-greedy": {"budget": EZ_BUDGET[f], "decay": ETGL_DECAY[f], "floor": 0.01},
            "count-bonus": {
                "sigma": ACTION_NOISE[f],
                "beta": COUNT_BETA[f],
                "increment": COUNT_INCREMENT[f],
                "density": density,
            },
        },
        "buffer": {
            "fifo": {"capacity": 1_000_000},
            "reservoir": {"capacity": 1_000_000},
            "gdrb": {"beta_capacity": GDRB_BETA_CAPACITY[f], "e_capacity": GDRB_E_CAPACITY},
        },
        "relabel": {"her": {"strategy": "future", "k": HER_K[f]}},
        "returns": {"avg-n": {"n": 8}},
    }


def strategy_defaults(env: str, section: str, name: str) -> dict[str, Any]:
    return copy.deepcopy(strategy_values(env).get(section, {}).get(name, {}))


def compose(env: str, updates: int, **names: str) -> dict[str, Any]:
    """A preset's config: the named strategies with their per-environment values."""
    config: dict[str, Any] = {
        "gamma": 0.99,
        "algo": copy.deepcopy(DDPG_ALGO),
        "schedule": {**SCHEDULE, "updates_per_episode": updates},
    }
    for section, name in names.items():
        config[section] = {"name": name, **strategy_defaults(env, section, name)}
    return config


class TablePreset:
    """Base of the built-in presets: strategies by name, values from the thesis tables."""

    explorer = "gaussian"
    buffer = "fifo"
    returns = "one-step"
    relabel = "none"
    etgl = False
    explorer_options: ClassVar[dict[str, Any]] = {}

    def defaults(self, env: str) -> dict[str, Any]:
        updates = ETGL_UPDATES[family(env)] if self.etgl else DDPG_UPDATES
        config = compose(
            env,
            updates,
            explorer=self.explorer,
            buffer=self.buffer,
            returns=self.returns,
            relabel=self.relabel,
        )
        config["explorer"].update(self.explorer_options)
        return config

    def strategy_defaults(self, env: str, section: str, name: str) -> dict[str, Any]:
        return strategy_defaults(env, section, name)
