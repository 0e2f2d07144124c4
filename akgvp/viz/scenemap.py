"""The top-down map a recording or a figure draws on, with its metric -> pixel transform.

The scene contract's renderer (:func:`akgvp.scenes.topdown.render_topdown`) draws the map;
:func:`minimal_map` is a fallback (walkable cells, walls, furniture) for trees without it. Either way
everything else (objects, zones, graph, trajectory) is drawn on top in pixel coordinates.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from ..scenes.contract import Scene
from ..scenes.grid import grid_cells

FLOOR = (236, 233, 224)
OUTSIDE = (120, 120, 125)
WALL = (30, 30, 30)
FURNITURE = (181, 155, 120)
UNREACHABLE = (212, 207, 196)
GEOMETRY_FORMAT = "akgvp-geometry/1"


@dataclass(frozen=True)
class SceneMap:
    """``image (H, W, 3)`` uint8 and ``affine (2, 3)``: pixel (u, v) = affine @ (x, z, 1)."""

    image: np.ndarray
    affine: np.ndarray

    def to_pixel(self, xz: np.ndarray) -> np.ndarray:
        """Metric ``(..., 2)`` (x, z) -> pixel ``(..., 2)`` (u, v) float32."""
        xz = np.asarray(xz, dtype=np.float64)
        return (xz @ self.affine[:, :2].T + self.affine[:, 2]).astype(np.float32)

    @property
    def px_per_m(self) -> float:
        """Pixels per metre along x (the maps here are not sheared)."""
        return float(abs(self.affine[0, 0]))

    def box(self, center_xz: np.ndarray, size_xz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel ``(mins (K, 2), sizes (K, 2))`` of metric boxes ``center_xz (K, 2)``, ``size_xz (K, 2)``."""
        c = self.to_pixel(center_xz)
        half = np.abs(np.asarray(size_xz, dtype=np.float32)) * self.px_per_m / 2
        return c - half, 2 * half


def _affine(lo: np.ndarray, hi: np.ndarray, px_per_m: float) -> np.ndarray:
    """Map the metric box ``lo..hi`` (x, z) to pixels with +x to the right and +z up."""
    return np.array([[px_per_m, 0.0, -lo[0] * px_per_m], [0.0, -px_per_m, hi[1] * px_per_m]])


def _geometry(scene: Scene) -> dict | None:
    """The back-end neutral geometry record ``scene.extra["geometry"]`` (synthetic scenes), if any."""
    g = scene.extra.get("geometry") if isinstance(scene.extra, dict) else None
    return g if isinstance(g, dict) and g.get("format") == GEOMETRY_FORMAT else None


