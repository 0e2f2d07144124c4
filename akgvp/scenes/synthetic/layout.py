"""Room shells and the placement toolkit used by the room-type furnishers.

A room is drawn on a 0.25 m lattice: a rectangle, an L (a corner cut away) or a notched room (a
closet or column pushed in from one wall). Walls are the lattice edges between floor and
non-floor cells, merged into straight segments. Furniture is placed against wall segments in a
local frame ``(a along the wall, b into the room)`` or on top of other furniture (surfaces).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import Geometry
from .materials import palette

CELL = 0.25

#: Base floor size ranges (metres, before the profile's room_scale) and shape odds per type.
ROOM_SIZES: dict[str, dict] = {
    "kitchen": {"w": (3.25, 4.0), "d": (3.5, 4.25), "shapes": {"rect": 0.5, "L": 0.35, "notch": 0.15}},
    "living_room": {"w": (4.0, 4.75), "d": (4.25, 5.25), "shapes": {"rect": 0.4, "L": 0.4, "notch": 0.2}},
    "bedroom": {"w": (3.5, 4.0), "d": (3.75, 4.5), "shapes": {"rect": 0.5, "L": 0.35, "notch": 0.15}},
    "bathroom": {"w": (2.0, 2.75), "d": (2.25, 3.0), "shapes": {"rect": 0.65, "L": 0.35, "notch": 0.0}},
}
#: Smallest side per type (the furniture must fit even at a small room_scale).
MIN_SIDE: dict[str, float] = {"kitchen": 3.0, "living_room": 3.25, "bedroom": 3.0, "bathroom": 2.0}


def _lattice(v: float) -> int:
    return max(1, int(round(v / CELL)))


def room_mask(room_type: str, rng: np.random.Generator, scale: float) -> tuple[np.ndarray, str]:
    """Floor cells ``(nx, nz)`` bool on the 0.25 m lattice and the shape name."""
    spec = ROOM_SIZES[room_type]
    w = max(MIN_SIDE[room_type], rng.uniform(*spec["w"]) * scale)
    d = max(MIN_SIDE[room_type], rng.uniform(*spec["d"]) * scale)
    nx, nz = _lattice(w), _lattice(d)
    mask = np.ones((nx, nz), dtype=bool)
    names = list(spec["shapes"])
    shape = names[rng.choice(len(names), p=list(spec["shapes"].values()))]
    if shape == "L":
        cx, cz = max(2, int(nx * rng.uniform(0.3, 0.45))), max(2, int(nz * rng.uniform(0.3, 0.45)))
        sx, sz = rng.integers(2), rng.integers(2)
        mask[(slice(None, cx) if sx else slice(nx - cx, None)), (slice(None, cz) if sz else slice(nz - cz, None))] = False
    elif shape == "notch":
        side = rng.integers(4)
        along, across = (nx, nz) if side < 2 else (nz, nx)
        wn, dn = max(2, int(along * rng.uniform(0.25, 0.4))), max(2, int(across * rng.uniform(0.2, 0.3)))
        start = rng.integers(1, max(2, along - wn))
        sl_along = slice(start, start + wn)
        sl_across = slice(None, dn) if side % 2 == 0 else slice(across - dn, None)
        if side < 2:
            mask[sl_along, sl_across] = False
        else:
            mask[sl_across, sl_along] = False
    return mask, shape


def mask_walls(mask: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wall segments ``(W, 4)`` and inward normals ``(W, 2)`` of a lattice floor mask."""
    pad = np.pad(mask, 1)
    segs: list[tuple] = []
    # vertical edges at lattice x = i, between cells i-1 and i
    for i in range(pad.shape[0] - 1):
        left, right = pad[i, 1:-1], pad[i + 1, 1:-1]
        for normal, edge in ((1, right & ~left), (-1, left & ~right)):
            segs += [(i, j0, j1, "v", normal) for j0, j1 in _runs(edge)]
    for j in range(pad.shape[1] - 1):
        low, high = pad[1:-1, j], pad[1:-1, j + 1]
        for normal, edge in ((1, high & ~low), (-1, low & ~high)):
            segs += [(j, i0, i1, "h", normal) for i0, i1 in _runs(edge)]
    walls, normals = [], []
    for k, a0, a1, kind, nrm in segs:
        if kind == "v":
            walls.append([k * CELL, a0 * CELL, k * CELL, a1 * CELL])
            normals.append([nrm, 0])
        else:
            walls.append([a0 * CELL, k * CELL, a1 * CELL, k * CELL])
            normals.append([0, nrm])
    w = np.asarray(walls, dtype=np.float64)
    w[:, [0, 2]] += origin[0]
    w[:, [1, 3]] += origin[1]
    return w, np.asarray(normals, dtype=np.float64)


