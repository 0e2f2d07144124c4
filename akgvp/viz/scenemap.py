"""The top-down map a recording or a figure draws on, with its metric -> pixel transform.

The scene back end's renderer (:mod:`akgvp.scenes.topdown`) is used when it is installed;
otherwise :func:`minimal_map` draws the walkable grid cells and the walls around them. Either way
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


def _affine(positions: np.ndarray, grid: float, px_per_m: float, pad_m: float) -> np.ndarray:
    """Map with +x to the right and +z up, ``pad_m`` metres of margin around the positions."""
    x0, z0 = positions.min(0) - pad_m
    z1 = positions[:, 1].max() + pad_m
    return np.array([[px_per_m, 0.0, -x0 * px_per_m], [0.0, -px_per_m, z1 * px_per_m]])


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
    """Walkable cells (light) and the walls around them (dark lines), about ``target_px`` wide.

    Used when :mod:`akgvp.scenes.topdown` is not installed. Obstacles (furniture) show as holes
    in the walkable grid, outlined like walls.
    """
    pos = np.asarray(scene.positions, dtype=np.float64)
    grid = scene.grid_size
    extent = pos.max(0) - pos.min(0) + 3 * grid
    px = float(np.clip(target_px / max(extent.max(), 1e-6), 8, 400))
    affine = _affine(pos, grid, px, 1.5 * grid)
    smap = SceneMap(np.zeros((1, 1, 3), np.uint8), affine)
    w, h = np.ceil(extent * px).astype(int)
    img = Image.new("RGB", (int(w), int(h)), OUTSIDE)
    draw = ImageDraw.Draw(img)
    mins, sizes = smap.box(pos, np.full_like(pos, grid))
    for (u, v), (su, sv) in zip(mins, sizes, strict=True):
        draw.rectangle([u, v, u + su, v + sv], fill=FLOOR)
    width = max(2, round(px * grid / 12))
    for a, b in _wall_segments(grid_cells(pos, grid)):
        pa, pb = smap.to_pixel(np.array([a, b], dtype=np.float64) * grid / 2)
        draw.line([tuple(pa), tuple(pb)], fill=WALL, width=width)
    return SceneMap(np.asarray(img, dtype=np.uint8), affine)


def scene_map(scene: Scene) -> SceneMap:
    """The back end's top-down render when :mod:`akgvp.scenes.topdown` exists, else :func:`minimal_map`."""
    if importlib.util.find_spec("akgvp.scenes.topdown") is None:
        return minimal_map(scene)
    return _from_topdown(scene)


def _from_topdown(scene: Scene) -> SceneMap:
    from ..scenes import topdown

    return minimal_map(scene) if not hasattr(topdown, "render_topdown") else SceneMap(*topdown.render_topdown(scene))
