"""Episode storage: whole episodes in paged arrays, read through windows (design.md 3-4).

Returns are computed when a batch is sampled, so storage keeps every transition of an episode
with its position in the episode. Retention evicts whole episodes (capacity is still counted
in transitions), so a window t..t+k never reads an evicted transition.

Layout: rows live in fixed-size pages of ``page`` rows (a power of two). An episode occupies
``ceil(length / page)`` pages, not necessarily adjacent, listed in its row of the page table.
Evicting an episode frees its pages for any later episode, so FIFO and reservoir retention
(and any policy that evicts from the middle) share one storage with no compaction.
Slot ``s`` is row ``s % page`` of page ``s // page``. Arrays are allocated with ``np.zeros``,
whose untouched memory the OS never commits, so a 1e6-transition storage costs only what
is written; ``EpisodeStorage`` still checks at construction that it would fit in memory once
full (``storage_bytes``), so a capacity too large fails before the run starts, not hours in.

Segments. An episode may hold steps the loop did not store (real-time tree traversal steps,
``ActionChoice.stored=False``): the stored steps on either side of them are not consecutive,
so ``next_obs[t] != obs[t + 1]`` there. The loop calls ``EpisodeBuilder.cut()`` at every
unstored step; the episode is then a sequence of segments of consecutive steps, and every
window stays inside its segment: ``remaining(slot)`` counts the steps to the end of the
slot's segment, so n-step and longest windows end at a cut and bootstrap from the last
stored step's ``next_obs`` (its true next state) with gamma^k, as at a time-limit truncation.
The stored episode stays one episode: retention, buffers that count episodes, GDRB's
success routing (``success`` is the episode's) and HER's ``future`` goals (any later achieved
goal of the episode, across cuts: the agent did reach it later) are unchanged. A step that
terminates is always the episode's last, so a segment ended by a cut never terminates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from etgl_cli.errors import check_memory
from etgl_cli.protocols import Obs


@dataclass
class Episode:
    """One finished episode, as the loop hands it to a buffer (arrays of equal length L)."""

    obs: np.ndarray  # [L, obs_dim]
    achieved: np.ndarray  # [L, goal_dim]
    desired: np.ndarray  # [L, goal_dim]
    action: np.ndarray  # [L, act_dim]
    reward: np.ndarray  # [L]
    next_obs: np.ndarray  # [L, obs_dim]
    next_achieved: np.ndarray  # [L, goal_dim]
    terminated: np.ndarray  # [L] bool; True only on a terminal step
    truncated: bool  # the episode was cut by the time limit (bootstrap from its end)
    success: bool  # the goal was reached (GDRB's D_e keeps these)
    exploratory: np.ndarray | None = None  # [L] bool; RS-DRB routes these
    cut: np.ndarray | None = None  # [L] bool; True where unstored steps follow: windows end

    def __len__(self) -> int:
        return len(self.reward)


class EpisodeBuilder:
    """Collects one episode's transitions into preallocated arrays (no per-step allocation).

    The loop calls ``append`` for every stored step and ``cut`` for every step it does not
    store, so that no window runs across the gap (see "Segments" above).
    """

    def __init__(self, obs_dim: int, goal_dim: int, act_dim: int, horizon: int) -> None:
        self.horizon = horizon
        self._obs = np.zeros((horizon, obs_dim), np.float32)
        self._achieved = np.zeros((horizon, goal_dim), np.float32)
        self._desired = np.zeros((horizon, goal_dim), np.float32)
        self._action = np.zeros((horizon, act_dim), np.float32)
        self._reward = np.zeros(horizon, np.float32)
        self._next_obs = np.zeros((horizon, obs_dim), np.float32)
        self._next_achieved = np.zeros((horizon, goal_dim), np.float32)
        self._terminated = np.zeros(horizon, bool)
        self._exploratory = np.zeros(horizon, bool)
        self._cut = np.zeros(horizon, bool)
        self.length = 0

    def reset(self) -> None:
        self.length = 0

    def cut(self) -> None:
        """A step was not stored: the last stored step ends its segment (a no-op before the
        first stored step, and for a run of unstored steps after the first)."""
        if self.length:
            self._cut[self.length - 1] = True

    def append(
        self,
        obs: Obs,
        action: np.ndarray,
        reward: float,
        next_obs: Obs,
        terminated: bool,
        exploratory: bool = False,
    ) -> None:
        i = self.length
        if i == self.horizon:
            raise RuntimeError(
                f"episode longer than the environment's horizon ({self.horizon} steps)"
            )
        self._obs[i] = obs["observation"]
        self._achieved[i] = obs["achieved_goal"]
        self._desired[i] = obs["desired_goal"]
        self._action[i] = action
        self._reward[i] = reward
        self._next_obs[i] = next_obs["observation"]
        self._next_achieved[i] = next_obs["achieved_goal"]
        self._terminated[i] = terminated
        self._exploratory[i] = exploratory
        self._cut[i] = False
        self.length = i + 1

    def finish(self, truncated: bool, success: bool) -> Episode:
        n = self.length
        return Episode(
            obs=self._obs[:n].copy(),
            achieved=self._achieved[:n].copy(),
            desired=self._desired[:n].copy(),
            action=self._action[:n].copy(),
            reward=self._reward[:n].copy(),
            next_obs=self._next_obs[:n].copy(),
            next_achieved=self._next_achieved[:n].copy(),
            terminated=self._terminated[:n].copy(),
            truncated=truncated,
            success=success,
            exploratory=self._exploratory[:n].copy(),
            cut=self._cut[:n].copy(),
        )


def segment_ends(length: int, cut: np.ndarray | None) -> np.ndarray:
    """For each step t of an episode: one past the last step of its segment (int64 [L]).

    ``cut[t]`` ends a segment after step t; the episode's end ends the last one.
    """
    ends = np.flatnonzero(cut[: length - 1]) + 1 if cut is not None else np.zeros(0, np.int64)
    bounds = np.append(ends, length).astype(np.int64)
    return bounds[np.searchsorted(bounds, np.arange(length), side="right")]


def storage_bytes(capacity: int, obs_dim: int, goal_dim: int, act_dim: int, horizon: int) -> int:
    """Memory of an ``EpisodeStorage`` once every row and episode slot has been written."""
    storage = _Layout(capacity, horizon, PAGE)
    row = 4 * (2 * obs_dim + 3 * goal_dim + act_dim + 1) + 2 + 8 * len(_SLOT_INDEX_FIELDS)
    episode = 8 * storage.pages_per_episode + 8 + 1 + 1 + 8
    return storage.rows * row + storage.num_pages * episode


_ROW_FIELDS = (
    "obs",
    "achieved",
    "desired",
    "action",
    "reward",
    "next_obs",
    "next_achieved",
    "terminated",
    "exploratory",
)
# Per-slot int64 arrays besides the rows: owner episode, step, segment end, live position;
# plus the dense ``live`` array of the same length.
_SLOT_INDEX_FIELDS = ("slot_episode", "slot_step", "slot_end", "live_pos", "live")
PAGE = 16
"""Rows per page of an ``EpisodeStorage`` (any power of two: slots are split by shift and mask)."""


@dataclass(frozen=True)
class _Layout:
    """How many pages and rows a storage of ``capacity`` transitions allocates."""

    capacity: int
    horizon: int
    page: int

    @property
    def pages_per_episode(self) -> int:
        return -(-self.horizon // self.page)

    @property
    def num_pages(self) -> int:
        # Short episodes waste up to a page each: enough pages for the capacity plus one page
        # per 8 transitions keeps transitions, not pages, the binding limit for episodes of
        # 8 steps or more on average (untouched pages cost no memory).
        capacity, page = self.capacity, self.page
        return -(-capacity // page) + -(-capacity // 8) + self.pages_per_episode

    @property
    def rows(self) -> int:
        return self.num_pages * self.page


_EPISODE_FIELDS = (
    "episode_pages",
    "episode_length",
    "episode_truncated",
    "episode_success",
    "order",
)


class EpisodeStorage:
    """Paged storage of whole episodes with O(1) uniform sampling over live transitions.

    ``insert`` needs room (``fits``); retention policies call ``evict`` first. Episodes are
    identified by a recycled episode slot ``ep``; ``order[ep]`` is the insertion counter.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        goal_dim: int,
        act_dim: int,
        horizon: int,
        page: int = PAGE,
    ) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        if page < 1 or page & (page - 1):
            raise ValueError(f"page must be a power of two, got {page}")
        check_memory(
            storage_bytes(capacity, obs_dim, goal_dim, act_dim, horizon),
            f"A replay storage of {capacity:,} transitions",
            "use a smaller buffer capacity",
        )
        self.capacity = capacity
        self.horizon = horizon
        self.page = page
        self._page_shift = page.bit_length() - 1  # slot // page and % page by shift and mask
        self.dims = (obs_dim, goal_dim, act_dim)
        layout = _Layout(capacity, horizon, page)
        self.pages_per_episode = layout.pages_per_episode
        self.num_pages = layout.num_pages
        rows = layout.rows
        self.obs = np.zeros((rows, obs_dim), np.float32)
        self.achieved = np.zeros((rows, goal_dim), np.float32)
        self.desired = np.zeros((rows, goal_dim), np.float32)
        self.action = np.zeros((rows, act_dim), np.float32)
        self.reward = np.zeros(rows, np.float32)
        self.next_obs = np.zeros((rows, obs_dim), np.float32)
        self.next_achieved = np.zeros((rows, goal_dim), np.float32)
        self.terminated = np.zeros(rows, bool)
        self.exploratory = np.zeros(rows, bool)
        self.slot_episode = np.full(rows, -1, np.int64)
        self.slot_step = np.zeros(rows, np.int64)
        self.slot_end = np.zeros(rows, np.int64)  # one past the slot's segment's last step
        max_episodes = self.num_pages
        self.episode_pages = np.zeros((max_episodes, self.pages_per_episode), np.int64)
        self.episode_length = np.zeros(max_episodes, np.int64)
        self.episode_truncated = np.zeros(max_episodes, bool)
        self.episode_success = np.zeros(max_episodes, bool)
        self.order = np.full(max_episodes, -1, np.int64)
        self.free_pages = list(range(self.num_pages - 1, -1, -1))
        self.free_episodes = list(range(max_episodes - 1, -1, -1))
        # Live slots in a dense array (swap-remove on eviction) for O(1) uniform sampling.
        self.live = np.zeros(rows, np.int64)
        self.live_pos = np.full(rows, -1, np.int64)
        self.size = 0  # live transitions
        self.inserted = 0  # episodes ever inserted
        self.high_water = 0  # pages ever touched, for compact checkpoints
        self.episode_high_water = 0  # episode slots ever used, likewise

    # ------------------------------------------------------------------ bookkeeping

    def __len__(self) -> int:
        return self.size

    @property
    def num_episodes(self) -> int:
        return int((self.order >= 0).sum())

    def live_episodes(self) -> np.ndarray:
        """Episode slots in insertion order (oldest first)."""
        eps = np.flatnonzero(self.order >= 0)
        return eps[np.argsort(self.order[eps], kind="stable")]

    def fits(self, length: int) -> bool:
        pages = -(-length // self.page)
        return self.size + length <= self.capacity and len(self.free_pages) >= pages

    def insert(self, episode: Episode) -> int:
        """Store ``episode``; the caller made room. Returns its episode slot."""
        length = len(episode)
        if length == 0:
            raise ValueError("cannot store an empty episode")
        if length > self.horizon:
            raise ValueError(f"episode of {length} steps exceeds the horizon {self.horizon}")
        if not self.fits(length):
            raise RuntimeError("no room: evict before inserting")
        ep = self.free_episodes.pop()
        n_pages = -(-length // self.page)
        pages = [self.free_pages.pop() for _ in range(n_pages)]
        self.high_water = max(self.high_water, max(pages) + 1)
        self.episode_high_water = max(self.episode_high_water, ep + 1)
        self.episode_pages[ep, :n_pages] = pages
        slots = self._slots(ep, np.arange(length))
        for field in _ROW_FIELDS:
            value = getattr(episode, field)
            if value is None:
                value = False
            getattr(self, field)[slots] = value
        self.slot_episode[slots] = ep
        self.slot_step[slots] = np.arange(length)
        self.slot_end[slots] = segment_ends(length, episode.cut)
        self.episode_length[ep] = length
        self.episode_truncated[ep] = episode.truncated
        self.episode_success[ep] = episode.success
        self.order[ep] = self.inserted
        self.inserted += 1
        self.live[self.size : self.size + length] = slots
        self.live_pos[slots] = np.arange(self.size, self.size + length)
        self.size += length
        return ep

    def evict(self, ep: int) -> None:
        """Remove episode slot ``ep`` (all its transitions) and free its pages."""
        length = int(self.episode_length[ep])
        if self.order[ep] < 0:
            raise KeyError(f"episode slot {ep} is not live")
        slots = self._slots(ep, np.arange(length))
        for slot in slots:  # swap-remove from the dense live array
            pos = self.live_pos[slot]
            last = self.live[self.size - 1]
            self.live[pos] = last
            self.live_pos[last] = pos
            self.live_pos[slot] = -1
            self.size -= 1
        self.slot_episode[slots] = -1
        n_pages = -(-length // self.page)
        self.free_pages.extend(int(p) for p in self.episode_pages[ep, :n_pages])
        self.episode_length[ep] = 0
        self.order[ep] = -1
        self.free_episodes.append(ep)

    def episode_slots(self, ep: int) -> np.ndarray:
        """The slots of episode ``ep``, in step order."""
        return self._slots(ep, np.arange(int(self.episode_length[ep])))

    def _slots(self, ep: np.ndarray | int, step: np.ndarray) -> np.ndarray:
        """The slots of steps ``step`` (never negative) of episodes ``ep``, broadcast: row
        ``step % page`` of the episode's page ``step // page``, by shift and mask and one
        flat gather (numpy's ``//``, ``%`` and a 2-D gather cost ~3x more a window)."""
        shift = self._page_shift
        flat = step >> shift
        flat += np.asarray(ep) * self.pages_per_episode  # (in place: a window is 128 x 500)
        slots = np.take(self.episode_pages.reshape(-1), flat)
        slots <<= shift
        slots += step & (self.page - 1)
        return slots

    # ------------------------------------------------------------------ reading

    def sample_uniform(self, rng: np.random.Generator, batch_size: int) -> np.ndarray:
        """Slots drawn uniformly over live transitions (with replacement)."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty storage")
        return self.live[rng.integers(0, self.size, size=batch_size)]

    def remaining(self, slots: np.ndarray) -> np.ndarray:
        """Steps from each slot to its segment's end, itself included (T - t + 1).

        Without cuts a segment is the whole episode; a window never reads past it.
        """
        return self.slot_end[slots] - self.slot_step[slots]

    def window(self, slots: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slots of the windows t .. t + k - 1 within each slot's episode (and segment).

        Returns ``(window_slots [B, K], valid [B, K])`` with K = max(lengths); positions past
        a window's end repeat its last slot and are marked invalid. ``lengths`` must be >= 1
        and at most ``remaining(slots)``.
        """
        ep = self.slot_episode[slots]
        step = self.slot_step[slots]
        width = int(lengths.max())
        offsets = np.arange(width)
        valid = offsets[None, :] < lengths[:, None]
        pos = np.minimum(offsets[None, :], lengths[:, None] - 1)
        pos += step[:, None]
        return self._slots(ep[:, None], pos), valid

    def future_slots(self, slots: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A uniformly random slot at or after each slot in its own episode (HER ``future``)."""
        ep = self.slot_episode[slots]
        step = self.slot_step[slots]
        length = self.episode_length[ep]
        future = step + (rng.random(len(slots)) * (length - step)).astype(np.int64)
        return self._slots(ep, np.minimum(future, length - 1))

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, Any]:
        rows = self.high_water * self.page
        state: dict[str, Any] = {f: getattr(self, f)[:rows].copy() for f in _ROW_FIELDS}
        for f in ("slot_episode", "slot_step", "slot_end", "live_pos"):
            state[f] = getattr(self, f)[:rows].copy()
        state["live"] = self.live[: self.size].copy()
        for f in _EPISODE_FIELDS:  # only the slots ever used: the table is sized for the worst case
            state[f] = getattr(self, f)[: self.episode_high_water].copy()
        state.update(
            # Arrays, not lists: a checkpoint pickles a list of 1e5 ints one by one.
            free_pages=np.asarray(self.free_pages, np.int64),
            free_episodes=np.asarray(self.free_episodes, np.int64),
            size=self.size,
            inserted=self.inserted,
            high_water=self.high_water,
            episode_high_water=self.episode_high_water,
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        rows = int(state["high_water"]) * self.page
        for f in (*_ROW_FIELDS, "slot_episode", "slot_step", "live_pos"):
            getattr(self, f)[:rows] = state[f]
        if "slot_end" in state:
            self.slot_end[:rows] = state["slot_end"]
        else:  # a checkpoint from before segments: every segment is its whole episode
            self.slot_end[:rows] = state["episode_length"][np.maximum(state["slot_episode"], 0)]
        self.live[: int(state["size"])] = state["live"]
        used = int(state["episode_high_water"])
        self.episode_pages[:] = 0
        self.episode_length[:] = 0
        self.episode_truncated[:] = False
        self.episode_success[:] = False
        self.order[:] = -1
        for f in _EPISODE_FIELDS:
            getattr(self, f)[:used] = state[f]
        self.free_pages = [int(p) for p in state["free_pages"]]
        self.free_episodes = [int(e) for e in state["free_episodes"]]
        self.size = int(state["size"])
        self.inserted = int(state["inserted"])
        self.high_water = int(state["high_water"])
        self.episode_high_water = used
