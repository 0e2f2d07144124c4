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
        ``update (B,)`` bool (rows without update keep their nodes) -> ``(B, M, D)``."""
        if not torch.is_grad_enabled():
            return self._rows_only(nodes, zone, observed, update)
        sel = nn.functional.one_hot(zone, nodes.shape[1]).to(nodes.dtype) * update.to(nodes.dtype)[:, None]
        step = self.lam * sel.unsqueeze(-1)  # lambda I_ZC, (B, M, 1)
        return step * observed.unsqueeze(1) + (1 - step) * nodes

    def _rows_only(self, nodes: Tensor, zone: Tensor, observed: Tensor, update: Tensor) -> Tensor:
        """:meth:`forward` without autograd: only the updated node of each updated row is
        computed (the same element-wise operations, so the same numbers; the other nodes are
        copied instead of being multiplied by 1 and added to 0)."""
        out = nodes.clone()
        rows = update.nonzero().squeeze(1)
        if len(rows):
            z = zone[rows]
            step = self.lam * torch.ones(len(rows), 1, dtype=nodes.dtype, device=nodes.device)
            out[rows, z] = step * observed[rows] + (1 - step) * nodes[rows, z]
        return out
