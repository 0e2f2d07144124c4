"""Small scenes with objects and a simple line-of-sight rule, for the knowledge-graph tests (helpers, no tests)."""

from __future__ import annotations

import numpy as np

from akgvp.constants import CATEGORY_INDEX, ROTATIONS
from akgvp.scenes.contract import Scene, SceneObject
from akgvp.scenes.grid import build_transitions, shortest_distances


def scene_from_visibility(positions, visible: list[list[int]], objects: list[SceneObject], *,
                          name: str = "FloorPlan1", room_type: str = "kitchen", grid: float = 0.5) -> Scene:
    """A scene whose state s sees the objects ``visible[s]`` (N = 16 P lists)."""
    positions = np.asarray(positions, dtype=np.float32)
    transitions = build_transitions(positions, grid)
    n = len(transitions)
    assert len(visible) == n
    indptr = np.concatenate([[0], np.cumsum([len(v) for v in visible])]).astype(np.int64)
    flat = np.array([o for v in visible for o in v], dtype=np.int32)
    mask = np.zeros((n, 22), dtype=bool)
    for s, v in enumerate(visible):
        for o in v:
            mask[s, CATEGORY_INDEX[objects[o].category]] = True
    return Scene(
        name=name, room_type=room_type, grid_size=grid, source="test", objects=objects,
        positions=positions, transitions=transitions, visible_indptr=indptr, visible_objects=flat,
        distances=shortest_distances(transitions, mask),
        frames=np.zeros((n, 4, 4, 3), dtype=np.uint8),
    )


def grid_scene(name: str, room_type: str, width: int, depth: int, objects: list[tuple[str, float, float]],
               grid: float = 0.5) -> Scene:
    """A ``width x depth`` grid; an object is seen from a state within 1.5 m whose heading is
    within 45 deg of the direction to it (any horizon)."""
    xs, zs = np.meshgrid(np.arange(width) * grid, np.arange(depth) * grid, indexing="ij")
    positions = np.stack([xs.ravel(), zs.ravel()], 1)
    objs = [SceneObject(f"{c}|{x}|{z}", c, (x, 0.9, z), (0.4, 0.4, 0.4)) for c, x, z in objects]
    visible = []
    for p, (x, z) in enumerate(positions):
        for r in ROTATIONS:
            head = np.array([np.sin(np.deg2rad(r)), np.cos(np.deg2rad(r))])
            seen = []
            for i, (_, ox, oz) in enumerate(objects):
                d = np.array([ox - x, oz - z])
                dist = np.hypot(*d)
                if dist <= 1.5 and (dist < 1e-6 or d @ head / dist >= np.cos(np.pi / 4) - 1e-9):
                    seen.append(i)
            visible += [seen, seen]  # both horizons
        assert len(visible) == 16 * (p + 1)
    return scene_from_visibility(positions, visible, objs, name=name, room_type=room_type, grid=grid)


#: Objects of each room type at the two ends of a 6 x 3 room (x in 0..2.5 m, z in 0..1 m).
ROOM_OBJECTS: dict[str, list[tuple[str, float, float]]] = {
    "kitchen": [("Sink", -0.5, 0.5), ("Toaster", -0.5, 0.0), ("Fridge", 3.0, 0.5), ("Microwave", 3.0, 1.0)],
    "living_room": [("Television", -0.5, 0.5), ("RemoteControl", -0.5, 1.0), ("FloorLamp", 3.0, 0.5), ("Chair", 3.0, 0.0)],
    "bedroom": [("AlarmClock", -0.5, 0.5), ("CellPhone", -0.5, 0.0), ("Laptop", 3.0, 0.5), ("Book", 3.0, 1.0)],
    "bathroom": [("Sink", -0.5, 0.5), ("LightSwitch", -0.5, 1.0), ("GarbageCan", 3.0, 0.5), ("Toaster", 3.0, 0.0)],
}
