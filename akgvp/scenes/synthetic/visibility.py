"""Which objects each state sees: distance, field of view and line of sight.

An object is visible from a state iff at least one of its sample points (face centres and
quarter points of its boxes' top and side faces; rim and top points of its cylinders) is

* within :data:`~akgvp.constants.VISIBILITY_DISTANCE` (1.5 m) of the agent, measured like
  AI2-THOR's capsule: from the agent's vertical axis segment (floor up to the eye, 1.5 m) to the
  point, i.e. the horizontal distance for points below the eye, the 3-D distance to the eye above;
* inside the camera's frustum (horizontal and vertical FOV 90 deg, pitched down by the horizon);
* not occluded: the segment from the eye to the point crosses no wall and enters no primitive
  (furniture or another object, or the object itself from its far side) before the point.

The renderer draws exactly these walls and primitives, so a visible object shows in the frame.
"""

from __future__ import annotations

import numpy as np

from ...constants import HORIZONS, ROTATIONS, VISIBILITY_DISTANCE
from .geometry import EYE_HEIGHT, Geometry, prim_hits, wall_hits

_FR = ((0.5, 0.5), (0.25, 0.25), (0.25, 0.75), (0.75, 0.25), (0.75, 0.75))
_BLOCK_T = 1.0 - 1e-4


def sample_points(geom: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """Sample points ``(Q, 3)`` on the goal objects' surfaces and their object index ``(Q,)``."""
    pts, owner = [], []
    for i in np.flatnonzero(geom.owner >= 0):
        if i < geom.n_boxes:
            p = _box_points(geom.boxes[i])
        else:
            p = _cyl_points(geom.cylinders[i - geom.n_boxes])
        pts.append(p)
        owner.append(np.full(len(p), geom.owner[i]))
    if not pts:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    return np.concatenate(pts), np.concatenate(owner).astype(np.int64)


def _box_points(b: np.ndarray) -> np.ndarray:
    x0, y0, z0, x1, y1, z1 = b
    out = []
    for fu, fv in _FR:
        xu, zv = x0 + fu * (x1 - x0), z0 + fv * (z1 - z0)
        yv = y0 + fv * (y1 - y0)
        out += [(xu, y1, zv), (x0, yv, z0 + fu * (z1 - z0)), (x1, yv, z0 + fu * (z1 - z0)),
                (xu, yv, z0), (xu, yv, z1)]
    return np.array(out, dtype=np.float64)


def _cyl_points(c: np.ndarray) -> np.ndarray:
    cx, cz, r, y0, y1 = c
    ang = np.deg2rad(np.arange(0, 360, 45))
    side = np.stack([cx + r * np.sin(ang), np.full(8, (y0 + y1) / 2), cz + r * np.cos(ang)], 1)
    top = np.array([(cx, y1, cz)] + [(cx + 0.6 * r * np.sin(a), y1, cz + 0.6 * r * np.cos(a)) for a in ang[::2]])
    return np.concatenate([side, top])


def camera_basis(rotation: float, horizon: float) -> np.ndarray:
    """Rows ``(right, up, forward)`` ``(3, 3)`` of the camera at a heading and horizon (deg)."""
    psi, th = np.deg2rad(rotation), np.deg2rad(horizon)
    fh = np.array([np.sin(psi), 0.0, np.cos(psi)])
    right = np.array([np.cos(psi), 0.0, -np.sin(psi)])
    fwd = np.cos(th) * fh + np.array([0.0, -np.sin(th), 0.0])
    up = np.sin(th) * fh + np.array([0.0, np.cos(th), 0.0])
    return np.stack([right, up, fwd])


def agent_distance(xz: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``(Q,)`` capsule distance from the agent at ``xz`` (floor to eye) to points ``(Q, 3)``."""
    dh = np.hypot(pts[:, 0] - xz[0], pts[:, 2] - xz[1])
    above = np.maximum(pts[:, 1] - EYE_HEIGHT, 0.0)
    return np.hypot(dh, above)


def point_visibility(geom: Geometry, xz: np.ndarray, pts: np.ndarray, fov: float = 90.0) -> np.ndarray:
    """``(16, Q)`` bool: point q is visible from view v (contract order) at position ``xz``."""
    eye = np.array([xz[0], EYE_HEIGHT, xz[1]])
    seg = pts - eye
    ok = agent_distance(xz, pts) <= VISIBILITY_DISTANCE
    if ok.any():
        idx = np.flatnonzero(ok)
        t, _ = prim_hits(geom, eye, seg[idx])
        blocked = (t < _BLOCK_T).any(1)
        tw = wall_hits(eye[[0, 2]], seg[idx][:, [0, 2]], geom.walls)
        blocked |= (tw < _BLOCK_T).any(1)
        ok[idx[blocked]] = False
    tan = np.tan(np.deg2rad(fov / 2))
    out = np.zeros((len(ROTATIONS) * len(HORIZONS), len(pts)), dtype=bool)
    for r, rot in enumerate(ROTATIONS):
        for h, hor in enumerate(HORIZONS):
            c = seg @ camera_basis(rot, hor).T
            f = c[:, 2]
            out[r * len(HORIZONS) + h] = ok & (f > 1e-6) & (np.abs(c[:, 0]) <= f * tan) & (np.abs(c[:, 1]) <= f * tan)
    return out


def visible_objects(geom: Geometry, xz: np.ndarray, n_objects: int, pts=None, owner=None) -> np.ndarray:
    """``(16, n_objects)`` bool: object o is visible from view v at position ``xz``."""
    if pts is None:
        pts, owner = sample_points(geom)
    pv = point_visibility(geom, xz, pts)
    out = np.zeros((pv.shape[0], n_objects), dtype=bool)
    for v in range(pv.shape[0]):
        out[v, owner[pv[v]]] = True
    return out
