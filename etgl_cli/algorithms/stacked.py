"""Networks of K members stacked along a leading member axis, and their Adam and soft
updates, masked member by member: the machinery under a population's stacked update
(``algorithms/population.py``).

Member k's rows of a stacked tensor are its own network's parameters; ``write_back`` puts them
back. A masked member's parameters, Adam moments, step count and target networks do not move.
"""

from __future__ import annotations

import ctypes
import platform
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import nn

from etgl_cli.algorithms.common import TwinCritic

ADAM_BETAS = (0.9, 0.999)  # torch.optim.Adam's defaults, which DDPG uses
ADAM_EPS = 1e-8
# glibc's mallopt parameters, and what a stacked update sets them to (keep_freed_memory)
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
HELD_MEMORY = {M_MMAP_THRESHOLD: 32 << 20, M_TRIM_THRESHOLD: 256 << 20, M_TOP_PAD: 64 << 20}


def keep_freed_memory() -> bool:
    """Have glibc keep freed blocks for reuse instead of returning them to the system.

    A stacked update's temporaries are K x 128 x 128 floats (640 KiB at K = 10), above glibc's
    mmap and trim thresholds, so each came back as fresh pages that fault on first touch:
    at K = 10 that cost 12-26% of the update (``benchmarks/bench_population_update.py
    --allocator glibc`` beside the default). Process-wide, numbers unchanged; a no-op (False)
    off glibc."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(None)
    return all(libc.mallopt(param, value) == 1 for param, value in HELD_MEMORY.items())


Device = str | torch.device  # where a population's stacked update runs ("cpu", "cuda")

# How a member's parameter maps into its rows of a stacked one: (the member's parameter, its
# value as those rows, and the inverse). A Linear's weight [out, in] is one [in, out] row; a
# twin critic's [2, in, out] weight is two rows as it is.
ParamView = tuple[nn.Parameter, Callable[[torch.Tensor], torch.Tensor], Callable[..., torch.Tensor]]


def _linear_views(net: nn.Sequential) -> list[ParamView]:
    """Weights first, then biases, as ``StackedNet.params()``."""
    linears = net._etgl_linears  # type: ignore[attr-defined]
    weights = [(m.weight, lambda t: t.T[None], lambda t: t[0].T) for m in linears]
    biases = [(m.bias, lambda t: t[None, None], lambda t: t[0, 0]) for m in linears]
    return [*weights, *biases]


def _twin_views(critic: TwinCritic) -> list[ParamView]:
    same = (lambda t: t, lambda t: t)
    return [(w, *same) for w in critic.weights] + [(b, *same) for b in critic.biases]


@dataclass
class StackedNet:
    """The Linear/ReLU stacks of K members of one shape, ``rows`` networks per member (a twin
    critic has two): layer l is a [K * rows, in, out] weight and a [K * rows, 1, out] bias,
    member k's networks in rows k * rows ... (k + 1) * rows - 1."""

    weights: list[torch.Tensor]
    biases: list[torch.Tensor]
    views: list[list[ParamView]]  # per member
    rows: int = 1

    @classmethod
    def of(cls, nets: Sequence[nn.Sequential], trainable: bool, device: Device) -> StackedNet:
        return cls._stacked([_linear_views(n) for n in nets], trainable, 1, device)

    @classmethod
    def of_twins(cls, critics: Sequence[TwinCritic], trainable: bool, device: Device) -> StackedNet:
        return cls._stacked([_twin_views(c) for c in critics], trainable, 2, device)

    @classmethod
    def _stacked(
        cls, views: list[list[ParamView]], trainable: bool, rows: int, device: Device
    ) -> StackedNet:
        stacked = [
            torch.cat([to_rows(param.detach()) for param, to_rows, _ in per_param])
            .to(device)
            .contiguous()
            for per_param in zip(*views, strict=True)
        ]
        for t in stacked:
            t.requires_grad_(trainable)
        layers = len(stacked) // 2
        return cls(stacked[:layers], stacked[layers:], views, rows)

    def params(self) -> list[torch.Tensor]:
        return [*self.weights, *self.biases]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[K * rows, B, in] -> [K * rows, B, out]."""
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(bias, x, weight)
            if i < last:
                x = torch.relu(x)
        return x

    def member_rows(self, k: int) -> slice:
        return slice(k * self.rows, (k + 1) * self.rows)

    @torch.no_grad()
    def write_back(self) -> None:
        """Each member's rows back into its own parameters."""
        for k, per_param in enumerate(self.views):
            for stacked, (param, _, from_rows) in zip(self.params(), per_param, strict=True):
                param.copy_(from_rows(stacked[self.member_rows(k)]))


