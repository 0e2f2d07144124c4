"""Build synthetic scenes of the contract: layout -> grid -> visibility -> distances -> frames.

Deterministic from ``(seed, scene name)`` (:func:`akgvp.seeding.rng`); a layout that leaves the
agent fewer than a handful of reachable positions, or fewer than 4 goal categories visible from
reachable states, is redrawn with the next attempt key.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ...constants import CATEGORIES, CATEGORY_INDEX, VIEWS_PER_POSITION, room_type_of
from ...profiles import Profile
from ...seeding import rng
from ..contract import META_FILE, Scene, SceneObject
from ..grid import HEADING_STEPS, build_transitions, shortest_distances
from .furnish import furnish
from .geometry import AGENT_RADIUS, EYE_HEIGHT, Geometry
from .render import render_position, resize_frames
from .visibility import sample_points, visible_objects

GENERATOR = "akgvp-synthetic"
GENERATOR_VERSION = 1
MIN_POSITIONS = 4
MIN_CATEGORIES = 4
MAX_ATTEMPTS = 40


def grid_positions(geom: Geometry, grid: float) -> np.ndarray:
    """``(P, 2)`` float32 grid points (multiples of ``grid``) of the largest connected free region."""
    x0, z0, x1, z1 = geom.bounds
    xs = np.arange(np.ceil(x0 / grid), np.floor(x1 / grid) + 1) * grid
    zs = np.arange(np.ceil(z0 / grid), np.floor(z1 / grid) + 1) * grid
    gx, gz = np.meshgrid(xs, zs, indexing="ij")
    pts = np.stack([gx.ravel(), gz.ravel()], 1)
    pts = pts[geom.clearance(pts) >= AGENT_RADIUS]
    if len(pts) == 0:
        return pts.astype(np.float32)
    cells = np.rint(pts / grid).astype(np.int64)
    lookup = {tuple(c): i for i, c in enumerate(cells)}
    rows, cols = [], []
    for i, c in enumerate(cells):
        for step in HEADING_STEPS:
            j = lookup.get(tuple(c + step))
            if j is not None and geom.segment_clear(pts[i], pts[j]):
                rows.append(i)
                cols.append(j)
    adj = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(pts), len(pts)))
    _, label = connected_components(adj, directed=False)
    keep = label == np.bincount(label).argmax()
    return pts[keep].astype(np.float32)


def mover(geom: Geometry, grid: float):
    """``can_move(cell_from, cell_to)`` for :func:`~akgvp.scenes.grid.build_transitions`
    (the agent's disc sweeps the straight segment without touching anything)."""
    cache: dict[tuple, bool] = {}

    def can_move(a: tuple, b: tuple) -> bool:
        key = (a, b) if a <= b else (b, a)
        if key not in cache:
            cache[key] = geom.segment_clear(np.array(a, dtype=np.float64) * grid, np.array(b, dtype=np.float64) * grid)
        return cache[key]

    return can_move


def object_id(category: str, pos: np.ndarray) -> str:
    """AI2-THOR style id ``"Category|+x.xx|+y.yy|-z.zz"``."""
    return f"{category}|" + "|".join(f"{v:+06.2f}" for v in pos)


def scene_objects(geom: Geometry, categories: list[str]) -> list[SceneObject]:
    """One :class:`SceneObject` per goal object: centre and size of its primitives' bounds."""
    fp = np.concatenate([geom.boxes, np.stack([geom.cylinders[:, 0] - geom.cylinders[:, 2], geom.cylinders[:, 3],
                                               geom.cylinders[:, 1] - geom.cylinders[:, 2], geom.cylinders[:, 0] + geom.cylinders[:, 2],
                                               geom.cylinders[:, 4], geom.cylinders[:, 1] + geom.cylinders[:, 2]], 1).reshape(-1, 6)])
    out = []
    for o, cat in enumerate(categories):
        b = fp[geom.owner == o]
        lo, hi = b[:, :3].min(0), b[:, 3:].max(0)
        c = np.round((lo + hi) / 2, 3)
        out.append(SceneObject(object_id(cat, c), cat, tuple(map(float, c)), tuple(map(float, np.round(hi - lo, 3)))))
    return out


def _visibility(geom: Geometry, positions: np.ndarray, n_objects: int) -> np.ndarray:
    """``(N, n_objects)`` bool for every state (contract order)."""
    pts, owner = sample_points(geom)
    vis = [visible_objects(geom, xz, n_objects, pts, owner) for xz in positions]
    return np.concatenate(vis) if vis else np.zeros((0, n_objects), dtype=bool)


def layout(name: str, profile: Profile, seed: int):
    """The accepted layout of ``name``: ``(geometry, categories, positions, visible, attempt, shape)``."""
    room_type = room_type_of(name)
    for attempt in range(MAX_ATTEMPTS):
        try:
            b = furnish(room_type, rng(seed, "synthetic", name, attempt), profile.room_scale)
        except ValueError:
            continue
        geom = b.geometry()
        positions = grid_positions(geom, profile.grid_size)
        if len(positions) < MIN_POSITIONS:
            continue
        vis = _visibility(geom, positions, len(b.objects))
        seen = {b.objects[o] for o in np.flatnonzero(vis.any(0))}
        if len(seen) >= MIN_CATEGORIES:
            return geom, list(b.objects), positions, vis, attempt, b.shape
    raise RuntimeError(f"{name}: no acceptable layout in {MAX_ATTEMPTS} attempts (seed {seed})")


def params(profile: Profile) -> dict:
    out = {"grid_size": profile.grid_size, "image_size": profile.image_size, "room_scale": profile.room_scale}
    if profile.stored_frame_size != profile.image_size:
        out["frame_size"] = profile.stored_frame_size
    return out


def generate_scene(name: str, profile: Profile, seed: int = 0) -> Scene:
    """The complete synthetic scene ``name`` at ``profile``'s scale."""
    geom, cats, positions, vis, attempt, shape = layout(name, profile, seed)
    transitions = build_transitions(positions, profile.grid_size, mover(geom, profile.grid_size))
    n = len(transitions)
    rows, objs = np.nonzero(vis)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))]).astype(np.int64)
    cat_idx = np.array([CATEGORY_INDEX[c] for c in cats])
    mask = np.zeros((n, len(CATEGORIES)), dtype=bool)
    mask[rows, cat_idx[objs]] = True
    size = profile.stored_frame_size
    frames = np.empty((n, size, size, 3), dtype=np.uint8)
    for p, xz in enumerate(positions):
        views = render_position(geom, xz, profile.image_size)
        frames[p * VIEWS_PER_POSITION : (p + 1) * VIEWS_PER_POSITION] = resize_frames(views, size)
    extra = {
        "generator": GENERATOR, "generator_version": GENERATOR_VERSION, "seed": seed, "profile": profile.name,
        "params": params(profile), "attempt": attempt, "shape": shape, "eye_height": EYE_HEIGHT,
        "agent_radius": AGENT_RADIUS, "geometry": geom.to_json(),
        "visibility": "sample point within 1.5 m of the agent's floor-to-eye axis, in the 90 deg frustum, unoccluded",
        "moves": "MoveAhead succeeds iff the agent disc (r 0.2 m) sweeps the straight segment (also diagonals) clear",
    }
    return Scene(
        name=name, room_type=room_type_of(name), grid_size=profile.grid_size, source="synthetic",
        objects=scene_objects(geom, cats), positions=positions, transitions=transitions,
        visible_indptr=indptr, visible_objects=objs.astype(np.int32), distances=shortest_distances(transitions, mask),
        frames=frames, fov=90.0, seed=seed, extra=extra,
    )


