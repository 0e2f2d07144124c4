"""The navigators' multi-layer LSTM: stepped while acting, replayed over a whole rollout in the
recompute (:mod:`akgvp.replay`).

Acting calls :meth:`LSTMStack.forward` once per step; it records each step's state in and out
and the gate activations it computed (its cells, :class:`~akgvp.deferred.DeferredLinear`, so
replayable linears, record their products too). The learner's recompute calls :meth:`LSTMStack.sequence` once for the whole
rollout: its forward returns the recorded outputs (nothing is multiplied again) and its backward
(:class:`_LSTMSequence`) is back-propagation through time written out: per step only the
recurrent product ``dgates_t @ W_hh`` (B rows), the rest as one product over all T*B rows per
layer (``dW = dgates^T [x, h_prev]``, ``dx = dgates W_ih``). Episodes that start in the middle of
the rollout had their rows reset to the zero state (``Navigator._reset_rows``): no gradient flows
from those rows back to the step before.

torch's fused ``nn.LSTM`` cannot take this place: it runs a sequence from one initial state and
has no way to reset some rows in the middle of it.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from .. import kernels
from ..deferred import DeferredLinear
from ..replay import Recorded


class LSTMStack(Recorded, nn.Module):
    """A multi-layer LSTM stepped one time step at a time, ``x (B, I)``, ``h, c (B, L, H)``.

    The same function as ``nn.LSTM(I, H, L)`` (gate order i, f, g, o; default uniform
    ``+-1/sqrt(H)`` init; biases zeroed as the released code does), written as one fused
    ``Linear([x, h] -> 4H)`` per layer: on CPU the backward of ``nn.LSTM`` called step by step
    is ~8x slower than this (measured on this project's 2-core machine). The cells are
    :class:`~akgvp.deferred.DeferredLinear`, so the taped learner can batch their weight
    gradients over a rollout, and layer 0's gradient for ``x`` (not recurrent) too.
    """

    def __init__(self, in_dim: int, hidden: int, layers: int):
        super().__init__()
        self.hidden, self.layers = hidden, layers
        self.cells = nn.ModuleList(DeferredLinear((in_dim if i == 0 else hidden) + hidden, 4 * hidden, defer_input=i == 0) for i in range(layers))
        k = 1.0 / math.sqrt(hidden)
        for cell in self.cells:
            cell.weight.data.uniform_(-k, k)
            cell.bias.data.fill_(0)

    def forward(self, x: Tensor, h: Tensor, c: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Returns the top layer's output ``(B, H)`` and the next ``h, c (B, L, H)``."""
        if self.replaying:  # a step-by-step recompute: computed here again (the cells replay their products)
            self.take(x.shape[0])
        h_in, c_in = h, c
        hs, cs, acts = [], [], []
        for i, cell in enumerate(self.cells):
            gi, gf, gg, go = cell(x, h[:, i]).chunk(4, 1)
            a = (torch.sigmoid(gi), torch.sigmoid(gf), torch.tanh(gg), torch.sigmoid(go))
            ci = a[1] * c[:, i] + a[0] * a[2]
            tc = torch.tanh(ci)
            x = a[3] * tc
            hs.append(x)
            cs.append(ci)
            acts += [*a, tc]
        h, c = torch.stack(hs, 1), torch.stack(cs, 1)
        if self.acting:
            self.record(h_in, c_in, h, *acts)
        return x, h, c

    def sequence(self, x: Tensor, keep: Tensor) -> Tensor:
        """The top layer's output ``(T*B, H)`` at every step of the rollout being replayed, with
        gradients for ``x (T*B, I)`` (the layer-0 inputs of every step, time-major) and the cells.
        ``keep (T, B)`` bool: False where that step started a new episode (its state was reset)."""
        if not self.replaying:
            raise RuntimeError("LSTMStack.sequence replays an acting pass: call it inside Recording.replaying")
        rows = keep.numel()
        h_in, c_in, h_out, *acts = self.take_stacked(rows)
        for cell in self.cells:  # their products are in ``acts`` already
            cell.take(rows)
        params = [*acts, *(c.weight for c in self.cells), *(c.bias for c in self.cells)]
        return _LSTMSequence.apply(x, keep, h_in, c_in, h_out, *params)


class _LSTMSequence(torch.autograd.Function):
    """Forward: the recorded top-layer outputs. Backward: BPTT over the recorded values (module
    docstring). Inputs: ``x (T*B, I)``, ``keep (T, B)``, the recorded ``h_in, c_in, h_out
    (T*B, L, H)``, then per layer the five recorded activations ``(T*B, H)`` (gates i, f, g, o
    and tanh of the new cell state), the weights and biases."""

    @staticmethod
    def forward(ctx, x, keep, h_in, c_in, h_out, *params):
        n = h_in.shape[1]
        ctx.save_for_backward(x, keep, h_in, c_in, h_out, *params[:6 * n])
        ctx.n_layers = n
        return h_out[:, -1].clone()

    @staticmethod
    def backward(ctx, grad_y: Tensor):
        x, keep, h_in, c_in, h_out, *rest = ctx.saved_tensors
        n = ctx.n_layers
        acts, weights = rest[:5 * n], rest[5 * n:]
        t_len, b = keep.shape
        kf = keep.to(torch.float32).unsqueeze(-1)
        g_out = grad_y.float().view(t_len, b, -1)
        g_w, g_b, g_x = [None] * n, [None] * n, None
        for layer in reversed(range(n)):
            x_l = x if layer == 0 else h_out[:, layer - 1]
            g_pre = _layer_backward(g_out, acts[5 * layer:5 * layer + 5], c_in[:, layer], weights[layer], kf)
            w = weights[layer]
            inp = torch.cat([x_l.to(w.dtype), h_in[:, layer].to(w.dtype)], -1)
            g_w[layer], g_b[layer] = kernels.mm(g_pre.t(), inp), g_pre.sum(0)
            g_in = kernels.mm(g_pre, w[:, :x_l.shape[-1]])
            if layer:
                g_out = g_in.view(t_len, b, -1)
            else:
                g_x = g_in.to(x.dtype) if ctx.needs_input_grad[0] else None
        return (g_x, None, None, None, None, *([None] * 5 * n), *g_w, *g_b)


def _layer_backward(g_out: Tensor, acts: list[Tensor], c_prev: Tensor, weight: Tensor, keep: Tensor) -> Tensor:
    """One layer's gate-pre-activation gradients ``(T*B, 4H)`` from the gradients of its outputs
    ``g_out (T, B, H)``: the recurrence backwards in time, ``keep (T, B, 1)`` cutting it where a
    row was reset. ``acts``: the gates i, f, g, o and tanh(c) of every step, ``(T*B, H)`` each."""
    t_len, b, hidden = g_out.shape
    i, f, g, o, tc = (v.float().view(t_len, b, hidden) for v in acts)
    c_prev = c_prev.float().view(t_len, b, hidden)
    k_ifg = torch.stack([g * i * (1 - i), c_prev * f * (1 - f), i * (1 - g * g)], 2)  # d pre / dc, gates i, f, g
    k_o = tc * o * (1 - o)  # d pre_o / dh
    dc_dh = o * (1 - tc * tc)
    w_hh = weight[:, weight.shape[1] - hidden:].float().contiguous()  # one copy, not one per step (akgvp.kernels: padded rows)
    d_pre = torch.empty(t_len, b, 4, hidden, dtype=torch.float32, device=g_out.device)
    dh_next = dc_next = None
    for t in reversed(range(t_len)):
        dh = g_out[t] if dh_next is None else g_out[t] + dh_next
        dc = dh * dc_dh[t] if dc_next is None else torch.addcmul(dc_next, dh, dc_dh[t])
        torch.mul(dc.unsqueeze(1), k_ifg[t], out=d_pre[t, :, :3])
        torch.mul(dh, k_o[t], out=d_pre[t, :, 3])
        if t:
            dh_next = kernels.mm(d_pre[t].view(b, 4 * hidden), w_hh).mul_(keep[t])
            dc_next = (dc * f[t]).mul_(keep[t])
    return d_pre.view(t_len * b, 4 * hidden)
