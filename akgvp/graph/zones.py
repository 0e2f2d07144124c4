"""Zones of one room: K-means over eq.-1 features, node features (eq. 2), edges (eq. 3).

Points are what gets clustered: positions (continuous graph, features from eq. 1) or states
(discrete HOZ graph, 22-d presence vectors). Each point sits at a position of the scene.
Points that see no goal object carry no feature: they are left out of K-means and take the zone
of the nearest clustered point (metric x-z distance), so eq. 3 still covers the whole floor,
while eq. 2 averages only points that saw something (a zero vector is "no information").
Exception: a room with fewer than M points that see something (tiny test rooms) clusters all
its points, zero features included (``RoomZones.clustered`` says which were clustered).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from sklearn.cluster import KMeans
from sklearn.exceptions import ConvergenceWarning
from threadpoolctl import threadpool_limits

from ..errors import InputError
from ..seeding import rng


@dataclass(frozen=True)
class RoomZones:
    """Zones of one scene. ``labels (n,)`` zone of every point; ``clustered (n,)`` the point took
    part in K-means; ``point_position (n,)`` position index of each point; ``nodes (M, D)``
    eq. 2; ``edges (M, M)`` eq. 3; ``sizes (M,)`` points per zone (all points)."""

    scene: str
    room_type: str
    labels: np.ndarray
    clustered: np.ndarray
    point_position: np.ndarray
    nodes: np.ndarray
    edges: np.ndarray
    sizes: np.ndarray
    n_positions: int

    def position_zones(self) -> np.ndarray:
        """``(P,)`` zone of each position (the most frequent label among its points)."""
        return zone_counts(self.point_position, self.labels, self.n_positions, len(self.nodes)).argmax(1)


def isometric_coordinates(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(n, D) -> coords (n, r), basis (r, D)`` with ``coords @ basis = features`` and the same
    pairwise Euclidean distances (r = rank <= 22 for eq.-1 features, which lie in the span of
    the object features). K-means on ``coords`` is K-means on ``features``, only faster."""
    x = np.asarray(features, dtype=np.float64)
    _, s, vt = np.linalg.svd(x, full_matrices=False)
    keep = s > max(s[:1].max(initial=0.0), 1e-30) * 1e-9
    basis = vt[keep] if keep.any() else vt[:1]
    return x @ basis.T, basis


def kmeans_labels(features: np.ndarray, m: int, seed: int, key: str) -> tuple[np.ndarray, np.ndarray]:
    """K-means (scikit-learn, k-means++, 10 inits, Euclidean) of ``(n, D)`` into ``m`` zones:
    ``labels (n,)`` int64 and ``centres (m, D)`` float32."""
    state = int(rng(seed, "kmeans", key).integers(2**31 - 1))
    km = KMeans(n_clusters=m, n_init=10, random_state=state)
    with warnings.catch_warnings(), threadpool_limits(1):  # small problems: threads only cost
        warnings.simplefilter("ignore", ConvergenceWarning)  # fewer distinct points than m
        coords, basis = isometric_coordinates(features)
        labels = km.fit_predict(coords)
    return labels.astype(np.int64), (km.cluster_centers_ @ basis).astype(np.float32)


def fill_unclustered(xz: np.ndarray, labels: np.ndarray, clustered: np.ndarray) -> np.ndarray:
    """Zone of every point: its K-means label, else the label of the nearest clustered point.

    ``xz (n, 2)`` metres, ``labels (n,)`` (read where ``clustered``), ``clustered (n,)`` bool.
    """
    out = np.array(labels, dtype=np.int64, copy=True)
    if (~clustered).any():
        _, nearest = cKDTree(xz[clustered]).query(xz[~clustered])
        out[~clustered] = labels[clustered][nearest]
    return out


def node_features(features: np.ndarray, labels: np.ndarray, clustered: np.ndarray,
                  centres: np.ndarray) -> np.ndarray:
    """Eq. 2: ``delta(v_m) = mean of f_(x,z) over the clustered points of zone m``, ``(M, D)``.

    A zone K-means left empty (only with fewer distinct points than M) keeps its centre.
    """
    m = len(centres)
    onehot = np.eye(m, dtype=np.float64)[labels[clustered]]
    sums = onehot.T @ np.asarray(features, dtype=np.float64)[clustered]
    n = onehot.sum(0)
    out = np.array(centres, dtype=np.float64, copy=True)
    out[n > 0] = sums[n > 0] / n[n > 0, None]
    return out.astype(np.float32)


def zone_counts(point_position: np.ndarray, labels: np.ndarray, n_positions: int, m: int) -> np.ndarray:
    """``(P, M)`` number of points of zone m at position p."""
    counts = np.zeros((n_positions, m), dtype=np.float64)
    np.add.at(counts, (point_position, labels), 1.0)
    return counts


def manhattan_adjacency(xz: np.ndarray, epsilon: float) -> np.ndarray:
    """``(P, P)`` float64 ``d_ij = I[|x_i - x_j| + |z_i - z_j| <= epsilon]`` of eq. 3 (1e-6 m slack)."""
    xz = np.asarray(xz, dtype=np.float64)
    dist = np.abs(xz[:, None, :] - xz[None, :, :]).sum(-1)
    return (dist <= epsilon + 1e-6).astype(np.float64)


def zone_edges(position_xz: np.ndarray, counts: np.ndarray, epsilon: float) -> np.ndarray:
    """Eq. 3: ``e(v_m, v_n) = sum_{i in Z_m, j in Z_n} d_ij / (|Z_m||Z_n|)``, ``(M, M)`` float32.

    ``counts (P, M)`` points of each zone at each position (one-hot rows for positions; up to 16
    states per position for the discrete graph). The diagonal is kept (a zone's own compactness,
    >= 1/|Z_m| since d_ii = 1); an empty zone has zero edges.
    """
    adj = manhattan_adjacency(position_xz, epsilon)
    pairs = counts.T @ adj @ counts
    size = counts.sum(0)
    denom = np.outer(size, size)
    return np.divide(pairs, denom, out=np.zeros_like(pairs), where=denom > 0).astype(np.float32)


def cluster_room(scene_name: str, room_type: str, position_xz: np.ndarray, point_position: np.ndarray,
                 features: np.ndarray, has_object: np.ndarray, m: int, epsilon: float, seed: int) -> RoomZones:
    """Zones of one room: K-means over the points that see a goal object, eq. 2 nodes, eq. 3 edges.

    ``position_xz (P, 2)``, ``point_position (n,)``, ``features (n, D)``, ``has_object (n,)``.
    """
    has = np.asarray(has_object, dtype=bool)
    if has.sum() < m:  # a very small room: cluster every point, the blind ones included
        if len(has) < m:
            raise InputError(scene_name, "positions", f">= M = {m} to cluster into M zones (lower --zones)", len(has))
        has = np.ones_like(has)
    xz = np.asarray(position_xz, dtype=np.float64)[point_position]
    labels = np.zeros(len(has), dtype=np.int64)
    labels[has], centres = kmeans_labels(np.asarray(features)[has], m, seed, scene_name)
    labels = fill_unclustered(xz, labels, has)
    counts = zone_counts(point_position, labels, len(position_xz), m)
    return RoomZones(
        scene=scene_name, room_type=room_type, labels=labels, clustered=has,
        point_position=np.asarray(point_position, dtype=np.int64),
        nodes=node_features(features, labels, has, centres),
        edges=zone_edges(position_xz, counts, epsilon), sizes=counts.sum(0).astype(np.int64),
        n_positions=len(position_xz),
    )
