"""Alignment of the zone graphs of one room type (Kuhn-Munkres) and their merge by averaging.

Similarity between node m of the merged graph so far and node n of the next room: the cosine
similarity of their features (eq.-2 centres); scipy's ``linear_sum_assignment`` maximises its
sum over a one-to-one matching. Rooms are taken in scene order and matched against the running
average (HOZ chains the matching the same way), so the merged graph does not depend on which
room happened to come first as much as a fixed reference would.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def cosine_similarity(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(M, D), (N, D) -> (M, N)`` cosine similarity (zero vectors: 0)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    na = np.linalg.norm(a, axis=1, keepdims=True)
    nb = np.linalg.norm(b, axis=1, keepdims=True)
    return (a / np.maximum(na, 1e-12)) @ (b / np.maximum(nb, 1e-12)).T


def match(reference: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Kuhn-Munkres matching: ``perm (M,)`` with ``nodes[perm]`` aligned to ``reference``
    (``perm[m]`` = the node of ``nodes`` matched to reference node m)."""
    rows, cols = linear_sum_assignment(cosine_similarity(reference, nodes), maximize=True)
    perm = np.empty(len(reference), dtype=np.int64)
    perm[rows] = cols
    return perm


def permute(nodes: np.ndarray, edges: np.ndarray, perm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reorder a graph: ``nodes[perm]``, ``edges[perm][:, perm]`` (= P E P^T)."""
    return nodes[perm], edges[np.ix_(perm, perm)]


def merge(graphs: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Align and average the ``(nodes (M, D), edges (M, M))`` of the rooms of one type.

    Returns merged ``nodes (M, D)``, ``edges (M, M)`` (float32) and each room's ``perm`` (merged
    zone m = that room's zone ``perm[m]``).
    """
    if not graphs:
        raise ValueError("merge: no graphs")
    node_sum = np.asarray(graphs[0][0], dtype=np.float64).copy()
    edge_sum = np.asarray(graphs[0][1], dtype=np.float64).copy()
    perms = [np.arange(len(node_sum))]
    for k, (nodes, edges) in enumerate(graphs[1:], start=2):
        perm = match(node_sum / (k - 1), nodes)
        n, e = permute(np.asarray(nodes, dtype=np.float64), np.asarray(edges, dtype=np.float64), perm)
        node_sum += n
        edge_sum += e
        perms.append(perm)
    k = len(graphs)
    return (node_sum / k).astype(np.float32), (edge_sum / k).astype(np.float32), perms
