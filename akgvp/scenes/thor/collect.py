"""Collect scenes of the contract from AI2-THOR: every reachable position x heading x horizon.

The collector never steps MoveAhead in Unity: it teleports (``TeleportFull``) to each of the 16
views of every position from ``GetReachablePositions``, records the frame and the visible objects
(``visibilityDistance`` of the settings, 1.5 m by default), and derives the transitions with the
same movement rules as the synthetic world (:func:`akgvp.scenes.grid.build_transitions`) and the
distances with :func:`akgvp.scenes.grid.shortest_distances`. Each scene is written atomically, so
a rerun skips the scenes already collected (resumable per scene).

The controller is injectable (anything with ``reset(scene=...)``, ``step(action=..., **kw)`` and
``stop()`` returning ``ai2thor.server.Event``); the default starts the real Unity build.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Protocol

import numpy as np

from ...constants import CATEGORIES, CATEGORY_INDEX, HORIZONS, ROTATIONS, room_type_of, scene_number
from ...errors import InputError
from ...progress import track
from ..contract import META_FILE, Scene, SceneObject, write_scene
from ..grid import build_transitions, grid_cells, shortest_distances
from .settings import ThorSettings


class ThorController(Protocol):
    """What the collector needs of ``ai2thor.controller.Controller``."""

    def reset(self, scene: str, **kw): ...

    def step(self, action: str, **kw): ...

    def stop(self) -> None: ...


ControllerFactory = Callable[[ThorSettings], ThorController]


def _startup_hint(settings: ThorSettings) -> str:
    """What is probably missing when the Unity build does not start."""
    hints = []
    releases = Path.home() / ".ai2thor" / "releases"
    if settings.local_executable_path is None and not (releases.is_dir() and any(releases.iterdir())):
        hints.append(
            f"the Unity build (downloaded on first start into {releases}, needs internet; offline, "
            "copy a build there or pass --local-executable-path)"
        )
    if settings.platform == "Linux64" and not (settings.x_display or os.environ.get("DISPLAY")):
        hints.append("an X server with GLX for Linux64 (set DISPLAY / --x-display, or --platform CloudRendering)")
    if settings.platform == "CloudRendering":
        hints.append("Vulkan and a GPU driver for CloudRendering (headless rendering)")
    return "a runnable AI2-THOR build: " + ("; ".join(hints) or "see the error")


def make_controller(settings: ThorSettings) -> ThorController:
    """Start the real ``ai2thor.controller.Controller``; a start-up failure is an InputError."""
    exe = settings.local_executable_path
    if exe is not None and not Path(exe).is_file():
        raise InputError(exe, "local_executable_path", "an AI2-THOR Unity build executable on disk", "missing")
    try:
        from ai2thor.controller import Controller

        return Controller(**settings.controller_kwargs())
    except Exception as e:  # noqa: BLE001 - every start-up failure becomes one clear message
        got = f"{type(e).__name__}: {e}".replace("\n", " ")
        raise InputError(None, "AI2-THOR controller", _startup_hint(settings), got) from None


def _reachable(controller: ThorController, name: str, grid_size: float) -> np.ndarray:
    """``(P, 3)`` float64 reachable (x, y, z), one per grid cell (the first), sorted by (x, z).

    Coordinates are kept as AI2-THOR reports them (teleports go there); the grid cell of each
    point (``rint(x / grid)``) only deduplicates and, later, finds the MoveAhead neighbours.
    """
    event = controller.step(action="GetReachablePositions")
    points = event.metadata.get("actionReturn") or []
    if not event.metadata.get("lastActionSuccess") or not points:
        raise InputError(None, f"{name}: GetReachablePositions", "a non-empty list of positions",
                         event.metadata.get("errorMessage"))
    xyz = np.array([[p["x"], p["y"], p["z"]] for p in points], dtype=np.float64)
    cells = grid_cells(xyz[:, [0, 2]], grid_size)
    _, first = np.unique(cells, axis=0, return_index=True)
    xyz = xyz[np.sort(first)]
    return xyz[np.lexsort((xyz[:, 2], xyz[:, 0]))]


def _scene_objects(metadata: dict) -> tuple[list[SceneObject], dict[str, int]]:
    """Objects of the 22 goal categories in an event's metadata, and id -> index."""
    objects = []
    for o in metadata["objects"]:
        if o["objectType"] not in CATEGORY_INDEX:
            continue
        p = o["position"]
        size = (o.get("axisAlignedBoundingBox") or {}).get("size") or {"x": 0.0, "y": 0.0, "z": 0.0}
        objects.append(SceneObject(o["objectId"], o["objectType"], (p["x"], p["y"], p["z"]),
                                   (size["x"], size["y"], size["z"])))
    return objects, {o.id: i for i, o in enumerate(objects)}


def _pose_ok(metadata: dict, x: float, z: float, rotation: int, horizon: int) -> bool:
    agent = metadata["agent"]
    return (metadata["lastActionSuccess"] and abs(agent["position"]["x"] - x) < 1e-2
            and abs(agent["position"]["z"] - z) < 1e-2
            and round(agent["rotation"]["y"]) % 360 == rotation and round(agent["cameraHorizon"]) == horizon)


