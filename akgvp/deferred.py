"""Rollout-batched weight gradients for layers used once per time step.

A recurrent navigator applies the same ``Linear`` at every step of a T-step rollout. Autograd
then computes its weight gradient as T separate ``(4H, B) @ (B, I)`` products (B = a few rows)
and adds them up one by one: on a CPU that is memory-bound work on a full-size weight matrix per
step, and it was the largest item of a training step's profile (``docs/training.md``, Speed).

:class:`DeferredLinear` is an ``nn.Linear`` (same parameters, same state-dict keys, same
forward) whose backward, while a :func:`deferred_weight_grads` block is open, returns only the
input's gradient and leaves the pair ``(grad_out, input)`` on the layer's tape; :func:`flush`
then adds ``grad_out^T @ input`` over the whole rollout in ONE matmul to ``weight.grad`` (and
``grad_out.sum(0)`` to ``bias.grad``). The result is the same gradient (sums reassociated, so
equal up to float rounding); outside the block the layer is a plain ``nn.Linear``. Under bf16
autocast the forward runs in bf16 (autocast's cached weight cast) and both gradient products in
fp32 from the recorded bf16 values.

``DeferredLinear(..., defer_input=True)`` batches the *input's* gradient over the rollout too,
for a layer whose input is not needed by the rest of the backward pass: its input's graph
reaches the loss only through this layer (the GCN's input, whose only other path is the eq.-4
recurrence to lambda). In the block the layer consumes a detached copy of the input, so the
main ``backward()`` neither multiplies ``grad_out @ W`` at every step nor walks the input's
graph; :func:`flush` then computes ``grad_out @ W`` for all steps in ONE matmul and continues
the backward pass from those inputs with one ``torch.autograd.backward`` call (until no layer
has pending inputs), before the weight gradients. The same gradients, up to float rounding
(``tests/test_deferred.py``).
"""

from __future__ import annotations

import contextlib

import torch
from torch import Tensor, nn

from . import kernels
from .replay import ReplayLinear


