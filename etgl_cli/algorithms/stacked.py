"""The machinery under every DDPG, TD3 and SAC update: ReLU MLPs stacked along a leading axis
with a hand-written forward and backward, and Adam and soft updates on their flat parameters.

A ``StackedMLP`` holds R networks of one shape in one flat buffer [R, N]: a single run's actor
is a stack of one, its twin critic a stack of two, a population's K members' networks a stack
of K (or 2K). Each layer of all R networks is one batched matmul (``torch.baddbmm``); the
backward is written out (weights' gradients as matmuls, biases' as sums, ReLU's as autograd's
own ``threshold_backward``), so an update builds no autograd graph: on a CPU the update was
mostly the cost of calls (graph, dispatch, optimiser bookkeeping), not arithmetic. The
algorithms' ``update`` runs under ``torch.inference_mode`` (nothing in it needs autograd, and
each torch call then skips autograd's dispatch: 12-15% of a batch-8 update here), and the
passes avoid calls that do no arithmetic: Python numbers in tensor arithmetic (each a
conversion), per-call slices, a constant output gradient's matmul.

``FlatAdam`` is ``torch.optim.Adam``'s fused kernel on the flat buffer, one step count per
member: member k's parameters, moments and step count move only when it is stepped.
``soft_update`` is one foreach lerp over the members' flat parameters.
"""

from __future__ import annotations

import copy
import ctypes
import itertools
import math
import platform
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

ADAM_BETAS = (0.9, 0.999)  # torch.optim.Adam's defaults, which every algorithm uses
ADAM_EPS = 1e-8
# ReLU's and tanh's backward as autograd computes them (from the outputs); ReLU's written
# into its incoming gradient (``grad_input=``), a fresh matmul's output nothing else holds
RELU_BACKWARD = torch.ops.aten.threshold_backward.default
RELU_BACKWARD_INTO = torch.ops.aten.threshold_backward.grad_input
TANH_BACKWARD = torch.ops.aten.tanh_backward.default
# glibc's mallopt parameters, and what a stacked update sets them to (keep_freed_memory)
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
HELD_MEMORY = {M_MMAP_THRESHOLD: 32 << 20, M_TRIM_THRESHOLD: 256 << 20, M_TOP_PAD: 64 << 20}

Device = str | torch.device  # where a population's stacked update runs ("cpu", "cuda")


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


class FlatParameter(nn.Parameter):
    """A module's parameter that is a view of a stack's flat buffer: ``copy.deepcopy`` keeps
    it a view (of the copied buffer), where ``nn.Parameter``'s own deepcopy would clone it."""

    def __deepcopy__(self, memo: dict[int, Any]) -> FlatParameter:
        if id(self) not in memo:
            memo[id(self)] = type(self)(copy.deepcopy(self.data, memo), self.requires_grad)
        return memo[id(self)]


@dataclass(frozen=True)
class Layout:
    """Where R networks of layer sizes ``sizes`` lie in a flat buffer: layer by layer, the
    R weights ([R, out, in] as ``nn.Linear`` stores them when ``transposed``, else
    [R, in, out]), then the R biases [R, 1, out]; member k owns rows k * rows ... of each."""

    sizes: tuple[int, ...]
    networks: int
    rows: int = 1
    transposed: bool = False

    @property
    def members(self) -> int:
        return self.networks // self.rows

    def shapes(self) -> list[tuple[int, ...]]:
        """Each block's shape, in the buffer's order."""
        out: list[tuple[int, ...]] = []
        for fan_in, fan_out in itertools.pairwise(self.sizes):
            weight = (fan_out, fan_in) if self.transposed else (fan_in, fan_out)
            out += [(self.networks, *weight), (self.networks, 1, fan_out)]
        return out

    @property
    def size(self) -> int:
        return sum(math.prod(shape) for shape in self.shapes())

    def blocks(self, buffer: torch.Tensor) -> list[torch.Tensor]:
        """``buffer`` [size] as its blocks (views)."""
        out, offset = [], 0
        for shape in self.shapes():
            out.append(buffer[offset : offset + math.prod(shape)].view(shape))
            offset += math.prod(shape)
        return out

    def member_blocks(self, buffer: torch.Tensor, k: int) -> list[torch.Tensor]:
        """Member k's rows of each block of ``buffer`` (views)."""
        rows = slice(k * self.rows, (k + 1) * self.rows)
        return [block[rows] for block in self.blocks(buffer)]

    def member_chunks(self, buffer: torch.Tensor, k: int) -> list[torch.Tensor]:
        """Member k's part of ``buffer`` as few 1-d views as it is contiguous in (one, for a
        stack of one member)."""
        spans: list[list[int]] = []
        offset = 0
        for shape in self.shapes():
            size = self.rows * math.prod(shape[1:])
            start = offset + k * size
            if spans and spans[-1][1] == start:
                spans[-1][1] = start + size
            else:
                spans.append([start, start + size])
            offset += math.prod(shape)
        return [buffer[start:end] for start, end in spans]


