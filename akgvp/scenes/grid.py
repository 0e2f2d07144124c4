"""Grid geometry shared by every back end: state indexing, transitions, shortest paths.

State order (the contract): ``s = p * 16 + r * 2 + h`` with ``p`` the position index, ``r`` the
heading index into :data:`~akgvp.constants.ROTATIONS` and ``h`` the horizon index into
:data:`~akgvp.constants.HORIZONS`. All 16 views of a position are contiguous.

Headings follow AI2-THOR: rotation 0 faces +z, 90 faces +x; RotateRight adds 45 deg.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..constants import HORIZONS, ROTATIONS, VIEWS_PER_POSITION

N_ROT = len(ROTATIONS)
N_HOR = len(HORIZONS)

#: Unit grid step (dx, dz) of MoveAhead for each heading index (45 deg moves both x and z).
HEADING_STEPS = np.array(
    [[round(np.sin(np.deg2rad(r))), round(np.cos(np.deg2rad(r)))] for r in ROTATIONS], dtype=np.int64
)


def state_index(p: np.ndarray | int, r: np.ndarray | int, h: np.ndarray | int) -> np.ndarray | int:
    """State index of (position p, heading index r, horizon index h)."""
    return p * VIEWS_PER_POSITION + r * N_HOR + h


def split_state(s: np.ndarray | int) -> tuple:
    """Inverse of :func:`state_index`: ``s -> (p, r, h)``."""
    return s // VIEWS_PER_POSITION, (s // N_HOR) % N_ROT, s % N_HOR


def state_key(x: float, z: float, rotation: int, horizon: int) -> str:
    """The public offline data's key ``"x|z|rotation|horizon"`` (x, z with 2 decimals)."""
    return f"{x:.2f}|{z:.2f}|{int(rotation)}|{int(horizon)}"


def grid_cells(positions: np.ndarray, grid_size: float) -> np.ndarray:
    """Integer grid cells ``(P, 2)`` of metric positions ``(P, 2)``."""
    return np.rint(np.asarray(positions, dtype=np.float64) / grid_size).astype(np.int64)


def build_transitions(positions: np.ndarray, grid_size: float, can_move=None) -> np.ndarray:
    """Transition table ``(P*16, 5)`` int32 for MoveAhead, RotateLeft, RotateRight, LookDown, LookUp.

    MoveAhead goes one grid step along the heading (both x and z at 45 deg) and succeeds iff the
    target cell is a position of the scene and ``can_move(cell_from, cell_to)`` (if given) is true;
    a failed move (and LookDown at 30, LookUp at 0) leaves the state unchanged.
    """
    cells = grid_cells(positions, grid_size)
    lookup = {tuple(c): i for i, c in enumerate(cells)}
    n_pos = len(cells)
    p, r, h = np.meshgrid(np.arange(n_pos), np.arange(N_ROT), np.arange(N_HOR), indexing="ij")
    p, r, h = p.ravel(), r.ravel(), h.ravel()
    s = state_index(p, r, h)
    nxt = np.empty((len(s), 5), dtype=np.int32)
    ahead = np.empty(len(s), dtype=np.int64)
    for i in range(len(s)):
        src = cells[p[i]]
        dst = tuple(src + HEADING_STEPS[r[i]])
        q = lookup.get(dst)
        ok = q is not None and (can_move is None or can_move(tuple(src), dst))
        ahead[i] = state_index(q, r[i], h[i]) if ok else s[i]
    nxt[s, 0] = ahead
    nxt[s, 1] = state_index(p, (r - 1) % N_ROT, h)
    nxt[s, 2] = state_index(p, (r + 1) % N_ROT, h)
    nxt[s, 3] = state_index(p, r, np.minimum(h + 1, N_HOR - 1))
    nxt[s, 4] = state_index(p, r, np.maximum(h - 1, 0))
    return nxt


def transition_matrix(transitions: np.ndarray) -> csr_matrix:
    """Sparse adjacency ``A[s, s']=1`` for every successful move (self-loops dropped)."""
    n = len(transitions)
    src = np.repeat(np.arange(n), transitions.shape[1])
    dst = transitions.ravel().astype(np.int64)
    keep = src != dst
    return csr_matrix((np.ones(keep.sum()), (src[keep], dst[keep])), shape=(n, n))


def shortest_distances(transitions: np.ndarray, goal_mask: np.ndarray) -> np.ndarray:
    """Fewest actions from every state to any state of ``goal_mask`` (columns = categories).

    ``goal_mask`` is ``(N, C)`` bool; returns ``(N, C)`` int16 with -1 where no goal state is
    reachable (or the category is absent). 0 means the category is already visible. Done is not
    counted here (metrics add it).
    """
    n, n_cat = goal_mask.shape
    reverse = transition_matrix(transitions).T.tocsr()
    out = np.full((n, n_cat), -1, dtype=np.int16)
    for c in range(n_cat):
        sources = np.flatnonzero(goal_mask[:, c])
        if len(sources) == 0:
            continue
        d = dijkstra(reverse, directed=True, indices=sources, unweighted=True, min_only=True)
        finite = np.isfinite(d)
        out[finite, c] = d[finite].astype(np.int16)
    return out
