"""The arithmetic of one DDPG, TD3 or SAC update, written once for a single run and a population.

Each target and loss is a function of the networks, given as callables, and of the batch's
tensors, whose leading axes are the batch's: a single run's transitions are [B]
(``Batch.of``), a population's [K, B] (K members, ``algorithms/population.py``). Every
reduction "over the batch" is over the last axis, so one formula gives a single run's scalar
loss and a population's [K] losses, member by member. What stays with the callers: where the
random draws come from (each run's own stream), the optimiser step (torch's fused Adam for a
single run, a masked stacked Adam for a population), and when each step happens (update
order, TD3's delay). So a faster arithmetic (fewer, larger ops, or a hand-written backward)
is a change to this module, and it serves both paths.

The formulas are those of the algorithms' module docstrings (``ddpg.py``, ``td3.py``,
``sac.py``); ``tests/test_update_reference.py`` holds a single run's update to a plain
autograd transcription of them, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch.nn import functional as F

from etgl_cli.protocols import Targets

# Q(x, a) for inputs [..., B, d] and actions [..., B, |A|]: [..., B]
QFunction = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
# A deterministic actor: x -> (the action in the box, the tanh's input z)
ActFunction = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
# A stochastic actor: (x, standard normals xi) -> (the action, log pi(a | x)) [..., B]
SampleFunction = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]

LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
LOG_2 = math.log(2.0)


@dataclass(frozen=True)
class Batch:
    """One mini-batch of target specs (``etgl_cli.returns``) as tensors."""

    inputs: torch.Tensor  # [..., B, d]: s_j and g_j side by side
    actions: torch.Tensor  # [..., B, |A|]
    ret: torch.Tensor  # [..., B], or [..., B, W]: W windows per transition (avg-n)
    discount: torch.Tensor  # as ret: gamma^k, or 0 where the window reached the goal
    bootstrap: torch.Tensor  # [..., B * W, d]: every window's bootstrap input, one batch
    weights: torch.Tensor | None  # [..., B]: importance weights (PER); None: all 1

    @classmethod
    def of(cls, targets: Targets) -> Batch:
        """A single run's batch: its arrays as tensors, without a copy."""
        weights = None if targets.weights is None else torch.from_numpy(targets.weights)
        return cls.of_tensors(
            torch.from_numpy(targets.inputs),
            torch.from_numpy(targets.actions),
            torch.from_numpy(targets.ret),
            torch.from_numpy(targets.discount),
            torch.from_numpy(targets.bootstrap_input),
            weights,
        )

    @classmethod
    def of_tensors(
        cls,
        inputs: torch.Tensor,
        actions: torch.Tensor,
        ret: torch.Tensor,
        discount: torch.Tensor,
        bootstrap_input: torch.Tensor,
        weights: torch.Tensor | None,
    ) -> Batch:
        """``bootstrap_input`` [..., B, d] or [..., B, W, d] is flattened to [..., B * W, d]."""
        lead = inputs.shape[:-2]  # () for a single run, (K,) for a population
        boot = bootstrap_input.reshape(*lead, -1, bootstrap_input.shape[-1])
        return cls(inputs, actions, ret, discount, boot, weights)

    @property
    def windowed(self) -> bool:
        """Several windows per transition (avg-n), whose targets are averaged."""
        return self.ret.dim() == self.inputs.dim()


def batch_mean(values: torch.Tensor) -> torch.Tensor:
    """The mean over the transitions (the last axis): [B] -> [], [K, B] -> [K]."""
    return values.mean(dim=-1)


def td_target(batch: Batch, next_value: torch.Tensor) -> torch.Tensor:
    """y = R + discount * V(s_boot), V given per bootstrap input; the mean over W windows."""
    y = batch.ret + batch.discount * next_value.reshape(batch.ret.shape)
    return y.mean(dim=-1) if batch.windowed else y


