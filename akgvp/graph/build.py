"""Build the per-room-type knowledge graphs from training scenes (paper III-B)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..constants import CATEGORIES, ROOM_TYPES
from ..errors import InputError
from ..scenes.contract import Scene
from .align import merge
from .artifact import KnowledgeGraph
from .discrete import discrete_room
from .observe import Detector, ground_truth_detector, position_features
from .zones import RoomZones, cluster_room


@dataclass
class BuildResult:
    """``graphs`` room type -> merged graph; ``rooms`` room type -> each scene's zones;
    ``perms`` room type -> each scene's alignment (merged zone m = that scene's zone perm[m])."""

    graphs: dict[str, KnowledgeGraph]
    rooms: dict[str, list[RoomZones]]
    perms: dict[str, list[np.ndarray]]


def continuous_room(scene: Scene, object_features: np.ndarray, m: int, epsilon: float, seed: int,
                    detector: Detector | None = None) -> RoomZones:
    """Zones of one scene over its positions, eq.-1 features."""
    feats, has = position_features(scene, object_features, detector)
    return cluster_room(scene.name, scene.room_type, np.asarray(scene.positions),
                        np.arange(scene.n_positions), feats, has, m, epsilon, seed)


def zone_category_frequency(scene: Scene, room: RoomZones, detector: Detector | None = None) -> np.ndarray:
    """``(M, 22)`` share of each zone's points from which each category is seen (ground truth).

    For positions, the share of the 16 views that see it, averaged over the zone's positions
    (a category seen from every view of every position of the zone scores 1).
    """
    det = np.asarray((detector or ground_truth_detector)(scene), dtype=np.float64)
    if len(room.labels) == scene.n_positions:
        det = det.reshape(scene.n_positions, -1, len(CATEGORIES)).mean(1)
    onehot = np.eye(len(room.nodes))[room.labels]
    return (onehot.T @ det) / np.maximum(onehot.sum(0), 1)[:, None]


def build_graphs(scenes: list[Scene], object_features: np.ndarray | None, *, kind: str = "continuous",
                 zones: int = 8, epsilon: float = 0.5, seed: int = 0, detector: Detector | None = None,
                 on_scene: Callable[[str], None] | None = None) -> BuildResult:
    """Zones of every scene, then one aligned, averaged graph per room type present.

    ``object_features (22, D)`` (unused for ``kind="discrete"``). Each graph's manifest holds
    its scenes, the per-zone sizes and the ground-truth category frequency of each merged zone.
    """
    if kind == "continuous" and object_features is None:
        raise InputError(None, "object_features", "(22, D) features for the continuous graph")
    rooms: dict[str, list[RoomZones]] = {}
    freqs: dict[str, list[np.ndarray]] = {}
    for scene in scenes:
        if kind == "continuous":
            room = continuous_room(scene, object_features, zones, epsilon, seed, detector)
        else:
            room = discrete_room(scene, zones, epsilon, seed, detector)
        rooms.setdefault(scene.room_type, []).append(room)
        freqs.setdefault(scene.room_type, []).append(zone_category_frequency(scene, room, detector))
        if on_scene:
            on_scene(scene.name)
    graphs, perms = {}, {}
    for rt in (r for r in ROOM_TYPES if r in rooms):
        nodes, edges, perms[rt] = merge([(r.nodes, r.edges) for r in rooms[rt]])
        freq = np.mean([f[p] for f, p in zip(freqs[rt], perms[rt], strict=True)], axis=0)
        graphs[rt] = KnowledgeGraph(rt, nodes, edges, {
            "kind": kind, "zones": zones, "epsilon": epsilon, "seed": seed,
            "scenes": [r.scene for r in rooms[rt]],
            "zone_category_frequency": np.round(freq, 4).tolist(),
            "zone_dominant": [", ".join(f"{c} {v:.2f}" for c, v in top) for top in dominant_categories(freq)],
            "zone_sizes": [np.asarray(r.sizes)[p].tolist() for r, p in zip(rooms[rt], perms[rt], strict=True)],
        })
    return BuildResult(graphs, rooms, perms)


def dominant_categories(frequency: np.ndarray, k: int = 3, min_share: float = 0.05) -> list[list[tuple[str, float]]]:
    """Per zone, the top-``k`` categories of ``frequency (M, 22)`` with share >= ``min_share``."""
    out = []
    for row in np.asarray(frequency):
        top = np.argsort(-row, kind="stable")[:k]
        out.append([(CATEGORIES[c], float(row[c])) for c in top if row[c] >= min_share])
    return out


def text_dominant(nodes: np.ndarray, object_features: np.ndarray, k: int = 2) -> list[list[str]]:
    """Per node, the ``k`` categories whose features are most similar (cosine) to it."""
    from .align import cosine_similarity

    sim = cosine_similarity(nodes, object_features)
    return [[CATEGORIES[c] for c in np.argsort(-row, kind="stable")[:k]] for row in sim]
