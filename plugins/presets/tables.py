"""Per-environment hyperparameters of thesis Tables 5.1-5.3, shared by every preset.

``STRATEGY_VALUES(env)[section][name]`` holds the thesis's values for one strategy on one
environment, so a preset that switches a strategy (or a user who does, with ``--explore``)
gets that strategy's per-environment settings: ``--preset ddpg --env umaze --explore
et-greedy`` uses N = 40 and the U-maze decay. Environments not listed (a user's own,
``gym:ID``) get the MuJoCo column. The base algorithm is switched the same way: ``--algo sac``
on any preset gets Table 5.1's SAC settings (learning rates, tau) and keeps the preset's
schedule; ``--preset sac`` also takes Table 5.1's schedule (an update every 12 frames).
"""

from __future__ import annotations

import copy
from typing import Any, ClassVar

from etgl_cli import registry
from etgl_plugins.buffers.gdrb import DEFAULT_BETA_CAPACITY, DEFAULT_BETA_RETENTION

WALLMAZE_FAMILY = ("wallmaze", "wallmaze-s1", "wallmaze-s2")


def family(env: str) -> str:
    """``wallmaze`` for Wall-maze and its variants, ``pointpush``, ``umaze``, ``metaworld``
    for Meta-World's tasks (metaworld:TASK), ``fetch`` for Gymnasium-Robotics' Fetch tasks
    (gym:Fetch...); else ``mujoco``."""
    if env in WALLMAZE_FAMILY:
        return "wallmaze"
    if env.startswith("metaworld:"):
        return "metaworld"
    if env.startswith("gym:Fetch"):
        return "fetch"
    return env if env in ("umaze", "pointpush") else "mujoco"


def _by_env(
    wallmaze: Any, umaze: Any, pointpush: Any, other: Any = None, metaworld: Any = None
) -> dict[str, Any]:
    mujoco = pointpush if other is None else other
    return {
        "wallmaze": wallmaze,
        "umaze": umaze,
        "pointpush": pointpush,
        "mujoco": mujoco,
        "metaworld": mujoco if metaworld is None else metaworld,
        "fetch": mujoco,
    }


# Table 5.2 (ETGL-DDPG) and the authors' code (delta, epsilon floor).
# Meta-World: the authors' code (AlphaExploration, our_method/main.py num_updates = 250 per
# episode; agent.py epsilon_decay = 0.999998, RRT_budget = 60).
ETGL_UPDATES = _by_env(10, 10, 20, metaworld=250)
ETGL_DECAY = _by_env(0.9999988, 0.9999988, 0.9999992, metaworld=0.999998)
ETGL_BUDGET = _by_env(20, 40, 40, metaworld=60)
# Meta-World and Fetch: etgl's choice, the density's cell (the authors' code has no buffer
# model there).
BM_DELTA = {**_by_env(0.1, 0.2, 0.2, metaworld=0.02), "fetch": 0.02}
GDRB_BETA_CAPACITY = _by_env(500_000, 500_000, 1_000_000)
METAWORLD_BETA_CAPACITY = 1_000_000  # agent.py replay_buffer_size (its D_e: short_memory 5e4)
ETGL_WARMUP = 200_000

