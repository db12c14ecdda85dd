"""Reservoir replay: every transition ever seen is kept with about equal probability.

Vitter's Algorithm R (1985) keeps a uniform random subset of a stream; so does giving every
item an i.i.d. uniform key and keeping the ``capacity`` smallest. That random-key form is
adapted here to whole episodes (design.md section 4: windows must never read an evicted
transition), with capacity counted in transitions:

    every episode e offered gets a key u_e ~ U(0, 1), drawn when it arrives;
    the storage holds the longest prefix, in order of increasing key, of all episodes seen
    so far whose total length fits the capacity.

Streaming, this is: remember ``threshold`` = the smallest key ever evicted or rejected. A new
episode with key u >= threshold is rejected (a key before it already failed to fit). Otherwise
it joins, and episodes are evicted largest key first (the new one included, should its key
be the largest) until the rest fits; ``threshold`` becomes the smallest key dropped.

Why it is uniform. A transition is kept iff its episode is. Keys are i.i.d. and drawn
independently of an episode's length and arrival time, and the kept set is a function of the
*set* of (key, length) pairs only, not of the order in which they came, so the probability
that an episode is kept does not depend on when it was inserted (exactly). Nor does it
depend on its length, up to the boundary: an episode of length L is kept iff the episodes of
smaller key plus itself fit, so P(kept) ~ (capacity - L) / n for n transitions seen; long
episodes are disfavoured by at most horizon / capacity relatively (1e-4 at 1e6 transitions and
a 100-step horizon). Until the storage is first full every episode is kept, as in Algorithm R.
Once full, it holds more than capacity - horizon transitions. "Fits" is the storage's
``fits``, which also counts its 32-row pages; with episodes much shorter than a page the page
limit binds first (fewer transitions are kept), and the argument above still holds. An
episode longer than the capacity is skipped without taking part.

Why not the obvious adaptations. Accepting an episode with probability capacity / n and
evicting episodes drawn with probability proportional to their length evicts each transition
with probability proportional to its episode's length, so short episodes survive far longer
(in a simulation with lengths 1..10, a 1-step episode was kept 15x as often as a 10-step one);
evicting episodes uniformly until the new one fits stops early on a long one and so hits long
episodes more often, and both keep the storage below capacity, which favours new episodes.

Episode start, termination and truncation play no part in retention: an episode is stored
whole, with its ``terminated`` flags and its ``truncated`` bit, and sampling is uniform over
the stored transitions (windows read only within an episode).

Deviation from Algorithm R: whole episodes instead of single transitions (above); the
transition-level reservoir keeps exactly ``capacity`` transitions.
"""

from __future__ import annotations

from pydantic import Field

from etgl_cli.config import ConfigModel
from etgl_plugins.buffers.retention import RetentionBuffer


class ReservoirConfig(ConfigModel):
    capacity: int = Field(1_000_000, ge=1, description="Capacity in transitions.")


class ReservoirBuffer(RetentionBuffer):
    """Reservoir retention over whole episodes (every transition kept equally likely)."""

    Config = ReservoirConfig
    retention_name = "reservoir"
