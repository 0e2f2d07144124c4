"""First-person RGB renderer: numpy ray casting into a panorama, resampled into the 16 views.

All 16 views of a position share the eye point, so each position is ray-cast once into an
equirectangular panorama (yaw x elevation, a little finer than the views' pixels); each view is a
fixed gather from it (pinhole camera, square image, horizontal = vertical FOV 90 deg, pitched
down by the horizon). Walls are cast per panorama column in 2-D (they are full height); floor and
ceiling follow from the elevation; boxes and cylinders are cast only on the rays inside their
angular window. Surfaces are shaded by a fixed light direction and distance, with patterns per
material (see :mod:`.materials`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ...constants import HORIZONS, ROTATIONS
from .geometry import EYE_HEIGHT, Geometry, prim_hits, wall_hits
from .materials import MATERIALS, ROOM_STYLE

E_TOP, E_BOTTOM = 46.0, -76.0
LIGHT = np.array([0.35, 0.9, 0.55]) / np.linalg.norm([0.35, 0.9, 0.55])


@dataclass(frozen=True)
class Panorama:
    """Ray directions of the panorama: ``dirs (Hp, Wp, 3)`` unit, ``Wp`` divisible by 8."""

    step: float
    n_cols: int
    n_rows: int
    dirs: np.ndarray
    yaw: np.ndarray
    tan_e: np.ndarray
    cos_e: np.ndarray


@lru_cache(maxsize=4)
def panorama(image_size: int, fov: float = 90.0) -> Panorama:
    centre_px = np.rad2deg(np.arctan(np.tan(np.deg2rad(fov / 2)) / (image_size / 2)))
    n_cols = 8 * max(8, int(round(360.0 / (8 * centre_px))))
    step = 360.0 / n_cols
    n_rows = int(np.ceil((E_TOP - E_BOTTOM) / step))
    yaw = np.deg2rad((np.arange(n_cols) + 0.5) * step)
    elev = np.deg2rad(E_TOP - (np.arange(n_rows) + 0.5) * step)
    ce, se = np.cos(elev)[:, None], np.sin(elev)[:, None]
    dirs = np.stack([ce * np.sin(yaw)[None], np.broadcast_to(se, (n_rows, n_cols)), ce * np.cos(yaw)[None]], -1)
    return Panorama(step, n_cols, n_rows, dirs, yaw, np.tan(elev), np.cos(elev))


@lru_cache(maxsize=8)
def view_index(image_size: int, fov: float = 90.0) -> np.ndarray:
    """``(16, S, S)`` flat panorama index of every view pixel, views in contract order."""
    pano = panorama(image_size, fov)
    s = image_size
    f = (s / 2) / np.tan(np.deg2rad(fov / 2))
    a = (np.arange(s) + 0.5 - s / 2) / f
    right, up = np.meshgrid(a, -a, indexing="xy")
    shift = pano.n_cols // len(ROTATIONS)
    per_h = []
    for hor in HORIZONS:
        th = np.deg2rad(hor)
        # camera pitched down by th: forward (0, -sin, cos), up (0, cos, sin), right (1, 0, 0)
        dx, dy, dz = right, up * np.cos(th) - np.sin(th), up * np.sin(th) + np.cos(th)
        yaw = np.rad2deg(np.arctan2(dx, dz)) % 360.0
        elev = np.rad2deg(np.arctan2(dy, np.hypot(dx, dz)))
        cols = np.floor(yaw / pano.step).astype(np.int64)
        rows = np.clip(np.floor((E_TOP - elev) / pano.step).astype(np.int64), 0, pano.n_rows - 1)
        per_h.append((rows, cols))
    out = [rows * pano.n_cols + (cols + r * shift) % pano.n_cols for r in range(len(ROTATIONS)) for rows, cols in per_h]
    return np.stack(out)


def render_position(geom: Geometry, xz: np.ndarray, image_size: int, with_ids: bool = False):
    """The 16 views ``(16, S, S, 3)`` uint8 of a position, in contract order (heading, horizon).

    With ``with_ids`` also ``(16, S, S)`` int32: the object index seen by each pixel (-1 none)
    and ``(16, S, S)`` float32 hit distance (m) from the eye.
    """
    pano = panorama(image_size)
    rgb, pid, depth = render_panorama(geom, np.array([xz[0], EYE_HEIGHT, xz[1]]), pano)
    idx = view_index(image_size)
    packed = np.concatenate([rgb, np.zeros(rgb.shape[:2] + (1,), np.uint8)], -1).reshape(-1).view(np.uint32)
    frames = packed[idx].view(np.uint8).reshape(idx.shape + (4,))[..., :3]
    if not with_ids:
        return np.ascontiguousarray(frames)
    owner = np.concatenate([geom.owner, [-1, -1, -1]])  # pid -1/-2/-3 index the tail
    return np.ascontiguousarray(frames), owner[pid.ravel()[idx]].astype(np.int32), depth.ravel()[idx].astype(np.float32)


def _windows(geom: Geometry, eye: np.ndarray, pano: Panorama) -> np.ndarray:
    """``(M, 4)`` int ``r0 r1 c0 c1`` (inclusive rows, columns possibly < 0 or >= Wp: wrap) of the
    panorama rays that can hit each primitive from ``eye``."""
    fp = geom.footprints()
    ys = np.concatenate([geom.boxes[:, [1, 4]], geom.cylinders[:, 3:5]])
    ex, ey, ez = eye
    cx = fp[:, [0, 2, 0, 2]] - ex
    cz = fp[:, [1, 1, 3, 3]] - ez
    inside = (fp[:, 0] - 0.02 <= ex) & (ex <= fp[:, 2] + 0.02) & (fp[:, 1] - 0.02 <= ez) & (ez <= fp[:, 3] + 0.02)
    dmax = np.maximum(np.hypot(cx, cz).max(1), 1e-3)
    dmin = np.maximum(np.hypot(np.maximum.reduce([fp[:, 0] - ex, np.zeros(len(fp)), ex - fp[:, 2]]),
                               np.maximum.reduce([fp[:, 1] - ez, np.zeros(len(fp)), ez - fp[:, 3]])), 1e-3)
    yc = np.rad2deg(np.arctan2((fp[:, 0] + fp[:, 2]) / 2 - ex, (fp[:, 1] + fp[:, 3]) / 2 - ez))
    off = (np.rad2deg(np.arctan2(cx, cz)) - yc[:, None] + 180.0) % 360.0 - 180.0
    c0 = np.floor((yc + off.min(1)) / pano.step).astype(np.int64) - 1
    c1 = np.ceil((yc + off.max(1)) / pano.step).astype(np.int64) + 1
    c0 = np.where(inside, 0, c0)
    c1 = np.where(inside, pano.n_cols - 1, c1)
    es = np.rad2deg(np.arctan2(ys[:, :, None] - ey, np.stack([dmin, dmax], 1)[:, None, :])).reshape(len(fp), 4)
    r0 = np.maximum(0, np.floor((E_TOP - es.max(1)) / pano.step).astype(np.int64) - 1)
    r1 = np.minimum(pano.n_rows - 1, np.ceil((E_TOP - es.min(1)) / pano.step).astype(np.int64) + 1)
    r1 = np.where(inside & (ys[:, 1] < ey), pano.n_rows - 1, r1)
    r0 = np.where(inside & (ys[:, 0] > ey), 0, r0)
    return np.stack([r0, r1, c0, c1], 1)


def _slices(r0: int, r1: int, c0: int, c1: int, n_cols: int) -> list[tuple[slice, slice]]:
    """Row/column slices of a window whose columns may wrap around the panorama."""
    rs = slice(r0, r1 + 1)
    if c1 - c0 + 1 >= n_cols:
        return [(rs, slice(0, n_cols))]
    a, b = c0 % n_cols, c1 % n_cols
    if a <= b:
        return [(rs, slice(a, b + 1))]
    return [(rs, slice(a, n_cols)), (rs, slice(0, b + 1))]


def render_panorama(geom: Geometry, eye: np.ndarray, pano: Panorama) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``rgb (Hp, Wp, 3)`` uint8, primitive id ``(Hp, Wp)`` (-1 wall, -2 floor, -3 ceiling) and depth."""
    d2 = np.stack([np.sin(pano.yaw), np.cos(pano.yaw)], 1)
    tw = wall_hits(eye[[0, 2]], d2, geom.walls)
    widx = tw.argmin(1)
    dh = np.minimum(tw[np.arange(len(tw)), widx], 50.0)
    y_at = eye[1] + dh[None] * pano.tan_e[:, None]
    tan = pano.tan_e[:, None]
    up = np.where(tan > 0, (geom.ceiling - eye[1]) / np.maximum(tan, 1e-9), np.inf)
    down = np.where(tan < 0, eye[1] / np.maximum(-tan, 1e-9), np.inf)
    dh_hit = np.where(y_at > geom.ceiling, up, np.where(y_at < 0, down, dh[None]))
    pid = np.where(y_at > geom.ceiling, -3, np.where(y_at < 0, -2, -1)).astype(np.int32)
    depth = dh_hit / pano.cos_e[:, None]
    code = np.zeros(depth.shape, dtype=np.int8)
    for i, (r0, r1, c0, c1) in enumerate(_windows(geom, eye, pano)):
        for rs, cs in _slices(r0, r1, c0, c1, pano.n_cols):
            sub = pano.dirs[rs, cs]
            t, c = prim_hits(geom, eye, sub.reshape(-1, 3), [i])
            t, c = t[:, 0].reshape(sub.shape[:2]), c[:, 0].reshape(sub.shape[:2])
            better = t < depth[rs, cs]
            if better.any():
                depth[rs, cs][better] = t[better]
                pid[rs, cs][better] = i
                code[rs, cs][better] = c[better]
    rgb = _shade(geom, eye, pano, depth, pid, code, widx, dh)
    return rgb, pid, depth


