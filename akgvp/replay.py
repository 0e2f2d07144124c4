"""Record while acting, replay in the recompute: what the learner's two passes over a rollout share.

The A3C learner (:mod:`akgvp.rl.a3c`) acts step by step without autograd, then recomputes the
rollout once with gradients, batched over its T*B rows (``Navigator.sequence``). Both passes must
see the same random draws (dropout masks, AKGVP-CI's training-time zeroing), and the recompute
reuses what the acting pass already computed instead of computing it again: the outputs of the
expensive layers (their forward is done; only their backward is left) and the per-step values of
recurrent state (LSTM states, adapted graph nodes).

A :class:`Recording` carries them. While acting (``rec.acting(model)``) every :class:`Recorded`
submodule of the model appends one *item* (a tuple of tensors, batch first) per call; in the
recompute (``rec.replaying(model)``) a call over R rows takes the items that cover those R rows,
oldest first: one item for a step-by-step recompute, T items for a batched one (rows in time-major
order, row ``t * B + b``). When the replay ends every item must have been taken, so a recompute
that skips or repeats a draw fails loudly instead of training on other masks.

Items hold references to the acting pass's tensors (no copies); they live until the update ends.
"""

from __future__ import annotations

import contextlib
from collections import deque

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from . import kernels

ACTING, REPLAYING = "acting", "replaying"


class Recording:
    """What one rollout's acting pass recorded, per :class:`Recorded` module (module docstring)."""

    def __init__(self):
        self.mode: str | None = None
        self._items: dict[int, deque] = {}

    @contextlib.contextmanager
    def acting(self, model: nn.Module):
        """Every :class:`Recorded` submodule of ``model`` records one item per call."""
        with self._attached(model, ACTING):
            yield self

    @contextlib.contextmanager
    def replaying(self, model: nn.Module):
        """Every :class:`Recorded` submodule of ``model`` takes its items back; at the end all must
        have been taken."""
        with self._attached(model, REPLAYING):
            yield self
            left = {k: len(q) for k, q in self._items.items() if q}
            if left:
                raise RuntimeError(f"the recompute left {sum(left.values())} recorded item(s) of {len(left)} module(s) untaken: "
                                   "it did not replay what the acting pass drew and computed")

    @contextlib.contextmanager
    def _attached(self, model: nn.Module, mode: str):
        mods = [m for m in model.modules() if isinstance(m, Recorded)]
        if any(m.recording is not None for m in mods):
            raise RuntimeError("a Recording is already attached to this model")
        self.mode = mode
        for m in mods:
            m.recording = self
        try:
            yield
        finally:
            for m in mods:
                m.recording = None
            self.mode = None

    def put(self, module: nn.Module, *item: Tensor) -> None:
        """Append one item (tensors with the call's rows first) for ``module``."""
        self._items.setdefault(id(module), deque()).append(item)

    def take(self, module: nn.Module, rows: int) -> list[tuple[Tensor, ...]]:
        """The oldest items of ``module`` that together hold exactly ``rows`` rows."""
        q, out, n = self._items.get(id(module)), [], 0
        while n < rows and q:
            out.append(q.popleft())
            n += out[-1][0].shape[0]
        if n != rows:
            raise RuntimeError(f"{type(module).__name__}: the recompute asks for {rows} rows, the acting pass recorded "
                               f"{n} in the items left")
        return out


class Recorded:
    """Mixin of modules that record while acting and replay in the recompute (module docstring).
    ``recording`` is the attached :class:`Recording` or None (plain module: evaluation, the
    taped reference learner, any other use)."""

    recording: Recording | None = None

    @property
    def acting(self) -> bool:
        return self.recording is not None and self.recording.mode == ACTING

    @property
    def replaying(self) -> bool:
        return self.recording is not None and self.recording.mode == REPLAYING

    def record(self, *item: Tensor) -> None:
        self.recording.put(self, *item)

    def take(self, rows: int) -> list[tuple[Tensor, ...]]:
        return self.recording.take(self, rows)

    def take_stacked(self, rows: int) -> list[Tensor]:
        """:meth:`take`, each item position concatenated over the items."""
        items = self.take(rows)
        return [torch.cat(parts) for parts in zip(*items, strict=True)]


def is_replaying(module: nn.Module) -> bool:
    """Whether ``module`` (a :class:`Recorded` one) is being replayed, i.e. a batched recompute
    may use what the acting pass recorded."""
    return isinstance(module, Recorded) and module.replaying


