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
"""

from __future__ import annotations

import contextlib

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class _TapedLinear(torch.autograd.Function):
    """``y = x W^T + b``; backward returns dL/dx and records ``(dL/dy, x)`` on ``tape``."""

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor | None, tape: list):
        ctx.save_for_backward(x, weight)
        ctx.tape = tape
        return F.linear(x, weight, bias)

    @staticmethod
    def backward(ctx, grad_out: Tensor):
        x, weight = ctx.saved_tensors
        ctx.tape.append((grad_out, x))
        grad_x = (grad_out.to(weight.dtype) @ weight).to(x.dtype) if ctx.needs_input_grad[0] else None
        return grad_x, None, None, None


class DeferredLinear(nn.Linear):
    """``nn.Linear`` whose weight gradient can be batched over a rollout (module docstring).

    ``x (B, in) -> (B, out)``. Inside :func:`deferred_weight_grads` the weight and bias get their
    gradient only at :func:`flush`.
    """

    tape: list | None = None

    def forward(self, x: Tensor) -> Tensor:
        if self.tape is None or not torch.is_grad_enabled():
            return super().forward(x)
        return _TapedLinear.apply(x, self.weight, self.bias, self.tape)


def _layers(model: nn.Module) -> list[DeferredLinear]:
    return [m for m in model.modules() if isinstance(m, DeferredLinear)]


@contextlib.contextmanager
def deferred_weight_grads(model: nn.Module):
    """Within the block, forward passes of ``model``'s :class:`DeferredLinear` layers record
    instead of computing weight gradients; call :func:`flush` after ``backward()``."""
    layers = _layers(model)
    for m in layers:
        m.tape = []
    try:
        yield
    finally:
        flush(model)
        for m in layers:
            m.tape = None


def flush(model: nn.Module) -> None:
    """Turn every recorded ``(grad_out, input)`` into one weight-gradient matmul per layer."""
    for m in _layers(model):
        if not m.tape:
            continue
        g = torch.cat([t[0].reshape(-1, t[0].shape[-1]) for t in m.tape]).to(m.weight.dtype)
        x = torch.cat([t[1].reshape(-1, t[1].shape[-1]) for t in m.tape]).to(m.weight.dtype)
        m.tape.clear()
        gw = g.t() @ x
        m.weight.grad = gw if m.weight.grad is None else m.weight.grad.add_(gw)
        if m.bias is not None:
            gb = g.sum(0)
            m.bias.grad = gb if m.bias.grad is None else m.bias.grad.add_(gb)
