"""Top-down map of any contract scene: an RGB image and the metric -> pixel transform.

With ``scene.extra["geometry"]`` (the synthetic back end stores one; format
``akgvp-geometry/1``: floor rectangles, wall segments, openings, boxes and cylinders with
materials and a palette) it draws floor, walls, door and windows, furniture footprints and the
goal objects; without it, the agent positions as floor cells and the objects as their
footprints. Objects are labelled by category. x grows to the right, z grows upwards.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .contract import Scene


@dataclass(frozen=True)
class MapTransform:
    """Pixel ``(col, row) = ((x - x0) * scale + margin, (z1 - z) * scale + margin)``."""

    x0: float
    z1: float
    scale: float
    margin: int

    def to_pixel(self, xz: np.ndarray) -> np.ndarray:
        """``(n, 2)`` metric ``x, z`` -> ``(n, 2)`` float pixel ``col, row``."""
        xz = np.atleast_2d(np.asarray(xz, dtype=np.float64))
        return np.stack([(xz[:, 0] - self.x0) * self.scale + self.margin, (self.z1 - xz[:, 1]) * self.scale + self.margin], 1)

    def to_metric(self, px: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_pixel`."""
        px = np.atleast_2d(np.asarray(px, dtype=np.float64))
        return np.stack([(px[:, 0] - self.margin) / self.scale + self.x0, self.z1 - (px[:, 1] - self.margin) / self.scale], 1)


def category_colour(category: str, palette: dict | None = None) -> tuple[int, int, int]:
    """The palette colour of a category, else a stable colour from its name."""
    if palette and category in palette:
        return tuple(int(v) for v in palette[category])
    h = hashlib.sha256(category.encode()).digest()
    return 60 + h[0] % 160, 60 + h[1] % 160, 60 + h[2] % 160


def font(size: int = 12) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def _bounds(scene: Scene, geom: dict | None) -> tuple[float, float, float, float]:
    pts = [np.asarray(scene.positions, dtype=np.float64)]
    pts.append(np.array([[o.position[0], o.position[2]] for o in scene.objects]).reshape(-1, 2))
    if geom:
        f = np.asarray(geom["floor"]).reshape(-1, 4)
        pts += [f[:, :2], f[:, 2:]]
    allp = np.concatenate(pts)
    lo, hi = allp.min(0) - scene.grid_size / 2, allp.max(0) + scene.grid_size / 2
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def render_topdown(scene: Scene, px_per_m: float = 100.0, margin: int = 24, labels: bool = True,
                   positions: bool = True) -> tuple[np.ndarray, MapTransform]:
    """``(H, W, 3)`` uint8 map of ``scene`` and its :class:`MapTransform`."""
    geom = scene.extra.get("geometry") if isinstance(scene.extra, dict) else None
    x0, z0, x1, z1 = _bounds(scene, geom)
    tf = MapTransform(x0, z1, px_per_m, margin)
    w = int(np.ceil((x1 - x0) * px_per_m)) + 2 * margin
    h = int(np.ceil((z1 - z0) * px_per_m)) + 2 * margin
    img = Image.new("RGB", (w, h), (58, 58, 64))
    draw = ImageDraw.Draw(img)
    if geom:
        _draw_geometry(draw, geom, tf)
    else:
        g = scene.grid_size / 2
        for x, z in np.asarray(scene.positions):
            draw.rectangle(_rect(tf, (x - g, z - g, x + g, z + g)), fill=(226, 220, 206))
    if positions:
        for c, r in tf.to_pixel(np.asarray(scene.positions)):
            draw.ellipse((c - 2, r - 2, c + 2, r + 2), fill=(120, 120, 130))
    _draw_objects(draw, scene, tf, (geom or {}).get("palette"), labels)
    return np.asarray(img), tf


def _rect(tf: MapTransform, r) -> tuple[float, float, float, float]:
    (c0, r0), (c1, r1) = tf.to_pixel(np.array([[r[0], r[3]], [r[2], r[1]]]))
    return float(c0), float(r0), float(max(c1, c0 + 1)), float(max(r1, r0 + 1))