class MaskedAdam:
    """Adam over stacked parameters with a step count per member: member k's moments and
    parameters move only where ``mask[k]`` (``torch.optim.Adam``'s update, member by member).
    It starts from the members' own Adam states (zeros for a member that never updated)."""

    def __init__(
        self,
        stacked: StackedNet,
        optimizers: Sequence[torch.optim.Optimizer],
        lr: float | None = None,
    ) -> None:
        self.stacked = stacked
        self.params = stacked.params()
        self.lr = float(optimizers[0].param_groups[0]["lr"] if lr is None else lr)
        self.steps = torch.zeros(len(optimizers), dtype=torch.float64)
        self.exp_avg = [torch.zeros_like(p, requires_grad=False) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p, requires_grad=False) for p in self.params]
        # the step's two temporaries per parameter, kept: K x 128 x 128 floats fresh from the
        # allocator on every step cost more than the arithmetic (page faults)
        self._denom = [torch.empty_like(p, requires_grad=False) for p in self.params]
        self._delta = [torch.empty_like(p, requires_grad=False) for p in self.params]
        for k, (per_param, opt) in enumerate(zip(stacked.views, optimizers, strict=True)):
            rows = stacked.member_rows(k)
            for i, (param, to_rows, _) in enumerate(per_param):
                state = opt.state.get(param, {})
                if not state:
                    continue
                self.exp_avg[i][rows] = to_rows(state["exp_avg"])
                self.exp_avg_sq[i][rows] = to_rows(state["exp_avg_sq"])
                self.steps[k] = float(state["step"])

    @torch.no_grad()
    def write_back(self, optimizers: Sequence[torch.optim.Optimizer]) -> None:
        """Each member's moments and step count into its own ``torch.optim.Adam`` (the
        inverse of ``__init__``), so its checkpoint, or a single run's next update, continues
        exactly where the population left it. A member that never updated keeps no state."""
        for k, (per_param, opt) in enumerate(zip(self.stacked.views, optimizers, strict=True)):
            if self.steps[k] == 0:
                continue
            rows = self.stacked.member_rows(k)
            for i, (param, _, from_rows) in enumerate(per_param):
                opt.state[param] = {
                    "step": torch.tensor(float(self.steps[k])),
                    "exp_avg": from_rows(self.exp_avg[i][rows])
                    .to(param.device)
                    .clone(memory_format=torch.contiguous_format),
                    "exp_avg_sq": from_rows(self.exp_avg_sq[i][rows])
                    .to(param.device)
                    .clone(memory_format=torch.contiguous_format),
                }

    @torch.no_grad()
    def step(self, grads: Sequence[torch.Tensor], mask: torch.Tensor) -> None:
        beta1, beta2 = ADAM_BETAS
        self.steps += mask.double()
        rows = self.stacked.rows
        steps = self.steps.clamp(min=1.0).repeat_interleave(rows)
        correction1 = 1 - beta1**steps  # [K * rows], in float64 as torch computes it
        correction2_sqrt = (1 - beta2**steps).sqrt()
        every = bool(mask.all())  # the usual case: no member is masked, no torch.where
        device = self.params[0].device  # the counts stay on the CPU; the factors go there
        step_sizes = (self.lr / correction1).float().to(device)
        correction2_sqrt = correction2_sqrt.float().to(device)
        row_mask = None if every else mask.repeat_interleave(rows).to(device)
        buffers = zip(self._denom, self._delta, strict=True)
        moments = zip(self.params, grads, self.exp_avg, self.exp_avg_sq, buffers, strict=True)
        for p, g, m, v, (denom, delta) in moments:
            shape = (-1,) + (1,) * (p.dim() - 1)
            # torch.optim.Adam's operations, in its order: in place when every member steps;
            # else on copies, kept for the members in the mask alone, so a masked member
            # (or a NaN in its rows) changes no other member's numbers, not even a bit
            if every:
                new_m, new_v = m.lerp_(g, 1 - beta1), v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
            else:
                new_m, new_v = m.lerp(g, 1 - beta1), (v * beta2).addcmul_(g, g, value=1 - beta2)
            torch.sqrt(new_v, out=denom)
            denom.div_(correction2_sqrt.view(shape)).add_(ADAM_EPS)
            torch.mul(new_m, step_sizes.view(shape), out=delta)
            delta.div_(denom)
            if every:
                p.sub_(delta)
                continue
            assert row_mask is not None
            on = row_mask.view(shape)
            m.copy_(torch.where(on, new_m, m))
            v.copy_(torch.where(on, new_v, v))
            p.sub_(delta.masked_fill_(~on, 0.0))


@torch.no_grad()
def soft_update_masked(
    pairs: Sequence[tuple[StackedNet, StackedNet]], tau: float, mask: torch.Tensor
) -> None:
    """theta' <- tau * theta + (1 - tau) * theta' for the members in ``mask`` only."""
    for target, online in pairs:
        row_mask = mask.repeat_interleave(target.rows)
        for t, o in zip(target.params(), online.params(), strict=True):
            weight = torch.where(row_mask, tau, 0.0).to(t.device, t.dtype)
            weight = weight.view((-1,) + (1,) * (t.dim() - 1))
            t.lerp_(o.detach(), weight)
