"""``etgl coverage``'s built-in explorers and the thesis's Table 5.6 (registered under
``etgl.coverage``).

- ``et-greedy:env`` / ``et-greedy:buffer`` / ``et-greedy:realtime``: the preset ``etgl-model``
  / ``etgl-buffer`` / ``etgl-realtime`` (epsilon_t-greedy with the perfect model, the
  replay-buffer model B_M, real-time trees), N = the tree budget ``explorer.budget``;
- ``ez-greedy``: the ETGL agent of ``etgl-model`` (GDRB, longest n-step returns, its updates)
  with the explorer switched to epsilon_z-greedy and its per-env settings, N = the longest
  option ``explorer.budget`` (uniform duration on 1..N, thesis 5.3). The agent around the
  explorer is the same as et-greedy's, so a column differs from another only by its explorer.
"""

from __future__ import annotations

from etgl_cli.experiments.catalogue import CoverageCatalogue, ExplorerChoice

THESIS_BUDGETS = (5, 10, 15, 20, 25, 30, 35, 40, 45, 50)


def _column(*values: float) -> dict[int, float]:
    return dict(zip(THESIS_BUDGETS, values, strict=True))


# Table 5.6 of the thesis ("Analysis of the impact of budget N on environment coverage"), by
# environment, explorer label and budget N.
THESIS_TABLE_5_6: dict[str, dict[str, dict[int, float]]] = {
    "wallmaze": {
        "ez-greedy": _column(0.36, 0.38, 0.34, 0.30, 0.28, 0.27, 0.25, 0.24, 0.22, 0.22),
        "et-greedy:env": _column(0.76, 0.97, 0.65, 0.83, 1, 1, 1, 1, 1, 1),
        "et-greedy:buffer": _column(0.56, 0.74, 1, 1, 1, 1, 1, 1, 1, 1),
    },
    "umaze": {
        "ez-greedy": _column(0.55, 0.91, 0.85, 0.84, 0.86, 0.83, 0.82, 0.82, 0.85, 0.79),
        "et-greedy:env": _column(0.94, 0.91, 0.94, 0.94, 0.95, 0.97, 0.95, 0.97, 0.96, 0.97),
        "et-greedy:buffer": _column(0.51, 0.65, 0.79, 0.83, 0.76, 0.85, 0.82, 0.70, 0.75, 0.69),
    },
    "pointpush": {
        "ez-greedy": _column(0.36, 0.38, 0.39, 0.40, 0.40, 0.39, 0.40, 0.40, 0.41, 0.40),
        "et-greedy:env": _column(0.40, 0.41, 0.42, 0.48, 0.47, 0.51, 0.53, 0.55, 0.64, 0.73),
        "et-greedy:buffer": _column(0.35, 0.33, 0.34, 0.34, 0.35, 0.34, 0.37, 0.35, 0.36, 0.37),
    },
}

THESIS_COVERAGE = CoverageCatalogue(
    explorers=[
        ExplorerChoice(
            "et-greedy:env", "etgl-model", None, "epsilon_t-greedy, perfect model (etgl-model)"
        ),
        ExplorerChoice(
            "et-greedy:buffer",
            "etgl-buffer",
            None,
            "epsilon_t-greedy, replay-buffer model B_M (etgl-buffer)",
        ),
        ExplorerChoice(
            "et-greedy:realtime",
            "etgl-realtime",
            None,
            "epsilon_t-greedy, real-time trees, reversible envs (etgl-realtime)",
        ),
        ExplorerChoice(
            "ez-greedy",
            "etgl-model",
            "ez-greedy",
            "epsilon_z-greedy, uniform duration 1..N (etgl-model's agent)",
        ),
    ],
    defaults=["et-greedy:env", "et-greedy:buffer", "ez-greedy"],
    reference=THESIS_TABLE_5_6,
    reference_label="thesis",
    reference_source=(
        "Table 5.6 (thesis section 5.3): coverage after 1M training frames of the learning "
        "agent, K of Table 5.5; seeds not stated"
    ),
)
