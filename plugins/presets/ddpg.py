"""Presets of the DDPG baselines (thesis Table 5.3): DDPG and its variants."""

from __future__ import annotations

from etgl_plugins.presets.tables import TablePreset


class DDPGPreset(TablePreset):
    """DDPG: Gaussian noise, FIFO buffer of 1e6, one-step TD, 20 updates per episode."""


class DDPGHERPreset(TablePreset):
    """DDPG + HER (future, k = 5 Wall-maze / 4 MuJoCo), FIFO 1e6, one-step TD."""

    relabel = "her"


class DDPGCountPreset(TablePreset):
    """DDPG + count-based intrinsic reward (Eq. 3.2; beta 25 / 5), Gaussian noise, one-step TD."""

    explorer = "count-bonus"


class DDPGEZPreset(TablePreset):
    """DDPG + epsilon_z-greedy (uniform z on 1..N; N = 10 Wall-maze / 15 MuJoCo)."""

    explorer = "ez-greedy"


class MMDDPGPreset(TablePreset):
    """MMDDPG: DDPG with the mean of the 1..8-step targets (avg-8, Meng et al. 2020)."""

    returns = "avg-n"
