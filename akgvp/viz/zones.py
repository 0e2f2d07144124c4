"""Zones of a scene for drawing: each position's zone (nearest knowledge-graph node to its
eq.-1 feature) and where each node sits on the map (the centroid of its positions)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scenes.contract import Scene
from .scenemap import SceneMap

#: Colours of zones 0..11 (tab20-like, readable on the light floor).
ZONE_COLORS = np.array(
    [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75],
     [227, 119, 194], [188, 189, 34], [23, 190, 207], [127, 127, 127], [174, 199, 232], [255, 187, 120]],
    dtype=np.uint8,
)


def zone_color(m: int) -> np.ndarray:
    """RGB ``(3,)`` uint8 of zone ``m``."""
    return ZONE_COLORS[int(m) % len(ZONE_COLORS)]


@dataclass(frozen=True)
class ZoneLayout:
    """``zone_of_position (P,)`` int64 in [0, M); ``centers (M, 2)`` pixel centroid of each zone
    (NaN for a zone with no position in this scene); ``edges (M, M)`` float32 eq.-3 weights."""

    zone_of_position: np.ndarray
    centers: np.ndarray
    edges: np.ndarray

    @property
    def n_zones(self) -> int:
        return len(self.edges)


def nearest_nodes(features: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Index of the nearest node (Euclidean) for each row: ``(P, D), (M, D) -> (P,)`` int64."""
    d = (features**2).sum(1)[:, None] - 2 * features @ nodes.T + (nodes**2).sum(1)[None]
    return np.argmin(d, axis=1).astype(np.int64)


def position_zones(scene: Scene, nodes: np.ndarray, object_features: np.ndarray) -> np.ndarray:
    """``(P,)`` zone of each position: the nearest node to its eq.-1 feature f_(x,z)
    (:func:`akgvp.graph.observe.position_features`); positions that see no goal object take the
    zone of the nearest position that does (as :func:`akgvp.graph.zones.fill_unclustered`)."""
    from ..graph.observe import position_features
    from ..graph.zones import fill_unclustered

    feats, has = position_features(scene, object_features)
    if not has.any():
        return np.zeros(scene.n_positions, dtype=np.int64)
    labels = np.zeros(scene.n_positions, dtype=np.int64)
    labels[has] = nearest_nodes(feats[has], np.asarray(nodes, dtype=np.float32))
    return fill_unclustered(np.asarray(scene.positions, dtype=np.float64), labels, has)


def zone_layout(scene: Scene, smap: SceneMap, zone_of_position: np.ndarray, edges: np.ndarray) -> ZoneLayout:
    """Place each zone's node at the pixel centroid of its positions."""
    zones = np.asarray(zone_of_position, dtype=np.int64)
    edges = np.asarray(edges, dtype=np.float32)
    if zones.shape != (scene.n_positions,):
        raise ValueError(f"zone_of_position must be ({scene.n_positions},), got {zones.shape}")
    if zones.size and (zones.min() < 0 or zones.max() >= len(edges)):
        raise ValueError(f"zones must be in [0, {len(edges)}), got [{zones.min()}, {zones.max()}]")
    px = smap.to_pixel(np.asarray(scene.positions))
    centers = np.full((len(edges), 2), np.nan, dtype=np.float32)
    for m in np.unique(zones):
        centers[m] = px[zones == m].mean(0)
    return ZoneLayout(zones, centers, edges)


def zone_overlay(scene: Scene, smap: SceneMap, zones: ZoneLayout, alpha: int = 90) -> np.ndarray:
    """``(H, W, 4)`` uint8 RGBA image of the map's size: each position's cell in its zone's
    colour at ``alpha``, transparent elsewhere (drawn over the map)."""
    from PIL import Image, ImageDraw

    h, w = smap.image.shape[:2]
    img = Image.new("RGBA", (w, h), (0, 0, 0, 0))
    draw = ImageDraw.Draw(img)
    pos = np.asarray(scene.positions)
    mins, sizes = smap.box(pos, np.full_like(pos, scene.grid_size))
    for (u, v), (su, sv), m in zip(mins, sizes, zones.zone_of_position, strict=True):
        draw.rectangle([u, v, u + su - 1, v + sv - 1], fill=(*map(int, zone_color(m)), alpha))
    return np.asarray(img, dtype=np.uint8)
