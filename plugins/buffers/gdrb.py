"""GDRB: goal-conditioned dual replay buffer (thesis 4.4, Eq. 4.2).

Two storages and a batch split. D_beta receives every episode (its retention, see
``retention.py``: reservoir, the thesis's reading of Table 5.2; FIFO, which thesis 4.4 reports
works similarly; or random eviction, the authors' code); D_e keeps the episodes that reached
the goal (FIFO, smaller). Of the C mini-batches of one update phase

    n_beta = min(C, max(floor(tau_beta * C), 1)),   n_e = C - n_beta,
    tau_e = progress,   tau_beta = 1 - tau_e

come from D_beta and D_e respectively (D_beta's first); all C come from D_beta while D_e is
empty (and all from D_e in the degenerate case of an empty D_beta). Each ``Sample`` names
its storage in ``source`` ("D_beta" or "D_e"); sampling within a storage is uniform over
its transitions.

Episode start, termination and truncation: an episode is stored whole in D_beta (if its
retention keeps it) and, when ``success`` is set, also in D_e. ``success`` is the episode's
verdict by its env's rule, the one evaluation uses (``etgl_cli/episodes.py``): by default
``info["is_success"]`` at the last step, so on the built-in envs termination at the goal; a
continuing gym task (which never terminates) counts an episode whose time ran out at the goal,
an env declaring ``success_at_any_step`` (Meta-World) one that succeeded at any step, and a
failure termination (terminated, not is_success) never enters D_e. Windows
read only within an episode of one storage.

Capacities: Table 5.2 gives D_beta 5e5 transitions (Wall-maze, U-maze; the default) and 1e6
(Point-push), D_e 5e4; the authors' Wall-maze code keeps a D_beta ("memory") of 5e5
transitions, a deque shuffled every 2.5e5 pushes (1e6 / 5e5 in their later code), so a full
one drops a random transition and keeps mostly recent data: ``--set
buffer.beta_retention=random``. The presets' "fidelity" values (``preset_values``) keep a
recent window too, with FIFO and 1e6, the setting measured to reproduce Fig 5.2a here.

Deviations from the thesis: tau_e = n / M with episode n of M is replaced by frames done /
total frames (the loop's ``progress``; M is not known in advance when episodes end early);
the floor allows 1e-9 of slack so that e.g. (1 - 0.8) * 10 counts as 2, not 1.999...; D_beta
keeps whole episodes, so its reservoir keeps each transition with about (not exactly) equal
probability (``reservoir.py``), and random eviction draws whole episodes, uniformly
(``retention.py`` says why that, not by length, matches a random transition).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_cli.protocols import Sample
from etgl_cli.seeding import generator_state, set_generator_state
from etgl_cli.storage import Episode
from etgl_plugins.buffers.episodes import evict_oldest_until_fits, split_sample, storage_for
from etgl_plugins.buffers.retention import RetentionName, make_retention

if TYPE_CHECKING:
    from etgl_cli.build import BuildContext

# The defaults are the presets' (their "fidelity" value set, the authors' later code); the
# thesis text's Table 5.2 reading is beta_capacity 5e5 with a reservoir (``preset_values =
# "thesis-text"``). plugins/presets/tables.py takes these two constants from here.
DEFAULT_BETA_CAPACITY = 1_000_000
DEFAULT_BETA_RETENTION: RetentionName = "fifo"


class GDRBConfig(ConfigModel):
    beta_capacity: int = Field(
        DEFAULT_BETA_CAPACITY,
        ge=1,
        description="Capacity of D_beta (every episode) in transitions: 1e6 (the presets' "
        "fidelity values, Table 5.2 Point-push, the authors' later code) or 5e5 (thesis Table "
        "5.2, Wall-maze and U-maze, and the authors' Wall-maze code).",
    )
    beta_retention: RetentionName = Field(
        DEFAULT_BETA_RETENTION,
        description="Retention of D_beta: fifo (oldest out; thesis 4.4 reports it works "
        "similarly; the presets' fidelity values), reservoir (thesis Table 5.2's reading: "
        "every transition of training kept about equally likely) or random (the authors' "
        "code, a deque shuffled every half capacity of pushes: a full D_beta evicts "
        "uniformly random whole episodes, keeping mostly recent data).",
    )
    e_capacity: int = Field(
        50_000, ge=1, description="Capacity of D_e (successful episodes, FIFO) in transitions."
    )
    e_share: Literal["thesis", "authors"] = Field(
        "thesis",
        description="How many of the C batches D_e gives: thesis (Eq. 4.2: "
        "C - max(floor((1 - progress) C), 1), so one from the first success) or authors (their "
        "code: floor(progress C), none before a tenth of the run with C = 10).",
    )


def gdrb_split(count: int, progress: float, e_share: str = "thesis") -> int:
    """How many of ``count`` mini-batches come from D_beta (Eq. 4.2, tau_e = progress; or the
    authors' code, ``floor(progress * count)`` from D_e)."""
    progress = min(max(progress, 0.0), 1.0)
    if e_share == "authors":
        return count - math.floor(progress * count + 1e-9)
    return min(count, max(math.floor((1.0 - progress) * count + 1e-9), 1))


class GDRBuffer:
    """Dual buffer: all episodes (reservoir, fifo or random) and successful ones, by progress."""

    Config = GDRBConfig

    def __init__(self, config: GDRBConfig, ctx: BuildContext) -> None:
        self.config = config
        self.beta = storage_for(ctx, config.beta_capacity)
        self.e = storage_for(ctx, config.e_capacity)
        self.rng = ctx.rng("buffer")
        self.retention = make_retention(config.beta_retention, self.beta, self.rng)

    def add_episode(self, episode: Episode) -> None:
        self.retention.add(episode)
        if episode.success:
            evict_oldest_until_fits(self.e, len(episode))
            self.e.insert(episode)

    def sample_batches(self, count: int, batch_size: int, progress: float) -> list[Sample]:
        if not len(self.e):
            n_beta = count
        elif not len(self.beta):  # only when beta_capacity is below an episode's length
            n_beta = 0
        else:
            n_beta = gdrb_split(count, progress, self.config.e_share)
        return split_sample(
            (self.beta, "D_beta"), (self.e, "D_e"), n_beta, count, self.rng, batch_size
        )

    def feedback(self, sample: Sample, td_error: Any) -> None:
        pass

    def __len__(self) -> int:
        return len(self.beta) + len(self.e)

    def state_dict(self) -> dict[str, Any]:
        return {
            "beta": self.beta.state_dict(),
            "e": self.e.state_dict(),
            "retention": self.retention.state_dict(),
            "rng": generator_state(self.rng),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.beta.load_state_dict(state["beta"])
        self.e.load_state_dict(state["e"])
        # FIFO checkpoints written before retentions were shared hold no "retention"
        self.retention.load_state_dict(state.get("retention", {}))
        set_generator_state(self.rng, state["rng"])
