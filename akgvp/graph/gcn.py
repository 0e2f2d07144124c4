"""The GCN of the high-level controller (paper III-C): node count and feature length kept."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..deferred import DeferredLinear


def normalized_adjacency(edges: Tensor) -> Tensor:
    """``D^-1/2 A D^-1/2`` of ``edges (..., M, M)`` with ``A`` = the eq.-3 edges as they are.

    No identity is added: eq. 3's diagonal is already a self-loop (>= 1/|Z_m| > 0 for every
    non-empty zone). Zones of zero degree get zero rows.
    """
    deg = edges.sum(-1)
    inv = torch.where(deg > 0, deg.clamp_min(1e-12).rsqrt(), torch.zeros_like(deg))
    return inv.unsqueeze(-1) * edges * inv.unsqueeze(-2)


class GCN(nn.Module):
    """``n_layers`` of ``X <- relu(A_hat X W^T)`` (D -> D, no bias), as HOZ's
    ``relu(W D^-1/2 A D^-1/2 X)``. Default one layer, the formula as written."""

    def __init__(self, dim: int, n_layers: int = 1):
        super().__init__()
        if n_layers < 1:
            raise ValueError(f"GCN needs at least one layer, got {n_layers}")
        self.layers = nn.ModuleList(DeferredLinear(dim, dim, bias=False, defer_input=True) for _ in range(n_layers))

    def forward(self, x: Tensor, adj_hat: Tensor) -> Tensor:
        """``x (B, M, D)``, ``adj_hat (B, M, M)`` normalised -> ``(B, M, D)``."""
        for layer in self.layers:
            x = torch.relu(layer(torch.bmm(adj_hat, x)))
        return x

    def node_output(self, x: Tensor, adj_hat: Tensor, node: Tensor) -> Tensor:
        """``forward(x, adj_hat)[b, node[b]]`` -> ``(B, D)``, computing only that row in the last
        layer (the same numbers, M times less work there)."""
        for layer in self.layers[:-1]:
            x = torch.relu(layer(torch.bmm(adj_hat, x)))
        rows = adj_hat[torch.arange(len(node), device=node.device), node]  # (B, M)
        return torch.relu(self.layers[-1](torch.bmm(rows.unsqueeze(1), x).squeeze(1)))
