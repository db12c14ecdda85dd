"""The thesis's ablation studies, registered under ``etgl.studies`` (``etgl ablate --study``).

Every variant is a config difference from a base preset. A component switched in by name takes
that strategy's per-environment values from the base preset (Tables 5.2-5.3: epsilon_t-greedy
gets N = 20 / 40 and its decay; GDRB its capacities), and everything else stays the base's
(DDPG + one component keeps DDPG's 20 updates per episode; ETGL keeps its 10, 20 on
Point-push).

Studies (``--study``):

- ``components`` (Fig 5.5, and beyond it, leave-one-out): DDPG alone; DDPG plus one component
  at a time: epsilon_t-greedy with the perfect model, with the replay-buffer model B_M, GDRB,
  longest n-step returns; the full method (ETGL-DDPG with the perfect model, ``etgl-model``);
  and the full method with each component left out (epsilon_t-greedy -> Gaussian noise, GDRB
  -> FIFO of 1e6, longest n-step -> one-step TD), which says what each part is worth inside
  the whole, as single additions cannot.
- ``returns`` (Fig 5.6): longest n-step vs avg-8 (MMDDPG's mean of the 1..8-step targets)
  inside ETGL-DDPG with the perfect model.
- ``retention``: GDRB's D_beta retention inside ETGL-DDPG: FIFO (the presets' default, the
  recent window the authors' code keeps), reservoir (Table 5.2's reading) and random
  eviction (the authors' code), each at the preset's D_beta capacity.
"""

from __future__ import annotations

from etgl_cli.experiments.methods import Method, Study

SOURCE = "etgl ablate"  # where a variant comes from, in plans


def _variant(name: str, description: str, **data: object) -> Method:
    return Method(name, dict(data), description, SOURCE)


DDPG = _variant("ddpg", "DDPG alone (Table 5.3)", preset="ddpg")
FULL = _variant(
    "etgl-model",
    "ETGL-DDPG, perfect model: epsilon_t-greedy + GDRB + longest n-step (Table 5.2)",
    preset="etgl-model",
)
COMPONENTS = [
    DDPG,
    _variant(
        "ddpg+et-greedy:env",
        "DDPG + epsilon_t-greedy (perfect model)",
        preset="ddpg",
        explorer={"name": "et-greedy", "model": "env"},
    ),
    _variant(
        "ddpg+et-greedy:buffer",
        "DDPG + epsilon_t-greedy (replay-buffer model B_M)",
        preset="ddpg",
        explorer={"name": "et-greedy", "model": "buffer"},
    ),
    _variant("ddpg+gdrb", "DDPG + GDRB", preset="ddpg", buffer={"name": "gdrb"}),
    _variant(
        "ddpg+longest", "DDPG + longest n-step returns", preset="ddpg", returns={"name": "longest"}
    ),
    FULL,
    _variant(
        "etgl-without-et-greedy",
        "ETGL-DDPG with Gaussian action noise instead of epsilon_t-greedy",
        preset="etgl-model",
        explorer={"name": "gaussian"},
    ),
    _variant(
        "etgl-without-gdrb",
        "ETGL-DDPG with a FIFO buffer instead of GDRB",
        preset="etgl-model",
        buffer={"name": "fifo"},
    ),
    _variant(
        "etgl-without-longest",
        "ETGL-DDPG with one-step TD targets instead of longest n-step",
        preset="etgl-model",
        returns={"name": "one-step"},
    ),
]
RETURNS = [
    FULL,
    _variant(
        "etgl-avg-8",
        "ETGL-DDPG with avg-8 (mean of the 1..8-step targets, MMDDPG) instead of longest",
        preset="etgl-model",
        returns={"name": "avg-n", "n": 8},
    ),
]
RETENTION = [
    FULL,
    _variant(
        "etgl-beta-reservoir",
        "ETGL-DDPG, GDRB's D_beta a reservoir (Table 5.2's reading) instead of FIFO",
        preset="etgl-model",
        buffer={"beta_retention": "reservoir"},
    ),
    _variant(
        "etgl-beta-random",
        "ETGL-DDPG, GDRB's D_beta evicting random episodes (the authors' code)",
        preset="etgl-model",
        buffer={"beta_retention": "random"},
    ),
]


COMPONENTS_STUDY = Study("components", "Fig 5.5 and leave-one-out", COMPONENTS, default=True)
RETURNS_STUDY = Study("returns", "Fig 5.6: longest n-step vs avg-8", RETURNS)
RETENTION_STUDY = Study("retention", "GDRB D_beta retention: reservoir, FIFO, random", RETENTION)
