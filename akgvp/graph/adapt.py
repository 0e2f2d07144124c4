"""Graph adaptation, eq. 4, as a torch module with a trainable lambda."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class GraphAdaptation(nn.Module):
    """Eq. 4: ``delta(V^t) = lambda I_ZC f^T + (I - lambda I_ZC I_ZC^T) delta(V^{t-1})``.

    Row Z_C becomes ``lambda f + (1 - lambda) v_ZC``; every other node stays. ``lambda`` is one
    trainable scalar shared by all room types, initialised to ``lambda_init`` (HOZ: 0.005) and
    used as is (no clamp: eq. 4 has none, and a clamp would stop its gradient).
    """

    def __init__(self, lambda_init: float = 0.005):
        super().__init__()
        self.lam = nn.Parameter(torch.tensor(float(lambda_init)))

    def forward(self, nodes: Tensor, zone: Tensor, observed: Tensor, update: Tensor) -> Tensor:
        """``nodes (B, M, D)``, ``zone (B,)`` long Z_C, ``observed (B, D)`` f_(x_t,z_t),
        ``update (B,)`` bool (rows without update keep their nodes) -> ``(B, M, D)``.

        Computes only the moved node of each updated row (:class:`_MoveRows`; the other nodes
        are copied instead of being multiplied by 1 and added to 0): the same numbers as
        :func:`eq4_formula`, with or without autograd."""
        if not torch.is_grad_enabled():
            return _move_rows(nodes, self.lam, zone, observed, update)
        return _MoveRows.apply(nodes, self.lam, zone, observed, update)

    def sequence(self, adapted: list[Tensor], moved_from: Tensor, zone: Tensor, observed: Tensor, update: Tensor,
                 keep: Tensor) -> Tensor:
        """The adapted nodes of every step of a rollout, ``(T, B, M, D)``, as a function of lambda:
        their values are the acting pass's (``adapted``: T tensors ``(B, M, D)``, the output of
        :meth:`forward` at each step), the backward is eq. 4's through all T steps
        (:class:`_AdaptedSequence`). Per step ``(T, B, ...)``: ``moved_from (T, B, D)`` the moved
        node before the move, ``zone``, ``observed``, ``update`` as in :meth:`forward`, ``keep``
        False where the step started an episode (its nodes were reset to the initial graph)."""
        return _AdaptedSequence.apply(self.lam, moved_from, zone, observed, update, keep, *adapted)


def eq4_formula(lam: Tensor, nodes: Tensor, zone: Tensor, observed: Tensor, update: Tensor) -> Tensor:
    """Eq. 4 over every node as written (one-hot ``I_ZC``): the reference of :class:`_MoveRows`."""
    sel = nn.functional.one_hot(zone, nodes.shape[1]).to(nodes.dtype) * update.to(nodes.dtype)[:, None]
    step = lam * sel.unsqueeze(-1)  # lambda I_ZC, (B, M, 1)
    return step * observed.unsqueeze(1) + (1 - step) * nodes


def _move_rows(nodes: Tensor, lam: Tensor, zone: Tensor, observed: Tensor, update: Tensor) -> Tensor:
    """Eq. 4 computed on the moved node of each updated row only; the rest is copied."""
    out = nodes.clone()
    rows = update.nonzero().squeeze(1)
    if len(rows):
        z = zone[rows]
        step = lam * torch.ones(len(rows), 1, dtype=nodes.dtype, device=nodes.device)
        out[rows, z] = step * observed[rows] + (1 - step) * nodes[rows, z]
    return out


class _MoveRows(torch.autograd.Function):
    """:func:`_move_rows` with a backward over the moved nodes only.

    The gradients :func:`eq4_formula`'s autograd gives: ``dL/dnodes = (1 - step) g`` (``g``
    itself where ``step`` = 0, computed as a copy), ``dL/dobserved = sum_M step g``, and
    ``dL/dlambda = sum_(b,m) I_ZC (sum_D g f - sum_D g v)`` -- the last summed over the updated
    rows only instead of over all B x M entries, most of them exact zeros, so equal up to the
    order of the float additions (tests/test_fast_paths.py)."""

    @staticmethod
    def forward(ctx, nodes: Tensor, lam: Tensor, zone: Tensor, observed: Tensor, update: Tensor) -> Tensor:
        rows = update.nonzero().squeeze(1)
        z = zone[rows]
        ctx.save_for_backward(rows, z, lam, observed[rows], nodes[rows, z])
        return _move_rows(nodes, lam, zone, observed, update)

    @staticmethod
    def backward(ctx, g: Tensor):
        rows, z, lam, obs, old = ctx.saved_tensors
        need_nodes, need_lam, _, need_obs, _ = ctx.needs_input_grad
        g_moved = g[rows, z]  # (R, D)
        grad_nodes = grad_lam = grad_obs = None
        if need_nodes:
            grad_nodes = g.clone()
            grad_nodes[rows, z] = g_moved * (1 - lam)
        if need_lam:
            grad_lam = ((g_moved * obs).sum(-1) - (g_moved * old).sum(-1)).sum().reshape(lam.shape)
        if need_obs:
            grad_obs = torch.zeros(g.shape[0], g.shape[2], dtype=g.dtype, device=g.device)
            grad_obs[rows] = g_moved * lam
        return grad_nodes, grad_lam, None, grad_obs, None


class _AdaptedSequence(torch.autograd.Function):
    """:meth:`GraphAdaptation.sequence`. Backward, from ``G (T, B, M, D)`` = dL/d(nodes of step
    t): the same formulas as :class:`_MoveRows` at each step, backwards in time, the gradient
    reaching step t's nodes through the later steps carried along and cut where ``keep`` is False."""

    @staticmethod
    def forward(ctx, lam, moved_from, zone, observed, update, keep, *adapted):
        ctx.save_for_backward(lam, moved_from, zone, observed, update, keep)
        return torch.stack(adapted)

    @staticmethod
    def backward(ctx, grad: Tensor):
        lam, moved_from, zone, observed, update, keep = ctx.saved_tensors
        grad_lam, carry = torch.zeros((), dtype=grad.dtype, device=grad.device), None
        for t in reversed(range(grad.shape[0])):
            g = grad[t].clone() if carry is None else grad[t] + carry
            rows = update[t].nonzero().squeeze(1)
            z = zone[t, rows]
            g_moved = g[rows, z]
            grad_lam = grad_lam + ((g_moved * observed[t, rows]).sum(-1) - (g_moved * moved_from[t, rows]).sum(-1)).sum()
            if t:
                g[rows, z] = g_moved * (1 - lam)
                carry = g.mul_(keep[t].to(g.dtype).view(-1, 1, 1))
        return (grad_lam.reshape(lam.shape).to(lam.dtype), None, None, None, None, None, *([None] * grad.shape[0]))
