"""Presets of ETGL-DDPG (thesis Table 5.2): epsilon_t-greedy + GDRB + longest n-step returns."""

from __future__ import annotations

from typing import Any, ClassVar

from etgl_plugins.presets.tables import TablePreset


class ETGLPreset(TablePreset):
    explorer = "et-greedy"
    buffer = "gdrb"
    returns = "longest"
    etgl = True


class ETGLModelPreset(ETGLPreset):
    """ETGL-DDPG with the perfect model: trees grown on the simulator from saved states."""

    explorer_options: ClassVar[dict[str, Any]] = {"model": "env"}


class ETGLBufferPreset(ETGLPreset):
    """ETGL-DDPG with the replay-buffer model B_M (model-free; delta grouping)."""

    explorer_options: ClassVar[dict[str, Any]] = {"model": "buffer"}


class ETGLRealtimePreset(ETGLPreset):
    """ETGL-DDPG with real-time trees grown in the real env (reversible envs only)."""

    explorer_options: ClassVar[dict[str, Any]] = {"model": "realtime"}


class ETGLModelHERPreset(ETGLModelPreset):
    """ETGL-DDPG with the perfect model and HER relabelling (Fetch, where HER is the reference)."""

    relabel = "her"