def mean_square(td: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    """mean_j w_j td_j^2 (w = 1 unless the buffer gives importance weights, PER)."""
    return batch_mean(td.square() if weights is None else weights * td.square())


def critic_loss(
    y: torch.Tensor, q: torch.Tensor, weights: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """L_Q = mean_j w_j (y_j - Q_j)^2, and the TD errors y - Q (PER's priorities)."""
    td = y - q
    return mean_square(td, weights), td


def twin_critic_loss(
    y: torch.Tensor, q1: torch.Tensor, q2: torch.Tensor, weights: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """L_Q = sum_i mean_j w_j (y_j - Q_i,j)^2 (TD3, SAC), and Q_1's TD errors."""
    td = y - q1
    return mean_square(td, weights) + mean_square(y - q2, weights), td


def actor_objective(
    q_of: QFunction, act: ActFunction, x: torch.Tensor, preact_l2: float
) -> torch.Tensor:
    """-mean Q(s, mu(s)), plus ``preact_l2 * mean(z^2)`` on the tanh's input when set.

    A saturated tanh passes back almost no gradient (tanh' ~ 1e-12 at |z| = 14, below Adam's
    epsilon), so an actor driven into a corner of the action box stays there whatever the
    critic learns next; the penalty's own gradient brings z back to where the critic's acts
    (docs/reproducing.md, the main job).
    """
    action, z = act(x)
    objective = -batch_mean(q_of(x, action))
    if not preact_l2:
        return objective
    return objective + preact_l2 * z.square().mean(dim=(-2, -1))


def ddpg_target(batch: Batch, act_target: ActFunction, q_target: QFunction) -> torch.Tensor:
    """y = R + discount * Q'(s_boot, g, mu'(s_boot, g)), the mean over windows."""
    action, _ = act_target(batch.bootstrap)
    return td_target(batch, q_target(batch.bootstrap, action))


def smoothed_action(
    action: torch.Tensor, noise: torch.Tensor, low: torch.Tensor, high: torch.Tensor
) -> torch.Tensor:
    """a' = clip(mu'(s_k, g) + eps, action box): TD3's target-policy smoothing."""
    return torch.maximum(torch.minimum(action + noise, high), low)


def td3_target(
    batch: Batch,
    act_target: ActFunction,
    min_q_target: QFunction,
    noise: torch.Tensor,
    box: tuple[torch.Tensor, torch.Tensor],
) -> torch.Tensor:
    """y = R + discount * min_i Q'_i(s_k, g, a'), a' smoothed by ``noise`` (its shape is
    the bootstrap actions'), within ``box`` (low, high); the mean over windows."""
    action, _ = act_target(batch.bootstrap)
    action = smoothed_action(action, noise, *box)
    return td_target(batch, min_q_target(batch.bootstrap, action))


def gaussian_head(
    out: torch.Tensor, act_dim: int, log_std_range: tuple[float, float]
) -> tuple[torch.Tensor, torch.Tensor]:
    """The SAC actor's mean of u and its log-std, clamped to ``log_std_range``."""
    mean, log_std = out.split(act_dim, dim=-1)
    return mean, log_std.clamp(*log_std_range)


def squashed_gaussian(
    mean: torch.Tensor,
    log_std: torch.Tensor,
    xi: torch.Tensor,
    box: tuple[torch.Tensor, torch.Tensor],
    log_scale_sum: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """a = tanh(m + exp(l) xi) * h + o and log pi(a | s, g), for given standard normals xi;
    ``box`` is (h, o), ``log_scale_sum`` sum(log h) (the density is over the box)."""
    scale, offset = box
    u = mean + log_std.exp() * xi
    log_prob = (-0.5 * xi.square() - log_std - LOG_SQRT_2PI).sum(-1)
    # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), finite for any u.
    log_prob = log_prob - (2.0 * (LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
    return torch.tanh(u) * scale + offset, log_prob - log_scale_sum


def sac_target(
    batch: Batch,
    sample: SampleFunction,
    min_q_target: QFunction,
    alpha: torch.Tensor,
    xi: torch.Tensor,
) -> torch.Tensor:
    """y = R + discount * (min_i Q'_i(s_k, a') - alpha log pi(a' | s_k)), a' ~ pi(. | s_k)
    drawn with ``xi``; the mean over windows."""
    action, log_prob = sample(batch.bootstrap, xi)
    return td_target(batch, min_q_target(batch.bootstrap, action) - alpha * log_prob)


def sac_actor_losses(
    sample: SampleFunction,
    min_q: QFunction,
    x: torch.Tensor,
    xi: torch.Tensor,
    alpha: torch.Tensor,
    log_alpha: torch.Tensor,
    target_entropy: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """L_pi = mean(alpha log pi(a | s) - min_i Q_i(s, a)), a ~ pi(. | s) drawn with ``xi``;
    L_alpha = -mean(log_alpha (log pi + target entropy)); and log pi."""
    action, log_prob = sample(x, xi)
    actor_loss = batch_mean(alpha * log_prob - min_q(x, action))
    alpha_loss = -batch_mean(log_alpha * (log_prob.detach() + target_entropy))
    return actor_loss, alpha_loss, log_prob
