"""Hand-made scenes for tests that must not depend on the synthetic generator."""

from __future__ import annotations

import numpy as np

from akgvp.constants import CATEGORY_INDEX, N_ACTIONS  # noqa: F401
from akgvp.scenes.contract import Scene, SceneObject
from akgvp.scenes.grid import build_transitions, shortest_distances


def toy_scene(name: str = "FloorPlan1", width: int = 3, depth: int = 2, grid: float = 0.5,
              image: int = 8) -> Scene:
    """A ``width x depth`` empty grid with a Fridge at the +x end; visible from the last column
    when facing +x (rotation 90) at either horizon, and a Sink seen from (0,0) facing -z."""
    xs, zs = np.meshgrid(np.arange(width) * grid, np.arange(depth) * grid, indexing="ij")
    positions = np.stack([xs.ravel(), zs.ravel()], 1).astype(np.float32)
    transitions = build_transitions(positions, grid)
    n = len(transitions)
    objects = [
        SceneObject("Fridge|9|0|0", "Fridge", (width * grid, 0.9, 0.0), (0.6, 1.8, 0.6)),
        SceneObject("Sink|0|0.9|-0.5", "Sink", (0.0, 0.9, -0.5), (0.5, 0.3, 0.4)),
    ]
    vis: list[list[int]] = [[] for _ in range(n)]
    for s in range(n):
        p, r = s // 16, (s // 2) % 8
        x, z = positions[p]
        if abs(x - (width - 1) * grid) < 1e-6 and r == 2:
            vis[s].append(0)
        if x == 0 and z == 0 and r == 4:
            vis[s].append(1)
    indptr = np.concatenate([[0], np.cumsum([len(v) for v in vis])]).astype(np.int64)
    flat = np.array([o for v in vis for o in v], dtype=np.int32)
    mask = np.zeros((n, 22), dtype=bool)
    for s, v in enumerate(vis):
        for o in v:
            mask[s, CATEGORY_INDEX[objects[o].category]] = True
    rng = np.random.default_rng(0)
    return Scene(
        name=name, room_type="kitchen", grid_size=grid, source="toy", objects=objects,
        positions=positions, transitions=transitions, visible_indptr=indptr, visible_objects=flat,
        distances=shortest_distances(transitions, mask),
        frames=rng.integers(0, 255, (n, image, image, 3), dtype=np.uint8),
    )