def _views(controller: ThorController, xyz: np.ndarray, ids: dict[str, int], shape: tuple[int, int]):
    """The 16 views of one position: list of (frame (H, W, 3) uint8, visible object indices); None if any fails."""
    x, y, z = map(float, xyz)
    out = []
    for r in ROTATIONS:
        for h in HORIZONS:
            ev = controller.step(action="TeleportFull", position={"x": x, "y": y, "z": z},
                                 rotation={"x": 0.0, "y": float(r), "z": 0.0}, horizon=float(h), standing=True)
            if not _pose_ok(ev.metadata, x, z, r, h):
                return None
            frame = np.asarray(ev.frame, dtype=np.uint8)[..., :3]
            if frame.shape[:2] != shape:
                raise InputError(None, "event.frame", f"frames of {shape[0]}x{shape[1]} pixels", frame.shape)
            seen = sorted(ids[o["objectId"]] for o in ev.metadata["objects"] if o["visible"] and o["objectId"] in ids)
            out.append((frame, seen))
    return out


def collect_scene(controller: ThorController, name: str, settings: ThorSettings, progress: bool = True) -> Scene:
    """Collect one FloorPlan into a :class:`Scene` (frames (N, H, W, 3), N = 16 P)."""
    event = controller.reset(scene=name)
    objects, ids = _scene_objects(event.metadata)
    xyz = _reachable(controller, name, settings.grid_size)
    shape = (settings.height, settings.width)
    frames = np.zeros((len(xyz) * 16, *shape, 3), dtype=np.uint8)
    visible: list[list[int]] = []
    kept, dropped = [], []
    for p in track(range(len(xyz)), name, unit="pos", enabled=progress):
        views = _views(controller, xyz[p], ids, shape)
        if views is None:
            dropped.append([float(xyz[p, 0]), float(xyz[p, 2])])
            continue
        for v, (frame, seen) in enumerate(views):
            frames[len(kept) * 16 + v] = frame
            visible.append(seen)
        kept.append(p)
    if not kept:
        raise InputError(None, f"{name}: TeleportFull", "at least one position where all 16 views succeed", "none")
    extra = {"thor": {"settings": settings.model_dump(), "dropped_positions": dropped}}
    return _assemble(name, settings, objects, xyz[kept], frames[: len(kept) * 16], visible, extra)


def _assemble(name, settings, objects, xyz, frames, visible, extra) -> Scene:
    positions = xyz[:, [0, 2]].astype(np.float32)
    transitions = build_transitions(positions, settings.grid_size)
    indptr = np.concatenate([[0], np.cumsum([len(v) for v in visible])]).astype(np.int64)
    flat = np.array([o for v in visible for o in v], dtype=np.int32)
    mask = np.zeros((len(transitions), len(CATEGORIES)), dtype=bool)
    rows = np.repeat(np.arange(len(visible)), np.diff(indptr))
    mask[rows, [CATEGORY_INDEX[objects[o].category] for o in flat]] = True
    return Scene(
        name=name, room_type=room_type_of(name), grid_size=settings.grid_size, source="thor",
        objects=objects, positions=positions, transitions=transitions, visible_indptr=indptr,
        visible_objects=flat, distances=shortest_distances(transitions, mask), frames=frames,
        fov=settings.fov, extra=extra,
    )


def _check_name(name: str) -> None:
    try:
        ok = 1 <= scene_number(name) <= 30
    except ValueError:
        ok = False
    if not ok:
        raise InputError(None, "scenes", "iTHOR names FloorPlan1-30, 201-230, 301-330 or 401-430", name)


def _already_collected(dest: Path, settings: ThorSettings, force: bool) -> bool:
    """True if ``dest`` holds a scene collected with the same settings (then it is skipped)."""
    meta_file = dest / META_FILE
    if force or not meta_file.is_file():
        return False
    old = (json.loads(meta_file.read_text()).get("extra") or {}).get("thor", {}).get("settings")
    if old != settings.model_dump():
        raise InputError(meta_file, "extra.thor.settings", "the settings of this run (pass --force to recollect)", old)
    return True


def collect(settings: ThorSettings, scenes: Iterable[str], scenes_dir: str | Path,
            controller: ThorController | ControllerFactory = make_controller,
            force: bool = False, progress: bool = True) -> list[Path]:
    """Collect ``scenes`` into ``scenes_dir/<name>``; skip those already there. Returns the folders.

    ``controller`` is a controller or a factory ``settings -> controller`` (started lazily, only
    if some scene is left to collect, and stopped at the end).
    """
    scenes_dir = Path(scenes_dir)
    todo = [n for n in scenes if not _already_collected(scenes_dir / n, settings, force)]
    for name in todo:
        _check_name(name)  # an unknown name fails before Unity starts
    if todo:
        ctrl = controller(settings) if callable(controller) and not hasattr(controller, "step") else controller
        try:
            for name in todo:
                write_scene(scenes_dir / name, collect_scene(ctrl, name, settings, progress))
        finally:
            ctrl.stop()
    return [scenes_dir / n for n in scenes]