def _runs(edge: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs ``[j0, j1)`` of True in a 1-D bool array."""
    d = np.diff(np.concatenate([[0], edge.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def mask_rects(mask: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Floor as rectangles ``(F, 4)``: one per run of cells in each lattice column."""
    rects = []
    for i in range(mask.shape[0]):
        for j0, j1 in _runs(mask[i]):
            rects.append([i * CELL, j0 * CELL, (i + 1) * CELL, j1 * CELL])
    r = np.asarray(rects, dtype=np.float64)
    r[:, [0, 2]] += origin[0]
    r[:, [1, 3]] += origin[1]
    return r


@dataclass
class Frame:
    """A local frame on a wall: world xz = ``o + a t + b n`` (t along the wall, n into the room)."""

    o: np.ndarray
    t: np.ndarray
    n: np.ndarray
    wall: int = -1

    def rect(self, a0: float, a1: float, b0: float, b1: float) -> np.ndarray:
        """World rectangle ``x0 z0 x1 z1`` of the local rectangle ``[a0, a1] x [b0, b1]``."""
        pts = np.array([self.o + a * self.t + b * self.n for a in (a0, a1) for b in (b0, b1)])
        return np.array([pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()])

    def point(self, a: float, b: float) -> np.ndarray:
        return self.o + a * self.t + b * self.n

    @property
    def front(self) -> int:
        return facing_code(self.n)


def facing_code(n: np.ndarray) -> int:
    """Front-face code of an axis direction: 0 +x, 1 -x, 2 +z, 3 -z."""
    if abs(n[0]) > 0.5:
        return 0 if n[0] > 0 else 1
    return 2 if n[1] > 0 else 3


def _overlap(r: np.ndarray, rects: list[np.ndarray], margin: float = 0.0) -> bool:
    return any(r[0] < q[2] + margin and q[0] < r[2] + margin and r[1] < q[3] + margin and q[1] < r[3] + margin for q in rects)


@dataclass
class Surface:
    """A horizontal top (``rect`` xz, height ``y``) on which small objects are set."""

    rect: np.ndarray
    y: float
    kind: str
    facing: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0]))
    used: list[np.ndarray] = field(default_factory=list)