def dropout(x: Tensor, p: float) -> tuple[Tensor, Tensor]:
    """``F.dropout(x, p, training=True)`` and the scaled 0/1 mask it multiplied ``x`` by, drawn as
    it draws it: on the CPU ``empty_like(x).bernoulli_(1 - p) / (1 - p)`` (the same draws from
    torch's generator, and the result bit for bit; tested), elsewhere ``torch.native_dropout``,
    which ``F.dropout`` calls there."""
    if x.device.type == "cpu":
        noise = torch.empty_like(x).bernoulli_(1 - p).div_(1 - p)
        return x * noise, noise
    out, mask = torch.native_dropout(x, p, True)
    return out, mask.to(x.dtype) * (1.0 / (1 - p))


class Dropout(Recorded, nn.Dropout):
    """``nn.Dropout`` whose masks are recorded while acting and replayed in the recompute.
    Plain (no recording attached) it is ``F.dropout``; in evaluation the identity."""

    def forward(self, x: Tensor) -> Tensor:
        if not self.training or self.p == 0:
            return x
        if self.replaying:
            return x * self.take_stacked(x.shape[0])[0]
        if not self.acting:
            return F.dropout(x, self.p, True)
        out, noise = dropout(x, self.p)
        self.record(noise)
        return out


class RandomKeep(Recorded, nn.Module):
    """``(R, 1, 1, 1)`` float mask, 0 with probability ``p`` per row (the released training-time
    ``rand_zero``, drawn at every step; per row because a batch holds several episodes), recorded
    while acting and replayed in the recompute."""

    def __init__(self, p: float):
        super().__init__()
        self.p = p

    def forward(self, rows: int, device: torch.device | None = None) -> Tensor:
        if self.replaying:
            return self.take_stacked(rows)[0]
        keep = (torch.rand(rows, device=device) >= self.p).float().view(rows, 1, 1, 1)
        if self.acting:
            self.record(keep)
        return keep


class _Replayed(torch.autograd.Function):
    """``y = [x, tail] W^T + b`` whose value ``ys`` (concatenated) the acting pass computed: the
    forward only concatenates; the backward is the linear layer's, each product over all rows at
    once: ``dx = g W`` (the columns of x), ``dtail`` likewise, ``dW = g^T [x, tail]``, ``db = sum g``.
    In fp32 from whatever dtype the rows carry (bf16 autocast)."""

    @staticmethod
    def forward(ctx, x: Tensor, tail: Tensor | None, weight: Tensor, bias: Tensor | None, *ys: Tensor) -> Tensor:
        ctx.save_for_backward(x, tail, weight)
        ctx.has_bias, ctx.n_ys = bias is not None, len(ys)
        return torch.cat(ys)

    @staticmethod
    def backward(ctx, grad: Tensor):
        x, tail, w = ctx.saved_tensors
        need_x, need_tail, need_w, need_b = ctx.needs_input_grad[:4]
        g = grad.to(w.dtype)
        width = x.shape[-1]
        g2 = g.reshape(-1, g.shape[-1])
        gx = kernels.mm(g2, w[:, :width]).view(*g.shape[:-1], width).to(x.dtype) if need_x else None
        gtail = kernels.mm(g2, w[:, width:]).view(*g.shape[:-1], -1).to(tail.dtype) if need_tail else None
        gw = gb = None
        if need_w:
            inp = x if tail is None else torch.cat([x, tail], -1)
            gw = kernels.mm(g2.t(), inp.reshape(-1, inp.shape[-1]).to(w.dtype))
        if need_b and ctx.has_bias:
            gb = g2.sum(0)
        return (gx, gtail, gw, gb, *([None] * ctx.n_ys))


def replayed_linear(x: Tensor, weight: Tensor, bias: Tensor | None, ys: list[Tensor], tail: Tensor | None = None) -> Tensor:
    """``F.linear([x, tail], weight, bias)`` with its value taken from the recorded ``ys`` (rows
    of x = the rows of ``ys`` together) and the linear layer's gradients (:class:`_Replayed`)."""
    return _Replayed.apply(x, tail, weight, bias, *ys)


class ReplayLinear(Recorded, nn.Linear):
    """``nn.Linear`` (same parameters and state-dict keys) that records its output while acting
    and, in the recompute, returns the recorded output with the linear layer's backward
    (:func:`replayed_linear`): its forward product is done once per rollout step, not twice. For
    layers whose product is worth skipping (the GCN, the LSTM cells, wide row embeddings)."""

    def forward(self, x: Tensor, tail: Tensor | None = None) -> Tensor:
        """The input is ``x`` or ``[x, tail]`` concatenated on the last dim, ``(..., in) -> (..., out)``."""
        if self.replaying:
            return replayed_linear(x, self.weight, self.bias, [it[0] for it in self.take(x.shape[0])], tail)
        y = self.plain_forward(x, tail)
        if self.acting:
            self.record(y)
        return y

    def plain_forward(self, x: Tensor, tail: Tensor | None) -> Tensor:
        return kernels.linear(x if tail is None else torch.cat([x, tail], -1), self.weight, self.bias)
