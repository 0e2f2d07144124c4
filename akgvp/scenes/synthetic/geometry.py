"""Geometry of one synthetic room and the ray casts shared by the renderer and visibility.

A room is a floor (a union of axis-aligned rectangles), full-height walls along the floor's
boundary, and primitives: axis-aligned boxes and vertical cylinders, each with a material, an
owner (index of the goal object it belongs to, or -1 for furniture) and a flag saying whether it
blocks the agent's body. Coordinates follow AI2-THOR: x right, y up, z forward, metres.

Movement uses a clearance raster (distance from a point to the nearest wall or blocking
footprint, 5 cm resolution): the agent (radius :data:`AGENT_RADIUS`) may stand where the
clearance is at least its radius, and a MoveAhead succeeds iff every point of the straight
segment between the two cell centres (sampled every 5 cm) has that clearance. So a diagonal
move past a corner or a table edge fails when the agent's disc would clip it, and succeeds in the
open even though it changes x and z at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.ndimage import distance_transform_edt

EYE_HEIGHT = 1.5
AGENT_RADIUS = 0.2
CEILING = 2.6
CLEARANCE_RES = 0.05
GEOMETRY_FORMAT = "akgvp-geometry/1"
_EPS = 1e-12


@dataclass
class Geometry:
    """Walls and primitives of one room.

    Shapes: ``floor (F, 4)`` rectangles ``x0 z0 x1 z1``; ``walls (W, 4)`` axis-aligned segments
    ``x0 z0 x1 z1`` with ``wall_normals (W, 2)`` pointing into the room; ``boxes (B, 6)``
    ``x0 y0 z0 x1 y1 z1``; ``cylinders (C, 5)`` ``cx cz r y0 y1``. Per primitive (boxes first,
    then cylinders, ``B + C`` entries): ``materials``, ``owner`` (object index or -1),
    ``blocks`` (bool) and ``front`` (-1 none, 0 +x, 1 -x, 2 +z, 3 -z: the face with the pattern).
    """

    room_type: str
    floor: np.ndarray
    walls: np.ndarray
    wall_normals: np.ndarray
    boxes: np.ndarray
    cylinders: np.ndarray
    materials: list[str]
    owner: np.ndarray
    blocks: np.ndarray
    front: np.ndarray
    openings: list[dict] = field(default_factory=list)
    furniture: list[dict] = field(default_factory=list)
    palette: dict[str, list[int]] = field(default_factory=dict)
    ceiling: float = CEILING

    @property
    def n_boxes(self) -> int:
        return len(self.boxes)

    @property
    def n_prims(self) -> int:
        return len(self.boxes) + len(self.cylinders)

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x0, z0, x1, z1)`` of the floor."""
        f = self.floor
        return float(f[:, 0].min()), float(f[:, 1].min()), float(f[:, 2].max()), float(f[:, 3].max())

    def footprints(self) -> np.ndarray:
        """``(B + C, 4)`` xz bounding rectangles ``x0 z0 x1 z1`` of every primitive."""
        return self._footprints

    @cached_property
    def _footprints(self) -> np.ndarray:
        b = self.boxes[:, [0, 2, 3, 5]]
        c = self.cylinders
        cf = np.stack([c[:, 0] - c[:, 2], c[:, 1] - c[:, 2], c[:, 0] + c[:, 2], c[:, 1] + c[:, 2]], 1)
        return np.concatenate([b, cf.reshape(-1, 4)])

    def inside_floor(self, xz: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: points ``(n, 2)`` lie on the floor."""
        f = self.floor[None]
        x, z = xz[:, None, 0], xz[:, None, 1]
        return ((x >= f[..., 0]) & (x <= f[..., 2]) & (z >= f[..., 1]) & (z <= f[..., 3])).any(1)

    @cached_property
    def clearance_raster(self) -> tuple[np.ndarray, np.ndarray]:
        """``(origin (2,), clearance (nx, nz))``: metres from each 5 cm cell centre to the nearest
        wall or blocking footprint (0 outside the floor)."""
        x0, z0, x1, z1 = self.bounds
        origin = np.array([x0, z0]) - CLEARANCE_RES
        nx = int(np.ceil((x1 - x0) / CLEARANCE_RES)) + 2
        nz = int(np.ceil((z1 - z0) / CLEARANCE_RES)) + 2
        cx = origin[0] + (np.arange(nx) + 0.5) * CLEARANCE_RES
        cz = origin[1] + (np.arange(nz) + 0.5) * CLEARANCE_RES
        gx, gz = np.meshgrid(cx, cz, indexing="ij")
        pts = np.stack([gx.ravel(), gz.ravel()], 1)
        free = self.inside_floor(pts).reshape(nx, nz)
        for x0b, z0b, x1b, z1b in self.footprints()[self.blocks]:
            free &= ~((gx >= x0b) & (gx <= x1b) & (gz >= z0b) & (gz <= z1b))
        return origin, distance_transform_edt(free) * CLEARANCE_RES

    def clearance(self, xz: np.ndarray) -> np.ndarray:
        """``(n,)`` clearance in metres at points ``(n, 2)`` (nearest raster cell)."""
        origin, raster = self.clearance_raster
        ij = np.floor((np.asarray(xz, dtype=np.float64) - origin) / CLEARANCE_RES).astype(np.int64)
        ok = (ij >= 0).all(1) & (ij[:, 0] < raster.shape[0]) & (ij[:, 1] < raster.shape[1])
        out = np.zeros(len(ij))
        out[ok] = raster[ij[ok, 0], ij[ok, 1]]
        return out

    def segment_clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        """The agent's disc can slide from ``a`` to ``b`` (xz, metres) without touching anything."""
        n = max(2, int(np.ceil(np.hypot(*(b - a)) / CLEARANCE_RES)) + 1)
        pts = a[None] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None]
        return bool((self.clearance(pts) >= AGENT_RADIUS).all())

    def to_json(self) -> dict:
        """The back-end neutral geometry record stored in ``scene.extra["geometry"]``."""
        r = lambda a: np.round(np.asarray(a, dtype=np.float64), 4).tolist()  # noqa: E731
        return {
            "format": GEOMETRY_FORMAT, "room_type": self.room_type, "ceiling": self.ceiling,
            "floor": r(self.floor), "walls": r(self.walls), "wall_normals": r(self.wall_normals),
            "boxes": r(self.boxes), "cylinders": r(self.cylinders), "materials": list(self.materials),
            "owner": [int(o) for o in self.owner], "blocks": [bool(b) for b in self.blocks],
            "front": [int(f) for f in self.front], "openings": self.openings,
            "furniture": self.furniture, "palette": self.palette,
        }

    @classmethod
    def from_json(cls, d: dict) -> Geometry:
        arr = lambda k, w: np.asarray(d[k], dtype=np.float64).reshape(-1, w)  # noqa: E731
        return cls(
            room_type=d["room_type"], floor=arr("floor", 4), walls=arr("walls", 4),
            wall_normals=arr("wall_normals", 2), boxes=arr("boxes", 6), cylinders=arr("cylinders", 5),
            materials=list(d["materials"]), owner=np.asarray(d["owner"], dtype=np.int64),
            blocks=np.asarray(d["blocks"], dtype=bool), front=np.asarray(d["front"], dtype=np.int64),
            openings=list(d["openings"]), furniture=list(d["furniture"]), palette=dict(d["palette"]),
            ceiling=float(d["ceiling"]),
        )