# ------------------------------------------------------------------------------- shading
def _hash(p: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) for integer lattice points ``(..., k)``."""
    v = np.sin(p @ np.array([12.9898, 78.233, 37.719][: p.shape[-1]], dtype=p.dtype)) * 43758.5453
    return v - np.floor(v)


def _lambert(n: np.ndarray) -> np.ndarray:
    return 0.62 + 0.38 * np.clip(np.asarray(n, dtype=np.float32) @ LIGHT.astype(np.float32), 0, 1)


def _shade(geom: Geometry, eye, pano: Panorama, depth, pid, code, widx, dh) -> np.ndarray:
    """Shade the panorama: room shell on the full grid, each primitive inside its window."""
    eye = eye.astype(np.float32)
    depth = depth.astype(np.float32)
    fog = 1.0 / (1.0 + np.float32(0.05) * depth)
    style = ROOM_STYLE[geom.room_type]
    out = np.empty(depth.shape + (3,), dtype=np.float32)
    sy, cy = np.sin(pano.yaw).astype(np.float32), np.cos(pano.yaw).astype(np.float32)
    tan = pano.tan_e.astype(np.float32)
    below, above = tan < 0, tan >= 0
    dfl = eye[1] / -tan[below]
    out[below] = _floor(eye[0] + dfl[:, None] * sy[None], eye[2] + dfl[:, None] * cy[None], style) * _lambert([0, 1, 0])
    dce = (geom.ceiling - eye[1]) / np.maximum(tan[above], 1e-6)
    ceil, glow = _ceiling(geom, eye[0] + dce[:, None] * sy[None], eye[2] + dce[:, None] * cy[None])
    out[above] = np.where(glow[..., None], ceil, ceil * 0.9)
    lit = np.zeros(depth.shape, dtype=bool)
    lit[above] = glow
    wall = pid == -1
    rows = np.flatnonzero(wall.any(1))
    if len(rows):
        r0, r1 = rows[0], rows[-1] + 1
        y = eye[1] + dh[None] * tan[r0:r1, None]
        wc = _wall(geom, eye, pano.yaw, widx, dh, y, style)
        out[r0:r1] = np.where(wall[r0:r1, :, None], wc, out[r0:r1])
    shell = out * np.where(lit & (pid == -3), 1.0, fog)[..., None]
    for i, (r0, r1, c0, c1) in enumerate(_windows(geom, eye, pano)):
        for rs, cs in _slices(r0, r1, c0, c1, pano.n_cols):
            m = pid[rs, cs] == i
            if not m.any():
                continue
            d = pano.dirs[rs, cs][m]
            p = (eye[None] + depth[rs, cs][m][:, None] * d).astype(np.float32)
            c, n, g = _prim(geom, i, p, d, code[rs, cs][m])
            shade = np.where(g, 1.0, _lambert(n) * fog[rs, cs][m])
            shell[rs, cs][m] = c * shade[:, None]
    return np.clip(shell, 0, 255).astype(np.uint8)


def _wall(geom: Geometry, eye, yaw, widx, dh, y, style):
    """Wall colours ``(rows, Wp, 3)`` shaded; ``y (rows, Wp)`` the hit height per ray."""
    seg = geom.walls[widx]
    n = geom.wall_normals[widx]
    hx = eye[0] + dh * np.sin(yaw)
    hz = eye[2] + dh * np.cos(yaw)
    u = np.broadcast_to(np.hypot(hx - seg[:, 0], hz - seg[:, 1]).astype(np.float32)[None], y.shape)
    w_col = np.broadcast_to(widx[None], y.shape)
    col = np.empty(y.shape + (3,), dtype=np.float32)
    col[:] = style["wall"]
    if geom.room_type == "bathroom":
        tile = y < 1.2
        grout = (np.abs((u / 0.2) % 1 - 0.5) > 0.46) | (np.abs((y / 0.2) % 1 - 0.5) > 0.46)
        col[tile & grout] = (170, 180, 186)
        col[tile & ~grout] = (244, 246, 248)
    col[y < 0.1] = (235, 232, 225) if geom.room_type != "bathroom" else (120, 150, 180)
    for op in geom.openings:
        a0, a1 = op["u"]
        y0, y1 = op["y"]
        m = (w_col == op["wall"]) & (u >= a0) & (u <= a1) & (y >= y0) & (y <= y1)
        if m.any():
            fu, fv = (u[m] - a0) / (a1 - a0), (y[m] - y0) / (y1 - y0)
            col[m] = _door(fu, fv) if op["kind"] == "door" else _window(fu, fv)
    lam = _lambert(np.stack([n[:, 0], np.zeros(len(n)), n[:, 1]], 1))
    return col * lam[None, :, None]


def _door(u, v):
    col = np.empty((len(u), 3), dtype=np.float32)
    col[:] = (128, 84, 52)
    frame = (u < 0.06) | (u > 0.94) | (v > 0.97)
    panel = ((np.abs(u - 0.5) < 0.34) & (((v > 0.55) & (v < 0.9)) | ((v > 0.1) & (v < 0.45))))
    edge = panel & ~((np.abs(u - 0.5) < 0.31) & (((v > 0.57) & (v < 0.88)) | ((v > 0.12) & (v < 0.43))))
    col[edge] = (96, 60, 36)
    col[frame] = (240, 238, 230)
    knob = (np.abs(u - 0.86) < 0.035) & (np.abs(v - 0.49) < 0.02)
    col[knob] = (220, 190, 80)
    return col


def _window(u, v):
    col = np.stack([150 + 50 * v, 195 + 35 * v, 235 + 15 * v], 1).astype(np.float32)
    frame = (u < 0.05) | (u > 0.95) | (v < 0.05) | (v > 0.95) | (np.abs(u - 0.5) < 0.02) | (np.abs(v - 0.55) < 0.02)
    col[frame] = (245, 245, 245)
    return col


def _floor(x: np.ndarray, z: np.ndarray, style) -> np.ndarray:
    """Floor colours ``(..., 3)`` at points ``x, z (...)`` (tiles or planks by room type)."""
    kind, (c1, c2) = style["floor"], style["floor_rgb"]
    c1, c2 = np.asarray(c1, dtype=np.float32), np.asarray(c2, dtype=np.float32)
    if kind == "planks":
        j = np.floor(z / 0.18)
        k = np.floor(x / 1.2 + 0.37 * j)
        h = _hash(np.stack([j, k], -1))
        col = c1 * (1 - h[..., None]) + c2 * h[..., None]
        seam = ((z / 0.18) % 1 < 0.05) | ((x / 1.2 + 0.37 * j) % 1 < 0.01)
        col[seam] *= 0.7
        return col
    size = 0.4 if kind == "tiles" else 0.2
    i, j = np.floor(x / size), np.floor(z / size)
    if kind == "tiles":
        col = np.where(((i + j) % 2 == 0)[..., None], c1, c2)
    else:
        col = np.where((_hash(np.stack([i, j], -1)) < 0.12)[..., None], c2, c1)
    grout = ((x / size) % 1 < 0.03) | ((z / size) % 1 < 0.03)
    col[grout] *= 0.7
    return col


def _ceiling(geom: Geometry, x: np.ndarray, z: np.ndarray):
    """Ceiling colours ``(..., 3)`` and the lamp (self-lit) mask."""
    x0, z0, x1, z1 = geom.bounds
    col = np.empty(x.shape + (3,), dtype=np.float32)
    col[:] = (238, 238, 232)
    lamp = np.hypot(x - (x0 + x1) / 2, z - (z0 + z1) / 2) < 0.25
    col[lamp] = (255, 250, 225)
    return col, lamp


def _prim(geom: Geometry, i: int, p, d, code):
    """Colour, normal and self-lit flag of the hits ``p (n, 3)`` on primitive ``i``."""
    mat = MATERIALS[geom.materials[i]]
    nb = geom.n_boxes
    if i < nb:
        lo, hi = geom.boxes[i, :3], geom.boxes[i, 3:]
        ax = code.astype(np.int64)
        normal = np.zeros((len(p), 3))
        normal[np.arange(len(p)), ax] = -np.sign(d[np.arange(len(p)), ax])
        q = (p - lo) / np.maximum(hi - lo, 1e-6)
        top = ax == 1
        u = np.where(ax == 0, q[:, 2], q[:, 0])
        v = np.where(top, q[:, 2], q[:, 1])
        fc = geom.front[i]
        front = np.zeros(len(p), dtype=bool)
        if fc >= 0:
            axis, sign = (0 if fc < 2 else 2), (1.0 if fc % 2 == 0 else -1.0)
            front = (ax == axis) & (normal[:, axis] == sign)
            if (axis == 2) == (sign > 0):  # u runs left to right for a viewer facing the front
                u = np.where(front, 1 - u, u)
        top &= normal[:, 1] > 0
        rr = np.zeros(len(p))
    else:
        cx, cz, r, y0, y1 = geom.cylinders[i - nb]
        dx, dz = p[:, 0] - cx, p[:, 2] - cz
        top = code == 1
        normal = np.where(top[:, None], np.array([0.0, 1.0, 0.0]) * np.sign(eye_above(p, d))[:, None],
                          np.stack([dx / r, np.zeros(len(p)), dz / r], 1))
        top &= normal[:, 1] > 0
        u = (np.arctan2(dx, dz) / (2 * np.pi)) % 1.0
        v = (p[:, 1] - y0) / max(y1 - y0, 1e-6)
        rr = np.hypot(dx, dz) / r
        front = np.zeros(len(p), dtype=bool)
    col = np.empty((len(p), 3))
    col[:] = mat.rgb
    col = PATTERNS[mat.pattern](col, u, v, rr, top, front, p)
    glow = np.full(len(p), mat.emissive)
    if mat.pattern in ("screen", "tv", "phone"):
        glow |= front | (top & (mat.pattern == "phone"))
    return col, normal, glow


def eye_above(p, d):
    """+1 where the ray came from above (it travels down), -1 otherwise."""
    return np.where(d[:, 1] < 0, 1.0, -1.0)


# ------------------------------------------------------------------------------- patterns
def _box_mask(u, v, u0, u1, v0, v1):
    return (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)


def p_plain(col, u, v, rr, top, front, p):
    return col


def p_speckle(col, u, v, rr, top, front, p):
    return col * (0.9 + 0.1 * _hash(np.floor(p * 40)))[:, None]


def p_wood(col, u, v, rr, top, front, p):
    g = 0.88 + 0.12 * np.sin(40 * (p[:, 0] + p[:, 2]) + 3 * np.sin(11 * p[:, 1] + 7 * p[:, 0]))
    return col * g[:, None]


def p_cabinet(col, u, v, rr, top, front, p):
    line = front & ((np.abs(u - 0.5) < 0.012) | (u < 0.02) | (u > 0.98) | (v > 0.97) | (v < 0.03))
    handle = front & (_box_mask(u, v, 0.42, 0.46, 0.72, 0.86) | _box_mask(u, v, 0.54, 0.58, 0.72, 0.86))
    col[line] *= 0.72
    col[handle] = (120, 120, 125)
    return col


def p_oven(col, u, v, rr, top, front, p):
    col[front & _box_mask(u, v, 0.12, 0.88, 0.15, 0.6)] = (90, 52, 30)
    col[front & _box_mask(u, v, 0.1, 0.9, 0.65, 0.69)] = (200, 200, 205)
    knobs = front & (v > 0.82) & (np.abs(((u * 5) % 1) - 0.5) < 0.2) & (v < 0.93)
    col[knobs] = (220, 220, 220)
    return col


def p_drawers(col, u, v, rr, top, front, p):
    col = p_wood(col, u, v, rr, top, front, p)
    line = front & (np.abs(((v * 3) % 1) - 0.5) > 0.47)
    knob = front & (np.abs(u - 0.5) < 0.04) & (np.abs(((v * 3) % 1) - 0.5) < 0.06)
    col[line] *= 0.55
    col[knob] = (225, 200, 110)
    return col


def p_fabric(col, u, v, rr, top, front, p):
    chk = (np.floor(p[:, 0] * 20) + np.floor(p[:, 1] * 20) + np.floor(p[:, 2] * 20)) % 2
    return col * (0.93 + 0.07 * chk)[:, None]


def p_rug(col, u, v, rr, top, front, p):
    border = (u < 0.08) | (u > 0.92) | (v < 0.08) | (v > 0.92)
    diamond = np.abs(u - 0.5) + np.abs(v - 0.5) < 0.28
    col[diamond] = (236, 220, 180)
    col[border] = (205, 170, 80)
    return col


def p_shelf(col, u, v, rr, top, front, p):
    col = p_wood(col, u, v, rr, top, front, p)
    level = np.floor(v * 4)
    fv = (v * 4) % 1
    spine = front & (fv > 0.1) & (fv < 0.8) & (u > 0.05) & (u < 0.95)
    h = _hash(np.stack([np.floor(u * 22), level], 1))
    books = np.array([(180, 40, 40), (40, 90, 170), (40, 140, 70), (220, 180, 50), (120, 60, 140)], dtype=np.float64)
    col[spine] = books[(h[spine] * 5).astype(np.int64)]
    gap = spine & (fv > 0.8 - 0.25 * h) & (h < 0.3)
    col[gap] = (50, 34, 22)
    return col


def p_blanket(col, u, v, rr, top, front, p):
    stripe = top & ((np.abs(v - 0.55) < 0.04) | (np.abs(v - 0.7) < 0.02))
    col[stripe] = (235, 225, 190)
    col[top & (v < 0.32)] = (238, 238, 232)
    return col


def p_tub(col, u, v, rr, top, front, p):
    col[top & _box_mask(u, v, 0.08, 0.92, 0.12, 0.88)] = (175, 200, 215)
    return col


def p_mirror(col, u, v, rr, top, front, p):
    m = front & (u > 0.03) & (u < 0.97) & (v > 0.03) & (v < 0.97)
    col[m] = np.stack([170 + 50 * v[m], 200 + 40 * v[m], 220 + 30 * v[m]], 1)
    col[front & ~m] = (90, 90, 96)
    return col


def p_ribs(col, u, v, rr, top, front, p):
    side = ~top
    col[side] *= (0.8 + 0.2 * (np.sin(u[side] * 2 * np.pi * 14) > 0))[:, None]
    col[top & (rr < 0.85)] = (28, 28, 28)
    return col


def p_clock(col, u, v, rr, top, front, p):
    face = front & ((u - 0.5) ** 2 + ((v - 0.5) * 0.7) ** 2 < 0.09)
    col[face] = (250, 250, 245)
    hands = face & (((np.abs(u - 0.5) < 0.03) & (v > 0.5) & (v < 0.82)) | ((np.abs(v - 0.5) < 0.05) & (u > 0.5) & (u < 0.72)))
    col[hands] = (20, 20, 20)
    return col


def p_book(col, u, v, rr, top, front, p):
    col[~top] = (240, 234, 215)
    col[top & (np.abs(v - 0.18) < 0.05)] = (230, 190, 60)
    col[top & (u < 0.08)] = (20, 35, 100)
    return col


def p_ring(col, u, v, rr, top, front, p):
    inner = top & (rr < 0.8)
    col[inner] = col[inner] * 0.55 + 20
    col[top & (rr >= 0.8)] = np.minimum(col[top & (rr >= 0.8)] * 1.4 + 40, 255)
    return col


def p_phone(col, u, v, rr, top, front, p):
    scr = top & _box_mask(u, v, 0.1, 0.9, 0.07, 0.93)
    col[scr] = np.stack([30 + 60 * u[scr], 140 + 60 * v[scr], np.full(scr.sum(), 235.0)], 1)
    return col


def p_slats(col, u, v, rr, top, front, p):
    gap = front & (np.sin(u * 2 * np.pi * 4) < -0.3) & (v > 0.1) & (v < 0.8)
    col[gap] *= 0.45
    return col


def p_coffee(col, u, v, rr, top, front, p):
    col[front & _box_mask(u, v, 0.15, 0.85, 0.12, 0.62)] = (12, 12, 12)
    col[front & (v < 0.1)] = (190, 190, 195)
    col[front & ((u - 0.78) ** 2 + (v - 0.82) ** 2 < 0.006)] = (250, 40, 40)
    col[front & _box_mask(u, v, 0.38, 0.62, 0.12, 0.32)] = (240, 240, 240)
    return col


def p_fridge(col, u, v, rr, top, front, p):
    col[front & (np.abs(v - 0.64) < 0.006)] = (90, 90, 96)
    handle = front & (np.abs(u - 0.88) < 0.015) & (((v > 0.68) & (v < 0.86)) | ((v > 0.3) & (v < 0.58)))
    col[handle] = (60, 60, 66)
    return col


def p_screen(col, u, v, rr, top, front, p):
    scr = front & _box_mask(u, v, 0.05, 0.95, 0.06, 0.94)
    col[scr] = np.stack([30 + 40 * v[scr], 90 + 80 * v[scr], np.full(scr.sum(), 220.0)], 1)
    return col


def p_switch(col, u, v, rr, top, front, p):
    col[front & _box_mask(u, v, 0.35, 0.65, 0.32, 0.68)] = (60, 60, 60)
    return col


def p_microwave(col, u, v, rr, top, front, p):
    win = front & _box_mask(u, v, 0.06, 0.66, 0.15, 0.85)
    col[win] = (35, 50, 45)
    col[win & (np.abs(u - v + 0.1) < 0.04)] = (80, 100, 95)
    keys = front & _box_mask(u, v, 0.74, 0.94, 0.2, 0.8) & (np.abs(((u - 0.74) * 15) % 1 - 0.5) < 0.3) & (np.abs((v * 10) % 1 - 0.5) < 0.3)
    col[keys] = (190, 230, 190)
    col[~front & ~top] = (180, 182, 188)
    return col


def p_rim(col, u, v, rr, top, front, p):
    col[top & (rr > 0.76) & (rr < 0.9)] = (50, 90, 210)
    return col


def p_pot(col, u, v, rr, top, front, p):
    col[top] = (95, 98, 105)
    col[top & (rr < 0.16)] = (20, 20, 20)
    col[~top & (v > 0.84)] *= 0.7
    return col


def p_buttons(col, u, v, rr, top, front, p):
    palette = np.array([(230, 40, 40), (40, 200, 60), (60, 120, 240), (230, 230, 230)], dtype=np.float64)
    k = np.floor(v * 6)
    dot = top & (np.abs((u * 2) % 1 - 0.5) < 0.3) & (np.abs((v * 6) % 1 - 0.5) < 0.25) & (k >= 1) & (k <= 4)
    col[dot] = palette[(k[dot] - 1).astype(np.int64) % 4]
    return col


def p_basin(col, u, v, rr, top, front, p):
    inner = top & _box_mask(u, v, 0.1, 0.9, 0.12, 0.88)
    col[inner] = (120, 128, 138)
    col[inner & ((u - 0.5) ** 2 + (v - 0.5) ** 2 < 0.004)] = (20, 20, 20)
    return col


def p_burner(col, u, v, rr, top, front, p):
    ring = top & (((rr > 0.3) & (rr < 0.42)) | ((rr > 0.62) & (rr < 0.74)))
    col[ring] = (215, 70, 25)
    col[top & (rr > 0.9)] = (110, 110, 110)
    return col


def p_tv(col, u, v, rr, top, front, p):
    scr = front & _box_mask(u, v, 0.04, 0.96, 0.06, 0.94)
    hill = v < 0.42 + 0.08 * np.sin(7 * u)
    sky = np.stack([90 + 90 * v, 150 + 70 * v, np.full(len(v), 245.0)], 1)
    pic = np.where(hill[:, None], np.array([50.0, 165.0, 70.0]), sky)
    sun = (u - 0.72) ** 2 + ((v - 0.72) * 0.6) ** 2 < 0.008
    pic[sun] = (255, 220, 60)
    col[scr] = pic[scr]
    return col


def p_slots(col, u, v, rr, top, front, p):
    slot = top & (_box_mask(u, v, 0.15, 0.85, 0.25, 0.4) | _box_mask(u, v, 0.15, 0.85, 0.6, 0.75))
    col[slot] = (15, 15, 15)
    col[~top & (v > 0.55) & (v < 0.62)] = (210, 210, 215)
    return col


PATTERNS = {name.removeprefix("p_"): fn for name, fn in globals().items() if name.startswith("p_")}


def resize_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """uint8 ``(N, S, S, 3)`` -> uint8 ``(N, size, size, 3)`` with the encoders' bicubic antialias resize.

    The same resampling as :class:`akgvp.encoders.base.ImageTrunk`, rounded to uint8: frames
    rendered at the profile's ``image_size`` and stored at its ``frame_size`` (navigation scenes)
    or at a corpus size (:mod:`akgvp.pretrain.corpus`) go through this one function.
    """
    if frames.shape[1] == size:
        return frames
    import torch
    import torch.nn.functional as F

    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0
    x = F.interpolate(x, size=(size, size), mode="bicubic", antialias=True, align_corners=False).clamp(0, 1)
    return (x * 255.0).round().to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy()
