"""Presets on TD3 and SAC as the base algorithm: the baselines and ETGL on each.

- ``sac``: thesis Table 5.1 (batch 128, an update every 12 stored frames, warm-up 2e5,
  FIFO buffer of 1e6, lr 3e-4, tau 5e-3, gamma 0.99) with the table's per-environment action
  noise N(0, 0.2) (Wall-maze) / N(0, (0.3, 0.05)) (MuJoCo) through the ``gaussian`` explorer.
  SAC's policy is stochastic: the explorer receives SAC's behaviour policy, so the noise is
  added to an action *sampled* from pi (as Stable-Baselines3 applies ``action_noise`` to SAC),
  then clipped to the action box; evaluation uses the mean action. ``--set
  explorer.sigma=0`` leaves SAC's own sampling alone.
- ``td3``: Table 5.3's DDPG-variant values (actor lr 1e-4, critic lr 1e-3, tau 0.01, 20
  updates per episode, Gaussian noise per env, FIFO 1e6, one-step TD) plus TD3's standard
  target-policy smoothing N(0, 0.2) clipped to 0.5 (half-widths of the action box) and a
  policy delay of 2 (Fujimoto et al. 2018).
- ``etgl-sac`` / ``etgl-td3``: ETGL's components (epsilon_t-greedy with the perfect model,
  GDRB, longest n-step returns; Table 5.2's budget, decay and buffer sizes) on that base.
  ``etgl-td3`` updates as ETGL-DDPG does (Table 5.2: 10 per episode, 20 on Point-push);
  ``etgl-sac`` keeps SAC's schedule (an update every 12 frames). epsilon_t-greedy's greedy
  steps take SAC's mean action (see ``sac.py``).

Not in the thesis: TD3 and the ETGL-on-SAC/TD3 combinations (the authors' release runs TD3).
"""

from __future__ import annotations

from typing import Any, ClassVar

from etgl_plugins.presets.etgl import ETGLModelPreset
from etgl_plugins.presets.tables import SAC_UPDATE_EVERY, TablePreset


class TD3Preset(TablePreset):
    """TD3: Table 5.3's DDPG values, smoothing noise 0.2 clipped 0.5, policy delay 2."""

    algo = "td3"


class SACPreset(TablePreset):
    """SAC (Table 5.1): batch 128, an update every 12 frames, lr 3e-4, tau 5e-3, noise per env."""

    algo = "sac"
    schedule_options: ClassVar[dict[str, Any]] = {"update_every": SAC_UPDATE_EVERY}


class ETGLTD3Preset(ETGLModelPreset):
    """ETGL-TD3: epsilon_t-greedy (perfect model) + GDRB + longest n-step on TD3."""

    algo = "td3"


class ETGLSACPreset(ETGLModelPreset):
    """ETGL-SAC: epsilon_t-greedy (perfect model) + GDRB + longest n-step on SAC (Table 5.1)."""

    algo = "sac"
    schedule_options: ClassVar[dict[str, Any]] = {"update_every": SAC_UPDATE_EVERY}