def _draw_geometry(draw: ImageDraw.ImageDraw, geom: dict, tf: MapTransform) -> None:
    for r in geom["floor"]:
        draw.rectangle(_rect(tf, r), fill=(226, 220, 206))
    palette = geom.get("palette", {})
    boxes = np.asarray(geom["boxes"]).reshape(-1, 6)
    cyls = np.asarray(geom["cylinders"]).reshape(-1, 5)
    prims = [(b[4], b[1], "box", b) for b in boxes] + [(c[4], c[3], "cyl", c) for c in cyls]
    owner = geom.get("owner", [-1] * len(prims))
    order = sorted(range(len(prims)), key=lambda i: prims[i][0])
    for i in order:
        top, bottom, kind, p = prims[i]
        rgb = tuple(int(v) for v in palette.get(geom["materials"][i], (150, 150, 150)))
        if owner[i] >= 0:
            continue  # objects are drawn by _draw_objects
        if bottom >= 1.4:  # wall cabinets, hoods, mirrors: outline only
            draw.rectangle(_rect(tf, (p[0], p[2], p[3], p[5])), outline=(110, 110, 110))
        elif kind == "box":
            draw.rectangle(_rect(tf, (p[0], p[2], p[3], p[5])), fill=rgb, outline=(40, 40, 40))
        else:
            draw.ellipse(_rect(tf, (p[0] - p[2], p[1] - p[2], p[0] + p[2], p[1] + p[2])), fill=rgb, outline=(40, 40, 40))
    _label_furniture(draw, geom, tf)
    walls = np.asarray(geom["walls"]).reshape(-1, 4)
    for wx0, wz0, wx1, wz1 in walls:
        (a, b), (c, d) = tf.to_pixel(np.array([[wx0, wz0], [wx1, wz1]]))
        draw.line((a, b, c, d), fill=(30, 30, 34), width=5)
    for op in geom.get("openings", []):
        wx0, wz0, wx1, wz1 = walls[op["wall"]]
        t = np.array([wx1 - wx0, wz1 - wz0]) / max(np.hypot(wx1 - wx0, wz1 - wz0), 1e-9)
        p0, p1 = np.array([wx0, wz0]) + op["u"][0] * t, np.array([wx0, wz0]) + op["u"][1] * t
        (a, b), (c, d) = tf.to_pixel(np.stack([p0, p1]))
        draw.line((a, b, c, d), fill=(150, 100, 60) if op["kind"] == "door" else (150, 200, 240), width=5)
        if op["kind"] == "door":
            draw.text(((a + c) / 2, (b + d) / 2), "door", fill=(250, 220, 150), font=font(11), anchor="mm")


def _label_furniture(draw: ImageDraw.ImageDraw, geom: dict, tf: MapTransform) -> None:
    """Small grey names of the furniture (one per kind within 1 m), under the object labels."""
    boxes = np.asarray(geom["boxes"]).reshape(-1, 6)
    cyls = np.asarray(geom["cylinders"]).reshape(-1, 5)
    fps = np.concatenate([boxes[:, [0, 2, 3, 5]], np.stack([cyls[:, 0] - cyls[:, 2], cyls[:, 1] - cyls[:, 2],
                                                           cyls[:, 0] + cyls[:, 2], cyls[:, 1] + cyls[:, 2]], 1)])
    done: list[tuple[str, np.ndarray]] = []
    for f in geom.get("furniture", []):
        if not f["prims"] or f["label"] in ("Cabinet", "Hood", "Rug"):
            continue
        fp = fps[f["prims"]]
        c = np.array([(fp[:, 0].min() + fp[:, 2].max()) / 2, (fp[:, 1].min() + fp[:, 3].max()) / 2])
        if any(lab == f["label"] and np.hypot(*(c - q)) < 1.0 for lab, q in done):
            continue
        done.append((f["label"], c))
        col, row = tf.to_pixel(c)[0]
        draw.text((col, row), f["label"], fill=(60, 60, 60), font=font(11), anchor="mm")


def _draw_objects(draw: ImageDraw.ImageDraw, scene: Scene, tf: MapTransform, palette: dict | None, labels: bool) -> None:
    placed: list[tuple[str, np.ndarray]] = []
    f = font(12)
    for o in sorted(scene.objects, key=lambda o: o.position[1] + o.size[1]):
        x, _, z = o.position
        sx, _, sz = o.size
        rgb = category_colour(o.category, palette)
        draw.rectangle(_rect(tf, (x - sx / 2, z - sz / 2, x + sx / 2, z + sz / 2)), fill=rgb, outline=(255, 255, 255))
    boxes: list[tuple] = []
    for o in scene.objects:
        p = np.array([o.position[0], o.position[2]])
        if not labels or any(c == o.category and np.hypot(*(p - q)) < 0.7 for c, q in placed):
            continue
        placed.append((o.category, p))
        c0, r0 = tf.to_pixel(p)[0]
        for dc, dr in ((0, 0), (0, -16), (0, 16), (0, -32), (0, 32), (-40, 0), (40, 0)):
            bbox = draw.textbbox((c0 + dc, r0 + dr), o.category, font=f, anchor="mm")
            if not any(bbox[0] < q[2] and q[0] < bbox[2] and bbox[1] < q[3] and q[1] < bbox[3] for q in boxes):
                break
        boxes.append(bbox)
        draw.rectangle((bbox[0] - 2, bbox[1] - 1, bbox[2] + 2, bbox[3] + 1), fill=(255, 255, 255))
        draw.text((c0 + dc, r0 + dr), o.category, fill=(0, 0, 0), font=f, anchor="mm")