class StackedMLP:
    """R ReLU MLPs of one shape in one flat buffer ``flat`` (laid out by ``layout``), and
    their gradient ``grad`` (as ``flat``); ``layout.rows`` networks per member (a twin
    critic: 2). ``weights[l]`` [R, in, out] and ``biases[l]`` [R, 1, out] are views.

    ``forward_keep`` returns what ``backward`` (the parameters' gradients, into ``grad``) and
    ``input_grad`` (the gradient with respect to some input columns, no parameter's) need: the
    input and each hidden layer's output."""

    def __init__(
        self, layout: Layout, flat: torch.Tensor, grad: torch.Tensor | None = None
    ) -> None:
        self.layout = layout
        self.flat = flat
        self.grad = torch.zeros_like(flat) if grad is None else grad
        blocks, grad_blocks = layout.blocks(flat), layout.blocks(self.grad)
        self._views(blocks[::2], blocks[1::2], grad_blocks[::2], grad_blocks[1::2])
        self._first: StackedMLP | None = None

    def _views(self, stored: list, biases: list, grad_stored: list, grad_biases: list) -> None:
        """The layers' weights as stored, biases, and their gradients' (views)."""
        transposed = self.transposed = self.layout.transposed
        self.stored, self.biases = stored, biases
        self.grad_stored, self.grad_biases = grad_stored, grad_biases
        # x @ W: [R, in, out]; the backward's g @ W^T: [R, out, in]
        self.weights = [w.mT for w in self.stored] if transposed else self.stored
        self._back = self.stored if transposed else [w.mT for w in self.stored]
        self._layers = list(zip(self.weights, self.biases, strict=True))
        # the backward's layers, last first: where their gradients go, what passes it back
        self._backward = list(zip(grad_stored, grad_biases, self._back, strict=True))[::-1]
        self._input_columns: dict[int, torch.Tensor] = {}

    @classmethod
    def zeros(
        cls, sizes: Sequence[int], networks: int, rows: int = 1, transposed: bool = False
    ) -> StackedMLP:
        layout = Layout(tuple(sizes), networks, rows, transposed)
        return cls(layout, torch.zeros(layout.size))

    @classmethod
    def of(cls, stacks: Sequence[StackedMLP], device: Device = "cpu") -> StackedMLP:
        """The networks of ``stacks`` (one layout each, one member each) stacked in their
        order, as a copy on ``device``."""
        first = stacks[0].layout
        layout = Layout(first.sizes, first.rows * len(stacks), first.rows, first.transposed)
        flat = torch.zeros(layout.size)
        for k, stack in enumerate(stacks):
            for mine, theirs in zip(layout.member_blocks(flat, k), stack.blocks(), strict=True):
                mine.copy_(theirs)
        return cls(layout, flat.to(device))

    def blocks(self, k: int = 0) -> list[torch.Tensor]:
        """Member k's parameters, block by block (views)."""
        return self.layout.member_blocks(self.flat, k)

    @property
    def rows(self) -> int:
        return self.layout.rows

    @property
    def members(self) -> int:
        return self.layout.members

    def member_rows(self, k: int) -> slice:
        return slice(k * self.rows, (k + 1) * self.rows)

    def every_other(self) -> StackedMLP:
        """Each member's first network (rows 0, 2, 4, ...: a twin critic's Q_1), as views;
        for the forward and ``input_grad`` only."""
        if self._first is None:
            first = self._first = StackedMLP.__new__(StackedMLP)
            step, layout = self.rows, self.layout
            # rows 1: its own buffer would be laid out so; these views are not one buffer
            first.layout = Layout(layout.sizes, layout.members, 1, layout.transposed)
            first._first = None
            first._views(
                *([t[::step] for t in ts] for ts in (self.stored, self.biases)),
                *([t[::step] for t in ts] for ts in (self.grad_stored, self.grad_biases)),
            )
        return self._first

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[R, B, in] -> [R, B, out]."""
        last = len(self._layers) - 1
        for i, (weight, bias) in enumerate(self._layers):
            x = torch.baddbmm(bias, x, weight)
            if i < last:
                x.relu_()
        return x

    def forward_keep(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """``forward``, and the input of each layer (what the backward passes need)."""
        inputs = [x]
        last = len(self._layers) - 1
        for i, (weight, bias) in enumerate(self._layers):
            x = torch.baddbmm(bias, x, weight)
            if i < last:
                x.relu_()
                inputs.append(x)
        return x, inputs

    def backward(self, inputs: list[torch.Tensor], grad_out: torch.Tensor) -> None:
        """d/d parameters of sum(grad_out * output), into ``grad``: each network its own."""
        grad, transposed = grad_out, self.transposed
        layer = len(inputs)
        for grad_weight, grad_bias, back in self._backward:
            layer -= 1
            x = inputs[layer]
            if transposed:
                torch.bmm(grad.mT, x, out=grad_weight)
            else:
                torch.bmm(x.mT, grad, out=grad_weight)
            torch.sum(grad, dim=1, keepdim=True, out=grad_bias)
            if layer:
                grad = torch.bmm(grad, back)
                RELU_BACKWARD_INTO(grad, x, 0.0, grad_input=grad)

    def input_grad(
        self, inputs: list[torch.Tensor], first: int, grad_out: torch.Tensor | float
    ) -> torch.Tensor:
        """d/d input[..., first:] of sum(grad_out * output) (the critic's action gradient in an
        actor step); no parameter's gradient. ``grad_out`` a number: the same for every row of
        a one-column output, whose weight row times it is then the gradient (as a matmul of the
        constant would give it, for the whole batch at once)."""
        back = self._back
        last = len(back) - 1
        if isinstance(grad_out, float):
            grad = back[last] * grad_out  # [R, 1, n], broadcast over the batch just below
        else:
            grad = torch.bmm(grad_out, back[last])
        grad = RELU_BACKWARD(grad, inputs[last], 0.0)
        for i in range(last - 1, 0, -1):
            grad = torch.bmm(grad, back[i])
            RELU_BACKWARD_INTO(grad, inputs[i], 0.0, grad_input=grad)
        columns = self._input_columns.get(first)
        if columns is None:
            columns = self._input_columns[first] = back[0][:, :, first:]
        return torch.bmm(grad, columns)


class FlatAdam:
    """``torch.optim.Adam`` (its fused kernel, default betas and eps) on a flat parameter
    buffer ``param`` and its gradient ``grad``, one step count per member (member k's part of
    the buffer: as ``layout`` says, or entry k without one): ``step(members)`` moves those
    members' parameters, moments and step counts, and nothing else (not a masked member's
    numbers, not even where they are NaN)."""

    def __init__(
        self,
        param: torch.Tensor,
        grad: torch.Tensor,
        lr: float,
        members: int,
        layout: Layout | None = None,
    ) -> None:
        self.param, self.grad, self.lr = param, grad, float(lr)
        self.exp_avg = torch.zeros_like(param)
        self.exp_avg_sq = torch.zeros_like(param)
        # as torch's fused Adam keeps them: float32, on the parameters' device
        self.steps = torch.zeros(members, dtype=torch.float32, device=param.device)
        self._one = torch.ones((), device=param.device)  # a tensor: a Python 1 costs a copy
        self.layout = layout
        step_views = self.steps.unbind()
        self._members = []
        for k, step in enumerate(step_views):
            lists = [self._chunks(t, k) for t in self.buffers()]
            self._members.append((*lists, [step] * len(lists[0])))
        self._step_views = list(step_views)
        self._all = self._lists(range(members))

    def _lists(self, members: Iterable[int]) -> list[list[torch.Tensor]]:
        """The fused kernel's five tensor lists for ``members``."""
        return [[t for k in members for t in self._members[k][i]] for i in range(5)]

    def _chunks(self, buffer: torch.Tensor, k: int) -> list[torch.Tensor]:
        """Member k's part of ``buffer``, as few 1-d views as it is contiguous in."""
        return [buffer[k : k + 1]] if self.layout is None else self.layout.member_chunks(buffer, k)

    def _blocks(self, buffer: torch.Tensor, k: int) -> list[torch.Tensor]:
        """Member k's part of ``buffer``, block by block (what another layout's matches)."""
        return [buffer[k : k + 1]] if self.layout is None else self.layout.member_blocks(buffer, k)

    @classmethod
    def of(cls, net: StackedMLP, lr: float) -> FlatAdam:
        return cls(net.flat, net.grad, lr, net.members, net.layout)

    def buffers(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.param, self.grad, self.exp_avg, self.exp_avg_sq

    def step(self, members: Sequence[int] | None = None) -> None:
        """One Adam step of ``members`` (all when None) on the gradient in ``grad``."""
        if members is None:
            params, grads, exp_avgs, exp_avg_sqs, steps = self._all
            self.steps.add_(self._one)
        else:
            if not members:
                return
            params, grads, exp_avgs, exp_avg_sqs, steps = self._lists(members)
            torch._foreach_add_([self._step_views[k] for k in members], 1)
        torch._fused_adam_(
            params,
            grads,
            exp_avgs,
            exp_avg_sqs,
            [],
            steps,
            lr=self.lr,
            beta1=ADAM_BETAS[0],
            beta2=ADAM_BETAS[1],
            weight_decay=0.0,
            eps=ADAM_EPS,
            amsgrad=False,
            maximize=False,
        )

    @torch.no_grad()
    def load_member(self, k: int, source: FlatAdam, source_k: int = 0) -> None:
        """Member ``k``'s moments and step count from ``source``'s member ``source_k``."""
        for mine, theirs in ((self.exp_avg, source.exp_avg), (self.exp_avg_sq, source.exp_avg_sq)):
            for a, b in zip(self._blocks(mine, k), source._blocks(theirs, source_k), strict=True):
                a.copy_(b)
        self._step_views[k].copy_(source._step_views[source_k])


def soft_update(
    pairs: Sequence[tuple[StackedMLP, StackedMLP]], tau: float, members: Sequence[int] | None
) -> None:
    """theta' <- tau * theta + (1 - tau) * theta' for each (target, online) pair, of the
    ``members`` given (all when None): one foreach lerp."""
    targets: list[torch.Tensor] = []
    online: list[torch.Tensor] = []
    for target, net in pairs:
        if members is None:
            targets.append(target.flat)
            online.append(net.flat)
            continue
        for k in members:
            targets += target.layout.member_chunks(target.flat, k)
            online += net.layout.member_chunks(net.flat, k)
    if targets:
        torch._foreach_lerp_(targets, online, tau)


@dataclass
class ActorCriticStacks:
    """What an actor-critic update works on: the stacks of the actor, the critic and their
    Polyak averages, the two Adams, and the action box (h, o), broadcast over [M, B, |A|]."""

    actor: StackedMLP
    critic: StackedMLP
    actor_target: StackedMLP
    critic_target: StackedMLP
    actor_adam: FlatAdam
    critic_adam: FlatAdam
    box: tuple[torch.Tensor, torch.Tensor]

    def soft_update(self, tau: float, members: Sequence[int] | None = None) -> None:
        pairs = ((self.actor_target, self.actor), (self.critic_target, self.critic))
        soft_update(pairs, tau, members)