class RoomBuilder:
    """Collects primitives, goal objects and furniture of one room while it is furnished."""

    def __init__(self, room_type: str, rng: np.random.Generator, scale: float):
        self.room_type, self.rng = room_type, rng
        mask, self.shape = room_mask(room_type, rng, scale)
        nx, nz = mask.shape
        self.origin = -np.array([np.floor(nx * CELL / 2 / 0.5) * 0.5, np.floor(nz * CELL / 2 / 0.5) * 0.5])
        self.mask = mask
        self.walls, self.normals = mask_walls(mask, self.origin)
        self.floor = mask_rects(mask, self.origin)
        self.boxes: list[list[float]] = []
        self.cyls: list[list[float]] = []
        self.box_meta: list[tuple] = []
        self.cyl_meta: list[tuple] = []
        self.objects: list[str] = []
        self.furniture: list[dict] = []
        self.taken: list[np.ndarray] = []  # footprints (+ keep-outs) for collision
        self.wall_used: dict[int, list[tuple[float, float]]] = {}
        self.surfaces: list[Surface] = []
        self.openings: list[dict] = []
        self.burners: list[np.ndarray] = []  # xz of stove burners (pans and pots go there)

    # ---- primitives -------------------------------------------------------------------
    def box(self, rect: np.ndarray, y0: float, y1: float, mat: str, owner: int = -1,
            blocks: bool = True, front: int = -1) -> int:
        self.boxes.append([rect[0], y0, rect[1], rect[2], y1, rect[3]])
        self.box_meta.append((mat, owner, blocks, front))
        return len(self.boxes) - 1

    def cyl(self, cx: float, cz: float, r: float, y0: float, y1: float, mat: str, owner: int = -1,
            blocks: bool = True) -> int:
        self.cyls.append([cx, cz, r, y0, y1])
        self.cyl_meta.append((mat, owner, blocks, -1))
        return -len(self.cyls)  # negative: cylinder, resolved in geometry()

    def new_object(self, category: str) -> int:
        self.objects.append(category)
        return len(self.objects) - 1

    def add_furniture(self, label: str, prims: list[int]) -> None:
        self.furniture.append({"label": label, "prims": prims})

    # ---- placement ----------------------------------------------------------------------
    def wall_frame(self, w: int) -> Frame:
        x0, z0, x1, z1 = self.walls[w]
        t = np.array([x1 - x0, z1 - z0]) / max(np.hypot(x1 - x0, z1 - z0), 1e-9)
        return Frame(np.array([x0, z0]), t, self.normals[w].copy(), w)

    def wall_length(self, w: int) -> float:
        x0, z0, x1, z1 = self.walls[w]
        return float(np.hypot(x1 - x0, z1 - z0))

    def rect_on_floor(self, r: np.ndarray) -> bool:
        xs = np.linspace(r[0] + 1e-3, r[2] - 1e-3, 5)
        zs = np.linspace(r[1] + 1e-3, r[3] - 1e-3, 5)
        gx, gz = np.meshgrid(xs, zs, indexing="ij")
        pts = np.stack([gx.ravel(), gz.ravel()], 1)
        f = self.floor[None]
        inside = ((pts[:, None, 0] >= f[..., 0]) & (pts[:, None, 0] <= f[..., 2])
                  & (pts[:, None, 1] >= f[..., 1]) & (pts[:, None, 1] <= f[..., 3])).any(1)
        return bool(inside.all())

    def fits(self, r: np.ndarray, margin: float = 0.0) -> bool:
        return self.rect_on_floor(r) and not _overlap(r, self.taken, margin)

    def wall_slot(self, width: float, depth: float, walls: list[int] | None = None,
                  at: str = "any", margin: float = 0.05, front_clear: float = 0.45) -> tuple[Frame, float] | None:
        """A free place for a ``width x depth`` item with its back to a wall: ``(frame, a0)``.

        ``at``: "end" (against a corner), "centre" or "any". The strip ``front_clear`` deep in
        front of it must stay free of other furniture (so the agent can reach it).
        """
        cands = walls if walls is not None else list(range(len(self.walls)))
        order = self.rng.permutation(len(cands))
        for k in order:
            w = cands[k]
            length = self.wall_length(w)
            if length < width + 0.1:
                continue
            f = self.wall_frame(w)
            opts = {"end": [0.0, length - width], "centre": [(length - width) / 2]}.get(at)
            if opts is None:
                opts = list(self.rng.uniform(0, length - width, 6)) + [0.0, length - width]
            for a0 in self.rng.permutation(opts):
                r = f.rect(a0, a0 + width, 0.0, depth)
                clear = f.rect(a0, a0 + width, depth, depth + front_clear)
                if self.fits(r, margin) and self.fits(clear, -0.01) and self._wall_free(w, a0, a0 + width):
                    return f, float(a0)
        return None

    def _wall_free(self, w: int, a0: float, a1: float) -> bool:
        return all(a1 <= u0 or a0 >= u1 for u0, u1 in self.wall_used.get(w, []))

    def claim(self, r: np.ndarray, wall: int = -1, a: tuple[float, float] | None = None) -> None:
        self.taken.append(np.asarray(r, dtype=np.float64))
        if wall >= 0 and a is not None:
            self.wall_used.setdefault(wall, []).append(a)

    def free_spot(self, w: float, d: float, margin: float = 0.5, tries: int = 60) -> np.ndarray | None:
        """A free-standing ``w x d`` rectangle with ``margin`` of room around it, or None."""
        x0, z0 = self.floor[:, 0].min(), self.floor[:, 1].min()
        x1, z1 = self.floor[:, 2].max(), self.floor[:, 3].max()
        for _ in range(tries):
            cx, cz = self.rng.uniform(x0 + w / 2, x1 - w / 2), self.rng.uniform(z0 + d / 2, z1 - d / 2)
            r = np.array([cx - w / 2, cz - d / 2, cx + w / 2, cz + d / 2])
            grown = r + np.array([-margin, -margin, margin, margin])
            if self.rect_on_floor(grown) and not _overlap(grown, self.taken):
                return r
        return None

    def surface_spot(self, surf: Surface, w: float, d: float, inset: float = 0.04) -> np.ndarray | None:
        """Centre xz of a free ``w x d`` place on ``surf`` (or None)."""
        r = surf.rect
        if r[2] - r[0] < w + 2 * inset or r[3] - r[1] < d + 2 * inset:
            return None
        for _ in range(30):
            cx = self.rng.uniform(r[0] + inset + w / 2, r[2] - inset - w / 2)
            cz = self.rng.uniform(r[1] + inset + d / 2, r[3] - inset - d / 2)
            q = np.array([cx - w / 2, cz - d / 2, cx + w / 2, cz + d / 2])
            if not _overlap(q, surf.used, 0.03):
                surf.used.append(q)
                return np.array([cx, cz])
        return None

    # ---- result ---------------------------------------------------------------------------
    def geometry(self) -> Geometry:
        nb = len(self.boxes)
        meta = self.box_meta + self.cyl_meta
        for f in self.furniture:
            f["prims"] = [p if p >= 0 else nb + (-p - 1) for p in f["prims"]]
        return Geometry(
            room_type=self.room_type, floor=self.floor, walls=self.walls, wall_normals=self.normals,
            boxes=np.asarray(self.boxes, dtype=np.float64).reshape(-1, 6),
            cylinders=np.asarray(self.cyls, dtype=np.float64).reshape(-1, 5),
            materials=[m[0] for m in meta], owner=np.array([m[1] for m in meta], dtype=np.int64),
            blocks=np.array([m[2] for m in meta], dtype=bool), front=np.array([m[3] for m in meta], dtype=np.int64),
            openings=self.openings, furniture=self.furniture, palette=palette(),
        )