class _TapedLinear(torch.autograd.Function):
    """``y = [x, tail] W^T + b`` (``tail`` optional, concatenated on the last dim); backward
    returns dL/dx and dL/dtail, each only where needed (the columns of W it needs), and records
    ``(dL/dy, [x, tail])`` on ``tape``."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor | None, tape: list, tail: Tensor | None = None):
        inp = x if tail is None else torch.cat([x, tail], -1)
        ctx.save_for_backward(inp, weight)
        ctx.tape, ctx.width = tape, x.shape[-1]
        return kernels.linear(inp, weight, bias)

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        inp, weight = ctx.saved_tensors
        ctx.tape.append((grad_out, inp))
        g, w = grad_out.to(weight.dtype), ctx.width
        need_x, need_tail = ctx.needs_input_grad[0], ctx.needs_input_grad[4]
        g2 = g.reshape(-1, g.shape[-1])
        if need_x and need_tail:
            gi = kernels.mm(g2, weight).view(*g.shape[:-1], -1).to(inp.dtype)
            return gi[..., :w], None, None, None, gi[..., w:]
        grad_x = kernels.mm(g2, weight[:, :w]).view(*g.shape[:-1], -1).to(inp.dtype) if need_x else None
        grad_tail = kernels.mm(g2, weight[:, w:]).view(*g.shape[:-1], -1).to(inp.dtype) if need_tail else None
        return grad_x, None, None, None, grad_tail


class _InputSlot:
    """One call of a ``defer_input`` layer: its input (with its graph) and, after the main
    backward, the gradient of its output."""

    __slots__ = ("x", "grad_out")

    def __init__(self, x: Tensor):
        self.x, self.grad_out = x, None


class _SlotGrad(torch.autograd.Function):
    """Identity on the layer's output that stores the output's gradient in ``slot``."""

    @staticmethod
    def forward(ctx, y: Tensor, slot: _InputSlot):
        ctx.slot = slot
        return y.view_as(y)

    @staticmethod
    def backward(ctx, grad: Tensor):
        ctx.slot.grad_out = grad if ctx.slot.grad_out is None else ctx.slot.grad_out + grad
        return grad, None


class DeferredLinear(ReplayLinear):
    """``nn.Linear`` whose weight gradient (and, with ``defer_input``, its input's gradient) can
    be batched over a rollout (module docstring).

    ``x (..., in) -> (..., out)``. Inside :func:`deferred_weight_grads` the weight and bias get
    their gradient only at :func:`flush`. With a :class:`~akgvp.replay.Recording` attached it is
    a :class:`~akgvp.replay.ReplayLinear` (the learner that recomputes its rollout batched).
    """

    tape: list | None = None
    pending: list | None = None

    def __init__(self, in_features: int, out_features: int, bias: bool = True, *, defer_input: bool = False):
        super().__init__(in_features, out_features, bias)
        self.defer_input = defer_input

    def forward(self, x: Tensor, tail: Tensor | None = None) -> Tensor:
        """The input is ``x`` or ``[x, tail]`` concatenated on the last dim, ``(..., in)``; with
        ``defer_input`` x's gradient is the deferred one (an LSTM cell's ``(x, h)``: h's gradient
        is needed by the step before)."""
        if self.tape is None or not torch.is_grad_enabled() or self.recording is not None:
            return super().forward(x, tail)
        slot = None
        if self.defer_input and x.requires_grad:
            slot = _InputSlot(x)
            self.pending.append(slot)
            x = x.detach()
        y = _TapedLinear.apply(x, self.weight, self.bias, self.tape, tail)
        return y if slot is None else _SlotGrad.apply(y, slot)


def _layers(model: nn.Module) -> list[DeferredLinear]:
    return [m for m in model.modules() if isinstance(m, DeferredLinear)]


@contextlib.contextmanager
def deferred_weight_grads(model: nn.Module):
    """Within the block, forward passes of ``model``'s :class:`DeferredLinear` layers record
    instead of computing weight gradients; call :func:`flush` after ``backward()``."""
    layers = _layers(model)
    for m in layers:
        m.tape, m.pending = [], []
    try:
        yield
    finally:
        flush(model)
        for m in layers:
            m.tape = m.pending = None


def _backward_pending(layers: list[DeferredLinear]) -> bool:
    """One round of deferred input gradients: per layer one ``grad_out @ W`` over all its calls,
    then one backward pass from all those inputs. Returns whether there was any."""
    xs, grads = [], []
    for m in layers:
        slots = [s for s in (m.pending or ()) if s.grad_out is not None]
        if not slots:
            continue
        m.pending[:] = [s for s in m.pending if s.grad_out is None]  # reached by a later round, or never
        g = torch.cat([s.grad_out.reshape(-1, m.out_features) for s in slots]).to(m.weight.dtype)
        width = slots[0].x.shape[-1]  # the deferred part: the first ``width`` input features
        gx = kernels.mm(g, m.weight[:, :width]).split([s.grad_out[..., 0].numel() for s in slots])
        xs += [s.x for s in slots]
        grads += [gi.view(s.x.shape).to(s.x.dtype) for gi, s in zip(gx, slots, strict=True)]
    if xs:
        torch.autograd.backward(xs, grads)
    return bool(xs)


def flush(model: nn.Module) -> None:
    """Finish the deferred input gradients (:func:`_backward_pending`, repeated while it adds
    more), then turn every recorded ``(grad_out, input)`` into one weight-gradient matmul per
    layer."""
    layers = _layers(model)
    while _backward_pending(layers):
        pass
    for m in layers:
        if not m.tape:
            continue
        g = torch.cat([t[0].reshape(-1, t[0].shape[-1]) for t in m.tape]).to(m.weight.dtype)
        x = torch.cat([t[1].reshape(-1, t[1].shape[-1]) for t in m.tape]).to(m.weight.dtype)
        m.tape.clear()
        gw = kernels.mm(g.t(), x)
        m.weight.grad = gw if m.weight.grad is None else m.weight.grad.add_(gw)
        if m.bias is not None:
            gb = g.sum(0)
            m.bias.grad = gb if m.bias.grad is None else m.bias.grad.add_(gb)
