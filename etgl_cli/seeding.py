"""Random streams: one per component, spawned from the run seed by a stable key.

Keying by name (not by spawn order) means switching one component on in an ablation never
shifts the draws of the others, and each component restores its own stream on resume.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np


def stream_key(name: str) -> int:
    """A stable 32-bit key for a component name (Python's ``hash`` is salted per process)."""
    return int.from_bytes(hashlib.blake2b(name.encode(), digest_size=4).digest(), "little")


def component_rng(seed: int, name: str) -> np.random.Generator:
    """The generator of component ``name`` in a run seeded with ``seed``."""
    return np.random.Generator(
        np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(stream_key(name),)))
    )


def component_seed(seed: int, name: str) -> int:
    """An integer seed for libraries that want one (gymnasium ``reset``, torch)."""
    seq = np.random.SeedSequence(seed, spawn_key=(stream_key(name),))
    return int(seq.generate_state(1, dtype=np.uint32)[0])


def generator_state(rng: np.random.Generator) -> dict[str, Any]:
    return rng.bit_generator.state


def set_generator_state(rng: np.random.Generator, state: dict[str, Any]) -> None:
    rng.bit_generator.state = state
