"""The one formula behind every return estimator (design.md section 3).

For a sampled transition at step t of an episode and a window of k steps::

    R        = sum_{j=0}^{k'-1} gamma^j r_{t+j}
    discount = 0            if the window reaches the goal at step t+k'-1 (no bootstrap)
               gamma^k'     otherwise, bootstrapping from next_obs_{t+k'-1}

where k' <= k is cut at the first step that reaches the goal. One-step is k = 1, n-step is
k = min(n, T - t + 1), longest is k = T - t + 1 (thesis Eq. 4.3: a successful episode gives
the Monte-Carlo return, a truncated one bootstraps from its last next-state with
gamma^(T-t+1)). A window never crosses an episode boundary. For rows whose goal was
relabelled (HER), rewards and success are re-evaluated along the window with the env's
``compute_reward`` / ``compute_terminated``; stored rewards are used for the others.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from etgl_cli.protocols import Sample, Targets


@dataclass(frozen=True)
class GoalFunctions:
    """The env's vectorised goal functions (broadcast over [batch, window, goal_dim])."""

    compute_reward: Callable[[np.ndarray, np.ndarray, Any], np.ndarray]
    compute_terminated: Callable[[np.ndarray, np.ndarray, Any], np.ndarray]


@dataclass(frozen=True)
class WindowReturns:
    ret: np.ndarray  # float32 [B]
    discount: np.ndarray  # float32 [B]
    bootstrap_slots: np.ndarray  # int64 [B]


def window_returns(
    sample: Sample,
    lengths: np.ndarray,
    gamma: float,
    goal_fns: GoalFunctions | None,
    bonus: Callable[[np.ndarray], np.ndarray] | None = None,
) -> WindowReturns:
    """Discounted window sums, bootstrap discounts and bootstrap slots (see module doc).

    ``lengths`` are the requested window lengths (any value >= 1); each is cut at its
    episode's end. ``bonus(next_achieved [B, K, g]) -> [B, K]`` adds an intrinsic reward to
    every step of the window (count-based exploration).
    """
    storage = sample.storage
    slots = sample.slots
    k = np.minimum(np.maximum(lengths, 1), storage.remaining(slots))
    window, valid = storage.window(slots, k)
    reward = storage.reward[window]
    done = storage.terminated[window]
    if sample.relabelled.any():
        rows = np.flatnonzero(sample.relabelled)
        if goal_fns is None:
            raise RuntimeError("relabelled goals need the environment's goal functions")
        achieved = storage.next_achieved[window[rows]]
        goal = np.broadcast_to(sample.goals[rows, None, :], achieved.shape)
        reward[rows] = goal_fns.compute_reward(achieved, goal, None)
        # A new goal moves where the episode succeeds, not where it failed: a termination
        # that was no success (a gym env's robot fell) stays terminal under every goal.
        steps = window[rows]
        failed = storage.terminated[steps] & ~storage.episode_success[storage.slot_episode[steps]]
        done[rows] = goal_fns.compute_terminated(achieved, goal, None) | failed
    done &= valid
    reaches = done.any(axis=1)
    k_eff = np.where(reaches, done.argmax(axis=1) + 1, k)
    width = window.shape[1]
    mask = np.arange(width)[None, :] < k_eff[:, None]
    if bonus is not None:
        reward = reward + bonus(storage.next_achieved[window])
    powers = gamma ** np.arange(width, dtype=np.float64)
    ret = (reward * mask) @ powers
    discount = np.where(reaches, 0.0, gamma ** k_eff.astype(np.float64))
    boot = window[np.arange(len(slots)), k_eff - 1]
    return WindowReturns(ret.astype(np.float32), discount.astype(np.float32), boot)


def network_input(obs: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Observation and goal side by side: what actor and critic read."""
    return np.concatenate([obs, goals.astype(np.float32, copy=False)], axis=-1)


def to_targets(sample: Sample, parts: WindowReturns | list[WindowReturns]) -> Targets:
    """Assemble the ``Targets`` of one window per row, or of K windows per row (avg-n)."""
    storage = sample.storage
    inputs = network_input(storage.obs[sample.slots], sample.goals)
    actions = storage.action[sample.slots]
    if isinstance(parts, WindowReturns):
        boot = network_input(storage.next_obs[parts.bootstrap_slots], sample.goals)
        return Targets(inputs, actions, parts.ret, parts.discount, boot, sample.weights)
    ret = np.stack([p.ret for p in parts], axis=1)
    discount = np.stack([p.discount for p in parts], axis=1)
    boot_slots = np.stack([p.bootstrap_slots for p in parts], axis=1)
    goals = np.broadcast_to(sample.goals[:, None, :], (*boot_slots.shape, sample.goals.shape[1]))
    boot = network_input(storage.next_obs[boot_slots], goals)
    return Targets(inputs, actions, ret, discount, boot, sample.weights)