# Where the thesis text and the authors' code disagree, the config's ``preset_values`` picks
# the value set: "fidelity" (the default) holds the values that reproduced Fig 5.2a over
# seeds here, "thesis-text" Tables 5.1-5.3 as printed (docs/reproducing.md, "Wall-maze
# fidelity"). The authors' D_beta is a deque (5e5 in their Wall-maze code, 1e6 later) that
# evicts at random from the older data, so it keeps a recent window, as FIFO does.
VALUE_SETS: dict[str, dict[str, Any]] = {
    "fidelity": {
        "gdrb": {
            "beta_capacity": _by_env(
                *[DEFAULT_BETA_CAPACITY] * 3, metaworld=METAWORLD_BETA_CAPACITY
            ),
            "beta_retention": DEFAULT_BETA_RETENTION,
        },
        "etgl_warmup": 20_000,
    },
    "thesis-text": {
        "gdrb": {"beta_capacity": GDRB_BETA_CAPACITY, "beta_retention": "reservoir"},
        "etgl_warmup": ETGL_WARMUP,
    },
}
# What each value set holds, in VALUE_SETS's order: the core lists them (``etgl strategies``,
# a preset_values that is not one of them), naming none itself.
VALUE_SET_NOTES: dict[str, str] = {
    "fidelity": "the values that reproduced the thesis's figures here",
    "thesis-text": "Tables 5.1-5.3 as printed",
}
DEFAULT_VALUE_SET = next(iter(VALUE_SETS))
GDRB_E_CAPACITY = 50_000
# Table 5.3 (DDPG variants) and 5.1.
# Meta-World: PG-baselines/main.py's NormalActionNoise, sigma 0.15 on every action. Other
# envs (gym:, Fetch, a plugin's): one sigma for every action dimension, since the point
# robot's (move, turn) pair fits no other action; 0.2, OpenAI baselines' HER noise_eps on Fetch.
ACTION_NOISE = _by_env(0.2, [0.3, 0.05], [0.3, 0.05], other=0.2, metaworld=0.15)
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
# TD3 on Table 5.3's DDPG values, with Fujimoto et al.'s smoothing noise and delay.
TD3_ALGO = {
    **DDPG_ALGO,
    "name": "td3",
    "target_noise": 0.2,
    "noise_clip": 0.5,
    "policy_delay": 2,
}
# Table 5.1 (SAC): one learning rate, 3e-4, for actor, critics and temperature; tau 5e-3.
SAC_ALGO = {
    "name": "sac",
    "hidden": [128, 128, 128],
    "actor_lr": 3e-4,
    "critic_lr": 3e-4,
    "alpha_lr": 3e-4,
    "tau": 5e-3,
}
ALGOS = {algo["name"]: algo for algo in (DDPG_ALGO, TD3_ALGO, SAC_ALGO)}
SAC_UPDATE_EVERY = 12  # Table 5.1: an update every 12 steps
SCHEDULE = {
    "frames": 6_000_000,
    "warmup": 200_000,
    "batch_size": 128,
    "eval_every": 100_000,
    "eval_episodes": 10,
}
# The authors' Meta-World settings: our_method/main.py (max_frames, batch_size,
# checkpoints_interval, evaluation_attempts, warm_up, num_updates) and agent.py (learning
# rates, tau, the actor's step before the critic's) of their final commit; from a0596f9
# ("results for our method ... are done"), the state of the main method before the final
# commit's ablations commented it out: D_e's share int(progress * 250) of the updates and
# epsilon_t-greedy's warm-up, where the actor acts without noise. main.py's max_steps = 100
# reaches only their Wall-maze (Env(n=max_steps)); a Meta-World episode runs to its own 500
# steps (or success), so the 250 updates come to 0.5 per frame, as the baselines' train_freq
# of 2 steps. PG-baselines/main.py (Stable-Baselines3: batch_size, learning_rate for actor
# and critic, train_freq = 2 steps, SB3's learning_starts 100 and tau 0.005; episodes of
# Meta-World's own 500 steps) for DDPG, TD3 and SAC. Their density counts the hand's
# position, MetaGraph.Model((-0.5, 0.5), (0, 1), (-0.5, 0.5), 0.02): so does etgl's with the
# perfect model (explorer.density_on = "model"), on the same grid.
METAWORLD_SCHEDULE = {"frames": 2_000_000, "batch_size": 512, "eval_every": 10_000}
# agent.py's RRT on Meta-World: no stop at an unvisited node (only where the model reaches
# success), the target the last node of least density by a <= test from the root; its
# get_action decays epsilon on every call (warm-up and evaluation steps too). Every preset's
# epsilon_t-greedy takes them (a baseline with the explorer switched in, too).
METAWORLD_EXPLORER = {"stop": "goal", "least": "last", "decay_on": "every-step"}
METAWORLD_ETGL = {
    "schedule": {"warmup": 500, "warmup_acting": "actor"},
    "algo": {"actor_lr": 4e-4, "critic_lr": 1e-3, "tau": 0.01, "update_order": "actor-first"},
    "buffer": {"e_share": "authors"},
    "explorer": METAWORLD_EXPLORER,
}
METAWORLD_BASELINE = {
    "explorer": METAWORLD_EXPLORER,
    "schedule": {"warmup": 100, "update_every": 2},
    "algo": {"actor_lr": 3e-4, "critic_lr": 3e-4, "alpha_lr": 3e-4, "tau": 0.005},
}
# The sections (and their registry kinds) whose Meta-World values follow a strategy switched
# by a flag (--algo, --explore, --buffer): a value applies where the strategy has that field.
STRATEGY_OVERRIDES = {"algo": "algorithms", "explorer": "explorers", "buffer": "buffers"}
METAWORLD_DENSITY = {"name": "grid", "cell": 0.02, "origin": [-0.5, 0.0, -0.5]}
# Fetch (not in the thesis or the authors' code): the authors' manipulator grid, 0.02 m cells,
# counting the gripper where the perfect model declares it (as their Meta-World counts the
# hand), since a Fetch object stays put while a tree moves the gripper alone; the point
# robot's 0.5 cell would hold Fetch's whole workspace (the buffer model's delta is 0.02 too).
FETCH_DENSITY = {"name": "grid", "cell": 0.02}
# The families whose perfect model counts a declared point (a hand) for phi, not the goal.
HAND_DENSITY_FAMILIES = ("metaworld", "fetch")
DENSITIES = {"metaworld": METAWORLD_DENSITY, "fetch": FETCH_DENSITY}