def _safe_inv(d: np.ndarray) -> np.ndarray:
    return 1.0 / np.where(np.abs(d) < _EPS, np.where(d < 0, -_EPS, _EPS), d)


def box_hits(o: np.ndarray, d: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slab test of rays ``o + t d`` (``o (R, 3)`` or ``(3,)``, ``d (R, 3)``) against ``boxes (M, 6)``.

    Returns ``t (R, M)`` of the entry point (inf: miss, or the origin is inside) and the entry
    face axis ``(R, M)`` (0 x, 1 y, 2 z). ``t`` is in units of ``d`` (segments: t in (0, 1)).
    """
    o = np.broadcast_to(o, d.shape)
    inv = _safe_inv(d)[:, None, :]
    lo = (boxes[None, :, 0:3] - o[:, None, :]) * inv
    hi = (boxes[None, :, 3:6] - o[:, None, :]) * inv
    tmin = np.minimum(lo, hi)
    t0 = tmin.max(-1)
    t1 = np.maximum(lo, hi).min(-1)
    hit = (t0 <= t1) & (t0 > 0)
    return np.where(hit, t0, np.inf), tmin.argmax(-1)


def cylinder_hits(o: np.ndarray, d: np.ndarray, cyl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rays against vertical cylinders ``cyl (M, 5)`` = ``cx cz r y0 y1``.

    Returns ``t (R, M)`` of the entry point (inf: miss) and the part hit (0 side, 1 cap).
    """
    o = np.broadcast_to(o, d.shape)
    ox = o[:, None, 0] - cyl[None, :, 0]
    oz = o[:, None, 2] - cyl[None, :, 1]
    oy = o[:, None, 1]
    dx, dy, dz = d[:, None, 0], d[:, None, 1], d[:, None, 2]
    r, y0, y1 = cyl[None, :, 2], cyl[None, :, 3], cyl[None, :, 4]
    a = np.maximum(dx * dx + dz * dz, _EPS)
    b = 2 * (ox * dx + oz * dz)
    c = ox * ox + oz * oz - r * r
    disc = b * b - 4 * a * c
    ts = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    ys = oy + ts * dy
    side = (disc >= 0) & (ts > 0) & (ys >= y0) & (ys <= y1) & (c > 0)
    outside_y = (oy > y1) | (oy < y0)
    ycap = np.where(oy > y1, y1, y0)
    tc = (ycap - oy) * _safe_inv(dy)
    px, pz = ox + tc * dx, oz + tc * dz
    cap = outside_y & (tc > 0) & (px * px + pz * pz <= r * r)
    t_side = np.where(side, ts, np.inf)
    t_cap = np.where(cap, tc, np.inf)
    return np.minimum(t_side, t_cap), (t_cap < t_side).astype(np.int8)


def wall_hits(o2: np.ndarray, d2: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """2-D rays ``o2 + t d2`` (``(R, 2)`` or ``(2,)``, ``d2 (R, 2)``) against wall segments ``(W, 4)``.

    Returns ``t (R, W)`` (inf: miss); walls are full height, so this decides wall occlusion.
    """
    o2 = np.broadcast_to(o2, d2.shape)
    vertical = walls[:, 0] == walls[:, 2]
    inv = _safe_inv(d2)
    tv = (walls[None, :, 0] - o2[:, None, 0]) * inv[:, None, 0]
    th = (walls[None, :, 1] - o2[:, None, 1]) * inv[:, None, 1]
    t = np.where(vertical[None], tv, th)
    px = o2[:, None, 0] + t * d2[:, None, 0]
    pz = o2[:, None, 1] + t * d2[:, None, 1]
    e = 1e-7
    on = np.where(
        vertical[None],
        (pz >= walls[None, :, 1] - e) & (pz <= walls[None, :, 3] + e),
        (px >= walls[None, :, 0] - e) & (px <= walls[None, :, 2] + e),
    )
    return np.where(on & (t > 1e-9), t, np.inf)


def prim_hits(geom: Geometry, o: np.ndarray, d: np.ndarray, prims: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Entry ``t (R, M)`` and face/part code ``(R, M)`` of rays against primitives ``prims``
    (indices into boxes-then-cylinders; all by default)."""
    if prims is None:
        prims = np.arange(geom.n_prims)
    prims = np.asarray(prims)
    nb = geom.n_boxes
    isbox = prims < nb
    t = np.full((len(d), len(prims)), np.inf)
    code = np.zeros((len(d), len(prims)), dtype=np.int8)
    if isbox.any():
        t[:, isbox], code[:, isbox] = box_hits(o, d, geom.boxes[prims[isbox]])
    if (~isbox).any():
        tc, part = cylinder_hits(o, d, geom.cylinders[prims[~isbox] - nb])
        t[:, ~isbox], code[:, ~isbox] = tc, part
    return t, code
