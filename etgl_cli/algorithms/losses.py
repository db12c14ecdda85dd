"""The arithmetic of one DDPG, TD3 or SAC update, written once for a single run and a population:
each target and loss, and its gradient by hand.

Every tensor has a leading member axis M: a single run's batch is [1, B, ...] (``Batch.of``),
a population's [K, B, ...] (``algorithms/population.py``), and the networks are
``StackedMLP``s with one network per member (a twin critic: two). Every reduction "over the
batch" is over the transitions' axis, member by member, so one formula gives a single run's
loss ([1]) and a population's losses ([K]). A ``*_grad`` function computes its loss and
writes the loss's gradient with respect to the network's parameters into the stack's
``grad`` (the derivative of the sum over members, so each member gets its own loss's); the
caller steps the optimiser (``FlatAdam``, on the members that update). What stays with the
callers (``ddpg.py``, ``td3.py``, ``sac.py``): where the random draws come from (each run's own
stream) and when each step happens (update order, TD3's delay).

The formulas are those of the algorithms' module docstrings; ``tests/test_update_reference.py``
holds them to a plain autograd transcription (losses, gradients, parameters, to 1e-6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch.nn import functional as F

from etgl_cli.algorithms.stacked import TANH_BACKWARD, StackedMLP
from etgl_cli.protocols import Targets

LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
LOG_2 = math.log(2.0)

Box = tuple[torch.Tensor, torch.Tensor]  # (h, o): a = tanh(z) * h + o, broadcast over [M, B, |A|]


@dataclass(frozen=True)
class Batch:
    """One mini-batch of target specs (``etgl_cli.returns``) per member, as tensors."""

    inputs: torch.Tensor  # [M, B, d]: s_j and g_j side by side
    actions: torch.Tensor  # [M, B, |A|]
    ret: torch.Tensor  # [M, B], or [M, B, W]: W windows per transition (avg-n)
    discount: torch.Tensor  # as ret: gamma^k, or 0 where the window reached the goal
    bootstrap: torch.Tensor  # [M, B * W, d]: every window's bootstrap input, one batch
    weights: torch.Tensor | None  # [M, B]: importance weights (PER); None: all 1

    @classmethod
    def of(cls, targets: Targets) -> Batch:
        """A single run's batch (M = 1): its arrays as tensors, without a copy."""
        weights = None if targets.weights is None else torch.from_numpy(targets.weights[None])
        return cls.of_tensors(
            torch.from_numpy(targets.inputs[None]),
            torch.from_numpy(targets.actions[None]),
            torch.from_numpy(targets.ret[None]),
            torch.from_numpy(targets.discount[None]),
            torch.from_numpy(targets.bootstrap_input[None]),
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
        """``bootstrap_input`` [M, B, d] or [M, B, W, d] is flattened to [M, B * W, d]."""
        boot = bootstrap_input.reshape(inputs.shape[0], -1, bootstrap_input.shape[-1])
        return cls(inputs, actions, ret, discount, boot, weights)

    @property
    def windowed(self) -> bool:
        """Several windows per transition (avg-n), whose targets are averaged."""
        return self.ret.dim() == 3


def critic_input(x: torch.Tensor, a: torch.Tensor, rows: int) -> torch.Tensor:
    """[x, a] side by side for a critic stack of ``rows`` networks per member: [M * rows, B, d]."""
    both = torch.cat([x, a], dim=-1)
    if rows == 1:
        return both
    members, batch, width = both.shape
    return both[:, None].expand(members, rows, batch, width).reshape(-1, batch, width)


def td_target(batch: Batch, next_value: torch.Tensor) -> torch.Tensor:
    """y = R + discount * V(s_boot), V given per bootstrap input [M, B * W]; the mean over W."""
    y = torch.addcmul(batch.ret, batch.discount, next_value.reshape(batch.ret.shape))
    return y.mean(dim=-1) if batch.windowed else y


def q_values(critic: StackedMLP, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Q(x, a) of each network: [M, rows, B] (no gradient kept)."""
    q = critic.forward(critic_input(x, a, critic.rows))
    return q.view(x.shape[0], critic.rows, x.shape[1])


# --------------------------------------------------------------------------- the critic


def critic_grad(
    critic: StackedMLP, batch: Batch, y: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """L_Q = sum_i mean_j w_j (y_j - Q_i,j)^2 over the critic's networks (one; TD3's and SAC's
    twins), its gradient into ``critic.grad``; returns L_Q [M] and Q_1's TD errors y - Q_1."""
    members, size = y.shape
    q, inputs = critic.forward_keep(critic_input(batch.inputs, batch.actions, critic.rows))
    td = y[:, None] - q.view(members, critic.rows, size)  # [M, rows, B]
    grad = td * (-2.0 / size)  # d/dQ of mean_j w_j td_j^2
    if batch.weights is None:
        losses = td.square().mean(dim=-1)
    else:
        weights = batch.weights[:, None]
        losses = (weights * td.square()).mean(dim=-1)
        grad = grad * weights
    critic.backward(inputs, grad.view(q.shape))
    return losses.sum(dim=1), td[:, 0]


# --------------------------------------------------------------------------- the actors


def act(actor: StackedMLP, x: torch.Tensor, box: Box) -> torch.Tensor:
    """A deterministic actor's action tanh(z) * h + o (no gradient kept)."""
    scale, offset = box
    return torch.addcmul(offset, torch.tanh(actor.forward(x)), scale)


def deterministic_actor_grad(
    actor: StackedMLP, q: StackedMLP, x: torch.Tensor, box: Box, preact_l2: float
) -> torch.Tensor:
    """L_mu = -mean_j Q(s_j, mu(s_j)), plus ``preact_l2 * mean(z^2)`` on the tanh's input when
    set, its gradient into ``actor.grad`` (through ``q``, one network per member, whose
    parameters get none); returns L_mu [M].

    A saturated tanh passes back almost no gradient (tanh' ~ 1e-12 at |z| = 14, below Adam's
    epsilon), so an actor driven into a corner of the action box stays there whatever the
    critic learns next; the penalty's own gradient brings z back to where the critic's acts
    (docs/reproducing.md, the main job).
    """
    scale, offset = box
    z, actor_inputs = actor.forward_keep(x)
    t = torch.tanh(z)
    value, q_inputs = q.forward_keep(torch.cat([x, torch.addcmul(offset, t, scale)], dim=-1))
    _, size, width = z.shape
    objective = value.mean(dim=(1, 2)).neg_()
    grad_action = q.input_grad(q_inputs, x.shape[-1], -1.0 / size)  # d L_mu / d a
    grad_z = TANH_BACKWARD(grad_action * scale, t)
    if preact_l2:
        objective = objective + preact_l2 * z.square().mean(dim=(1, 2))
        grad_z = grad_z.add_(z, alpha=2.0 * preact_l2 / (size * width))
    actor.backward(actor_inputs, grad_z)
    return objective


def deterministic_objective(
    actor: StackedMLP, q: StackedMLP, x: torch.Tensor, box: Box
) -> torch.Tensor:
    """-mean_j Q(s_j, mu(s_j)) [M], no gradient (TD3's report before its first actor step)."""
    return -q_values(q, x, act(actor, x, box)).mean(dim=(1, 2))


# --------------------------------------------------------------------------- the targets


def ddpg_target(
    batch: Batch, actor_target: StackedMLP, critic_target: StackedMLP, box: Box
) -> torch.Tensor:
    """y = R + discount * Q'(s_boot, g, mu'(s_boot, g)), the mean over windows."""
    boot = batch.bootstrap
    return td_target(batch, q_values(critic_target, boot, act(actor_target, boot, box))[:, 0])


def smoothed_action(
    action: torch.Tensor, noise: torch.Tensor, low: torch.Tensor, high: torch.Tensor
) -> torch.Tensor:
    """a' = clip(mu'(s_k, g) + eps, action box): TD3's target-policy smoothing."""
    return torch.maximum(torch.minimum(action + noise, high), low)


def td3_target(
    batch: Batch,
    actor_target: StackedMLP,
    critic_target: StackedMLP,
    noise: torch.Tensor,
    box: Box,
    limits: tuple[torch.Tensor, torch.Tensor],
) -> torch.Tensor:
    """y = R + discount * min_i Q'_i(s_k, g, a'), a' smoothed by ``noise`` (its shape is
    the bootstrap actions'), within ``limits`` (low, high); the mean over windows."""
    boot = batch.bootstrap
    action = smoothed_action(act(actor_target, boot, box), noise, *limits)
    return td_target(batch, q_values(critic_target, boot, action).amin(dim=1))


@dataclass(frozen=True)
class GaussianHead:
    """How SAC's actor turns its MLP's output into a ~ pi(. | s): the output's first
    ``act_dim`` columns are the mean of u, the rest its log-std (clamped to
    ``log_std_range``); a = tanh(u) * h + o (``box``); ``log_scale_sum`` = sum(log h)."""

    act_dim: int
    log_std_range: tuple[float, float]
    box: Box
    log_scale_sum: torch.Tensor


@dataclass(frozen=True)
class GaussianSample:
    """a = tanh(u) * h + o, u = m + exp(l) xi, and log pi(a | s), with what the gradient
    needs (the tanh t = tanh(u), the std exp(l), the log-std l and the unclamped one)."""

    action: torch.Tensor
    log_prob: torch.Tensor  # [M, B]
    t: torch.Tensor
    std: torch.Tensor
    log_std: torch.Tensor
    raw_log_std: torch.Tensor


def squashed_gaussian(out: torch.Tensor, xi: torch.Tensor, head: GaussianHead) -> GaussianSample:
    """a = tanh(m + exp(l) xi) * h + o and log pi(a | s, g) from the actor's output, for given
    standard normals xi (the density is over the box)."""
    mean, raw_log_std = out.split(head.act_dim, dim=-1)
    log_std = raw_log_std.clamp(*head.log_std_range)
    std = log_std.exp()
    u = torch.addcmul(mean, std, xi)
    log_prob = (-0.5 * xi.square() - log_std - LOG_SQRT_2PI).sum(-1)
    # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), finite for any u.
    log_prob = log_prob - (2.0 * (LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
    t = torch.tanh(u)
    scale, offset = head.box
    action = torch.addcmul(offset, t, scale)
    return GaussianSample(action, log_prob - head.log_scale_sum, t, std, log_std, raw_log_std)


def sac_target(
    batch: Batch,
    actor: StackedMLP,
    critic_target: StackedMLP,
    head: GaussianHead,
    alpha: torch.Tensor,
    xi: torch.Tensor,
) -> torch.Tensor:
    """y = R + discount * (min_i Q'_i(s_k, a') - alpha log pi(a' | s_k)), a' ~ pi(. | s_k)
    drawn with ``xi``; the mean over windows. ``alpha``: [M, 1]."""
    boot = batch.bootstrap
    sample = squashed_gaussian(actor.forward(boot), xi, head)
    min_q = q_values(critic_target, boot, sample.action).amin(dim=1)
    return td_target(batch, torch.addcmul(min_q, alpha, sample.log_prob, value=-1.0))


def _min_q_grad(q: torch.Tensor, min_q: torch.Tensor, scale: float) -> torch.Tensor:
    """d/dq [M, 2, B] of scale * sum_j min_i q_i,j (``min_q`` [M, 1, B]), shared evenly
    between tied minima (as autograd's amin)."""
    minimal = q == min_q
    return torch.div(minimal, minimal.sum(dim=1, keepdim=True)).mul_(scale)


def sac_actor_grad(
    actor: StackedMLP,
    critic: StackedMLP,
    x: torch.Tensor,
    xi: torch.Tensor,
    alpha: torch.Tensor,
    head: GaussianHead,
) -> tuple[torch.Tensor, torch.Tensor]:
    """L_pi = mean(alpha log pi(a | s) - min_i Q_i(s, a)), a ~ pi(. | s) drawn with ``xi``, its
    gradient into ``actor.grad`` (the critic's parameters get none); ``alpha`` [M, 1].
    Returns L_pi [M] and log pi [M, B]."""
    out, actor_inputs = actor.forward_keep(x)
    s = squashed_gaussian(out, xi, head)
    members, size = s.log_prob.shape
    q, q_inputs = critic.forward_keep(critic_input(x, s.action, critic.rows))
    q_pair = q.view(members, critic.rows, size)
    min_q = q_pair.amin(dim=1, keepdim=True)
    min_q_rows = min_q.view(members, size)
    actor_loss = torch.addcmul(min_q_rows, alpha, s.log_prob, value=-1.0).mean(dim=-1).neg_()
    grad_q = _min_q_grad(q_pair, min_q, -1.0 / size).view(q.shape)
    grad_action = critic.input_grad(q_inputs, x.shape[-1], grad_q)
    grad_action = grad_action.view(members, critic.rows, size, -1).sum(dim=1)
    # log pi's derivatives: 2 tanh(u) in u (the squashing), -1 in the log-std (the normal)
    weight = (alpha / size)[..., None]  # [M, 1, 1]: d L_pi / d log pi_j
    grad_u = TANH_BACKWARD(grad_action * head.box[0], s.t).addcmul_(weight, s.t, value=2.0)
    grad_log_std = (grad_u * s.std * xi).sub_(weight)
    inside = s.log_std == s.raw_log_std  # the clamp's own gradient: low <= raw <= high
    actor.backward(actor_inputs, torch.cat([grad_u, grad_log_std.mul_(inside)], dim=-1))
    return actor_loss, s.log_prob


def alpha_loss_grad(
    log_alpha: torch.Tensor, log_prob: torch.Tensor, target_entropy: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """L_alpha = -mean(log_alpha (log pi + target entropy)) [M], and its gradient in
    log_alpha [M]."""
    shifted = log_prob + target_entropy
    grad = -shifted.mean(dim=-1)
    return grad * log_alpha, grad