def strategy_values(
    env: str, value_set: str = DEFAULT_VALUE_SET
) -> dict[str, dict[str, dict[str, Any]]]:
    """The thesis's settings of every strategy on ``env``, by section and strategy name;
    ``value_set`` picks between the values the text and the authors' code disagree on."""
    f = family(env)
    gdrb = VALUE_SETS[value_set]["gdrb"]
    density = DENSITIES.get(f, {"name": "grid", "cell": 0.5})
    return {
        "algo": {
            name: {k: v for k, v in algo.items() if k != "name"} for name, algo in ALGOS.items()
        },
        "explorer": {
            "gaussian": {"sigma": ACTION_NOISE[f]},
            "et-greedy": {
                "budget": ETGL_BUDGET[f],
                "decay": ETGL_DECAY[f],
                "floor": 0.01,
                "delta": BM_DELTA[f],
                "density": density,
                # phi counts the hand (authors' code) where the perfect model declares it: in
                # every preset, and wherever a flag switches epsilon_t-greedy in (ablations);
                # B_M groups on the hand there too (and phi counts it), as the authors' B_M
                # grouped on the agent's position: grouped on the achieved goal, an object
                # that stays put until touched, all of B_M is one group
                **(
                    {"density_on": "model", "group_on": "point"}
                    if f in HAND_DENSITY_FAMILIES
                    else {}
                ),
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
            "gdrb": {
                "beta_capacity": gdrb["beta_capacity"][f],
                "beta_retention": gdrb["beta_retention"],
                "e_capacity": GDRB_E_CAPACITY,
            },
        },
        "relabel": {"her": {"strategy": "future", "k": HER_K[f]}},
        "returns": {"avg-n": {"n": 8}},
    }


def strategy_defaults(
    env: str, section: str, name: str, value_set: str = DEFAULT_VALUE_SET
) -> dict[str, Any]:
    return copy.deepcopy(strategy_values(env, value_set).get(section, {}).get(name, {}))


def compose(
    env: str, updates: int, algo: str = "ddpg", value_set: str = DEFAULT_VALUE_SET, **names: str
) -> dict[str, Any]:
    """A preset's config: the named algorithm and strategies with their per-env values."""
    config: dict[str, Any] = {
        "gamma": 0.99,
        "algo": {"name": algo, **strategy_defaults(env, "algo", algo, value_set)},
        "schedule": {**SCHEDULE, "updates_per_episode": updates},
    }
    for section, name in names.items():
        config[section] = {"name": name, **strategy_defaults(env, section, name, value_set)}
    return config


class TablePreset:
    """Base of the built-in presets: strategies by name, values from the thesis tables."""

    explorer = "gaussian"
    buffer = "fifo"
    returns = "one-step"
    relabel = "none"
    algo = "ddpg"
    etgl = False
    explorer_options: ClassVar[dict[str, Any]] = {}
    schedule_options: ClassVar[dict[str, Any]] = {}
    # The value sets a config picks with ``preset_values`` (the first is the default), each
    # with what it holds.
    value_sets: ClassVar[dict[str, str]] = VALUE_SET_NOTES

    def defaults(self, env: str, value_set: str = DEFAULT_VALUE_SET) -> dict[str, Any]:
        updates = ETGL_UPDATES[family(env)] if self.etgl else DDPG_UPDATES
        config = compose(
            env,
            updates,
            algo=self.algo,
            value_set=value_set,
            explorer=self.explorer,
            buffer=self.buffer,
            returns=self.returns,
            relabel=self.relabel,
        )
        config["explorer"].update(self.explorer_options)
        if self.etgl:
            config["schedule"]["warmup"] = VALUE_SETS[value_set]["etgl_warmup"]
        config["schedule"].update(self.schedule_options)
        if family(env) == "fetch":  # the thesis's loop ends an episode at success
            config["env"] = {"end_at_success": True}
        if family(env) == "metaworld":
            for section in STRATEGY_OVERRIDES:
                config[section].update(self._metaworld_values(section, config[section]["name"]))
            _metaworld_settings(config, self._metaworld())
        return config

    def strategy_defaults(
        self, env: str, section: str, name: str, value_set: str = DEFAULT_VALUE_SET
    ) -> dict[str, Any]:
        values = strategy_defaults(env, section, name, value_set)
        if section in STRATEGY_OVERRIDES and family(env) == "metaworld":  # (after --algo too)
            values.update(self._metaworld_values(section, name))
        return values

    def _metaworld(self) -> dict[str, dict[str, Any]]:
        return METAWORLD_ETGL if self.etgl else METAWORLD_BASELINE

    def _metaworld_values(self, section: str, name: str) -> dict[str, Any]:
        """The preset's Meta-World values of ``section`` that strategy ``name`` has fields for."""
        fields = registry.get(STRATEGY_OVERRIDES[section], name).config_model.model_fields
        return {k: v for k, v in self._metaworld().get(section, {}).items() if k in fields}


def _metaworld_settings(config: dict[str, Any], settings: dict[str, dict[str, Any]]) -> None:
    """The authors' Meta-World schedule on a composed preset (its strategies' values come
    through ``strategy_defaults``, so flags that switch a strategy keep them)."""
    config["schedule"].update(METAWORLD_SCHEDULE)
    config["schedule"].update(settings["schedule"])
