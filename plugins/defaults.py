"""The defaults the built-in plugins declare for the core (``etgl.defaults`` entry points): the
preset and env a run uses when none is given, and ``etgl compare``'s methods (thesis Figs
5.2-5.3: ETGL-DDPG with both models, DDPG, DDPG + HER, DDPG + intrinsic motivation, DDPG +
epsilon_z-greedy, SAC)."""

PRESET = "etgl-model"
ENV = "wallmaze"
COMPARE_METHODS = "etgl-model,etgl-buffer,ddpg,ddpg-her,ddpg-count,ddpg-ez,sac"

# `etgl COMMAND --help`'s examples ("" is `etgl --help`); tests/test_describe.py runs them.
EXAMPLES = {
    "": [
        "etgl train --config examples/configs/quickstart-umaze.toml",
        "etgl strategies et-greedy",
    ],
    "train": [
        "etgl train --config examples/configs/quickstart-umaze.toml",
        "etgl train --env wallmaze --explore ez-greedy --quick --frames 1M --seed 1",
        "etgl train --config examples/configs/quickstart-umaze.toml --seeds 0..9 --out runs/pop",
    ],
    "coverage": [
        "etgl coverage --env wallmaze --budget 5..50 --pure --seeds 0..2",
        "etgl coverage --env umaze --budget 20,40 --frames 1000000 --workers 2",
    ],
    "ablate": [
        "etgl ablate --env umaze --quick --dry-run",
        "etgl ablate --env wallmaze --study returns --n-seeds 10 --workers 8",
    ],
    "compare": [
        "etgl compare --env wallmaze-s2 --quick --methods etgl-model,etgl-buffer,ddpg",
        "etgl compare --env umaze --executor ray --ray-address auto",
        "etgl compare --env wallmaze --methods ddpg,td3 --seeds 0..9 --population 5",
    ],
    "report": ["etgl report runs/compare-umaze-1a2b3c4d --at 1M,3M,6M --html"],
    "plot": ["etgl plot runs/compare-umaze-1a2b3c4d --stat iqm --format pdf"],
    "evaluate": [
        "etgl evaluate runs/umaze-etgl-model-s0-20261216-120000 --episodes 100",
        "etgl evaluate runs/umaze-etgl-model-s0-20261216-120000 --video agent.mp4",
        "etgl evaluate runs/compare-umaze-1a2b3c4d --actor online --seed 1",
    ],
    "export": ["etgl export runs/umaze-etgl-model-s0-20261216-120000 --checkpoint best"],
    "strategies": [
        "etgl strategies explorers",
        "etgl strategies et-greedy --preset etgl-buffer",
    ],
    "envs": ["etgl envs", "etgl envs show umaze --png umaze.png"],
    "envs show": ["etgl envs show wallmaze-s2 --png wallmaze-s2.png"],
}