def _extent(scene: Scene, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Metric ``(lo, hi)`` (x, z) covering every grid cell and every object footprint, plus ``margin``."""
    pos = np.asarray(scene.positions, dtype=np.float64)
    half = scene.grid_size / 2
    boxes = [(pos.min(0) - half, pos.max(0) + half)]
    for o in scene.objects:
        c, h = np.array([o.position[0], o.position[2]]), np.abs([o.size[0], o.size[2]]) / 2
        boxes.append((c - h, c + h))
    for x0, z0, x1, z1 in np.asarray((_geometry(scene) or {}).get("floor", []), dtype=np.float64).reshape(-1, 4):
        boxes.append((np.array([x0, z0]), np.array([x1, z1])))
    lo = np.min([b[0] for b in boxes], axis=0) - margin
    hi = np.max([b[1] for b in boxes], axis=0) + margin
    return lo, hi


def _wall_segments(cells: np.ndarray) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Cell edges (in half-cell units around cell centres) between a walkable cell and a non-walkable one."""
    have = {tuple(c) for c in cells}
    out = []
    for cx, cz in have:
        for dx, dz in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            if (cx + dx, cz + dz) not in have:
                ex, ez = 2 * cx + dx, 2 * cz + dz
                out.append(((ex - abs(dz), ez - abs(dx)), (ex + abs(dz), ez + abs(dx))))
    return out


def minimal_map(scene: Scene, target_px: int = 480) -> SceneMap:
    """Walkable grid cells (light) and walls (dark lines), about ``target_px`` pixels wide.

    With a geometry record (synthetic scenes) the floor, furniture footprints and walls come from
    it; otherwise the walls are the outline of the walkable cells (obstacles show as holes).
    Used when :mod:`akgvp.scenes.topdown` is not installed.
    """
    pos = np.asarray(scene.positions, dtype=np.float64)
    grid = scene.grid_size
    lo, hi = _extent(scene, grid)
    px = float(np.clip(target_px / max((hi - lo).max(), 1e-6), 8, 400))
    affine = _affine(lo, hi, px)
    smap = SceneMap(np.zeros((1, 1, 3), np.uint8), affine)
    w, h = np.ceil((hi - lo) * px).astype(int)
    img = Image.new("RGB", (int(w), int(h)), OUTSIDE)
    draw = ImageDraw.Draw(img)
    geometry = _geometry(scene)
    for x0, z0, x1, z1 in np.asarray((geometry or {}).get("floor", []), dtype=np.float64).reshape(-1, 4):
        (u0, v0), (u1, v1) = smap.to_pixel(np.array([[x0, z1], [x1, z0]]))
        draw.rectangle([u0, v0, u1, v1], fill=UNREACHABLE)
    mins, sizes = smap.box(pos, np.full_like(pos, grid))
    for (u, v), (su, sv) in zip(mins, sizes, strict=True):
        draw.rectangle([u, v, u + su, v + sv], fill=FLOOR)
    width = max(2, round(px * grid / 12))
    if geometry is not None:
        _draw_geometry(draw, smap, geometry, width)
    else:
        for a, b in _wall_segments(grid_cells(pos, grid)):
            pa, pb = smap.to_pixel(np.array([a, b], dtype=np.float64) * grid / 2)
            draw.line([tuple(pa), tuple(pb)], fill=WALL, width=width)
    return SceneMap(np.asarray(img, dtype=np.uint8), affine)


def _draw_geometry(draw: ImageDraw.ImageDraw, smap: SceneMap, g: dict, width: int) -> None:
    """Furniture footprints (primitives owned by no goal object) and the walls of a geometry record
    (``scene.extra["geometry"]``: ``walls (W, 4)`` x0 z0 x1 z1, ``boxes (B, 6)``, ``cylinders (C, 5)``)."""
    boxes = np.asarray(g.get("boxes", []), dtype=np.float64).reshape(-1, 6)
    cyl = np.asarray(g.get("cylinders", []), dtype=np.float64).reshape(-1, 5)
    owner = np.asarray(g.get("owner", []), dtype=np.int64)
    rects = np.concatenate([boxes[:, [0, 2, 3, 5]], np.stack([cyl[:, 0] - cyl[:, 2], cyl[:, 1] - cyl[:, 2],
                                                            cyl[:, 0] + cyl[:, 2], cyl[:, 1] + cyl[:, 2]], 1)])
    for i, (x0, z0, x1, z1) in enumerate(rects):
        if i < len(owner) and owner[i] < 0:
            (u0, v0), (u1, v1) = smap.to_pixel(np.array([[x0, z1], [x1, z0]]))
            draw.rectangle([u0, v0, u1, v1], fill=FURNITURE, outline=(120, 95, 70))
    for x0, z0, x1, z1 in np.asarray(g.get("walls", []), dtype=np.float64).reshape(-1, 4):
        pa, pb = smap.to_pixel(np.array([[x0, z0], [x1, z1]]))
        draw.line([tuple(pa), tuple(pb)], fill=WALL, width=width)


def scene_map(scene: Scene) -> SceneMap:
    """The back end's top-down render (:func:`akgvp.scenes.topdown.render_topdown`, without its
    object labels: recordings and figures label objects themselves) when it is installed, else
    :func:`minimal_map`."""
    if importlib.util.find_spec("akgvp.scenes.topdown") is None:
        return minimal_map(scene)
    from ..scenes.topdown import render_topdown

    image, tf = render_topdown(scene, labels=False)
    return SceneMap(np.asarray(image, dtype=np.uint8), affine_of(tf))


def affine_of(tf) -> np.ndarray:
    """``(2, 3)`` affine of a :class:`akgvp.scenes.topdown.MapTransform`
    (``col = (x - x0) * scale + margin``, ``row = (z1 - z) * scale + margin``)."""
    s, m = float(tf.scale), float(tf.margin)
    return np.array([[s, 0.0, m - float(tf.x0) * s], [0.0, -s, float(tf.z1) * s + m]])
