"""Sub-goal planning on a zone graph (paper III-C): the path Z_C -> Z_T that maximises the
product of edge probabilities, i.e. the shortest path under costs -log e(v_m, v_n).

Edges never change during an episode (only nodes adapt), so each room type gets one next-hop
table ``next_hop[c, t]`` = the zone after c on the best path from c to t, computed once with
``scipy.sparse.csgraph.shortest_path``. Conventions: ``next_hop[t, t] = t``; when t cannot be
reached from c (no chain of non-zero edges), ``next_hop[c, t] = t`` (head for the target zone).
Self-loops (the diagonal of eq. 3) play no part: with e <= 1 a loop never raises the product.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import csgraph_from_dense, shortest_path


def edge_costs(edges: np.ndarray, normalise: bool = False) -> np.ndarray:
    """``(M, M)`` costs ``-log e`` (inf: no edge, and on the diagonal).

    ``normalise=True`` min-max scales the finite costs to [0, 1] as HOZ does before Dijkstra
    (this no longer maximises the product exactly; used by the discrete HOZ variant only).
    """
    e = np.asarray(edges, dtype=np.float64)
    cost = np.full(e.shape, np.inf)
    ok = e > 0
    np.fill_diagonal(ok, False)
    cost[ok] = -np.log(np.minimum(e[ok], 1.0))
    if normalise and ok.any():
        lo, hi = cost[ok].min(), cost[ok].max()
        cost[ok] = (cost[ok] - lo) / (hi - lo) if hi > lo else 0.0
    return cost


def next_hop_table(edges: np.ndarray, normalise: bool = False) -> np.ndarray:
    """``(M, M)`` int64 ``next_hop[c, t]``: the first zone after c on the max-product path to t.

    Shortest paths are grown from every target t over the reversed graph, so the predecessor
    of c in the tree rooted at t is c's next hop towards t.
    """
    cost = edge_costs(edges, normalise)
    graph = csgraph_from_dense(cost.T, null_value=np.inf)
    _, pred = shortest_path(graph, directed=True, return_predecessors=True)
    m = len(cost)
    targets = np.broadcast_to(np.arange(m)[None, :], (m, m))
    hop = pred.T.astype(np.int64)  # hop[c, t] = pred[t, c]
    return np.where(hop < 0, targets, hop)


def plan(next_hop: np.ndarray, start: int, target: int) -> list[int]:
    """The zones from ``start`` to ``target`` following the table (``[start]`` when equal;
    ``[start, target]`` when unreachable)."""
    path = [int(start)]
    while path[-1] != target and len(path) <= len(next_hop):
        path.append(int(next_hop[path[-1], target]))
    return path


def path_product(edges: np.ndarray, path: list[int]) -> float:
    """``prod_t e_t`` along ``path`` (1 for a one-zone path)."""
    e = np.asarray(edges, dtype=np.float64)
    return float(np.prod([e[a, b] for a, b in zip(path[:-1], path[1:], strict=True)]))