def is_current(path: Path, profile: Profile, seed: int) -> bool:
    """A scene folder at ``path`` was written by this generator version with this seed and scale."""
    try:
        meta = json.loads((Path(path) / META_FILE).read_text())
    except (OSError, ValueError):
        return False
    extra = meta.get("extra") or {}
    if not all((Path(path) / f"{a}.npy").is_file() for a in meta.get("arrays", {})):
        return False
    return (extra.get("generator") == GENERATOR and extra.get("generator_version") == GENERATOR_VERSION
            and extra.get("seed") == seed and extra.get("params") == params(profile))


def _build_one(name: str, profile_name: str, root: str | None, seed: int, force: bool) -> tuple[str, str, int]:
    """Build (or skip) one scene; ``(name, "built" | "skipped", n_states)``. Runs in a worker."""
    from ...paths import world_paths
    from ...profiles import get_profile
    from ..contract import write_scene

    profile = get_profile(profile_name)
    path = world_paths("synthetic", profile_name, root).scene(name)
    if not force and is_current(path, profile, seed):
        meta = json.loads((path / META_FILE).read_text())
        return name, "skipped", int(meta["arrays"]["transitions"]["shape"][0])
    scene = generate_scene(name, profile, seed)
    write_scene(path, scene)
    return name, "built", scene.n_states


def build_world(profile_name: str, root: str | Path | None = None, seed: int = 0, names: list[str] | None = None,
                workers: int = 1, force: bool = False, progress: bool = True) -> list[tuple[str, str, int]]:
    """Write every scene of the profile (or ``names``); already current scenes are skipped.

    Returns ``(name, "built" | "skipped", n_states)`` per scene in order. ``workers > 1`` uses a
    process pool.
    """
    from ...profiles import get_profile
    from ...progress import step_bar

    names = list(names) if names else get_profile(profile_name).all_scenes()
    root = None if root is None else str(root)
    bar = step_bar(len(names), 0, f"scenes ({profile_name})", unit="scene") if progress else None
    results: dict[str, tuple[str, str, int]] = {}
    if workers <= 1 or len(names) == 1:
        for n in names:
            results[n] = _build_one(n, profile_name, root, seed, force)
            if bar is not None:
                bar.update(1)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            futs = [pool.submit(_build_one, n, profile_name, root, seed, force) for n in names]
            for fut in as_completed(futs):
                r = fut.result()
                results[r[0]] = r
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    return [results[n] for n in names]
