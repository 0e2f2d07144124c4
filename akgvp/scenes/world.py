"""A world = an ordered set of loaded scenes with one global state index.

Global state ``g`` of scene ``i`` and local state ``s`` is ``offsets[i] + s``. The concatenated
tables are what the vectorized environment steps on: a step is a handful of array lookups.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from ..constants import ROOM_TYPES
from ..errors import InputError
from .contract import META_FILE, Scene, load_scene

_CACHE: dict[tuple[str, str], Scene] = {}


def open_scene(path: str | Path) -> Scene:
    """Load a scene once per process (cached by path and digest of the header)."""
    from .contract import scene_digest

    path = Path(path).resolve()
    key = (str(path), scene_digest(path))
    if key not in _CACHE:
        _CACHE[key] = load_scene(path)
    return _CACHE[key]


@dataclass
class World:
    """Scenes with global offsets and concatenated lookup tables."""

    scenes: list[Scene]

    @classmethod
    def open(cls, scenes_dir: str | Path, names: list[str]) -> World:
        """Open the named scenes under ``scenes_dir`` (each a scene folder)."""
        scenes_dir = Path(scenes_dir)
        missing = [n for n in names if not (scenes_dir / n).is_dir()]
        if missing:
            raise InputError(scenes_dir, "scenes", f"scene folders {missing} (run `akgvp scenes build`)", "missing")
        scenes = [open_scene(scenes_dir / n) for n in names]
        for n, s in zip(names, scenes, strict=True):
            if s.name != n:  # a renamed folder: everything downstream keys scenes by name
                raise InputError(s.path / META_FILE, "name", f"{n!r}, the name of its folder (rename the folder back, or "
                                 "re-import the scene under its new name)", s.name)
        return cls(scenes)

    @cached_property
    def names(self) -> list[str]:
        return [s.name for s in self.scenes]

    @cached_property
    def offsets(self) -> np.ndarray:
        """``(S+1,)`` int64 start of each scene in the global state index."""
        return np.concatenate([[0], np.cumsum([s.n_states for s in self.scenes])]).astype(np.int64)

    @property
    def n_states(self) -> int:
        return int(self.offsets[-1])

    @cached_property
    def scene_of_state(self) -> np.ndarray:
        """``(G,)`` int64 scene index of each global state."""
        return np.repeat(np.arange(len(self.scenes)), np.diff(self.offsets))

    @cached_property
    def room_type_index(self) -> np.ndarray:
        """``(S,)`` int64 index into ROOM_TYPES of each scene."""
        return np.array([ROOM_TYPES.index(s.room_type) for s in self.scenes], dtype=np.int64)

    @cached_property
    def transitions(self) -> np.ndarray:
        """``(G, 5)`` int64 global next state per moving action."""
        return np.concatenate([np.asarray(s.transitions, dtype=np.int64) + o for s, o in zip(self.scenes, self.offsets[:-1], strict=True)])

    @cached_property
    def category_visible(self) -> np.ndarray:
        """``(G, 22)`` bool."""
        return np.concatenate([s.category_visible for s in self.scenes])

    @cached_property
    def distances(self) -> np.ndarray:
        """``(G, 22)`` int16 fewest moves to a state seeing the category (-1: none)."""
        return np.concatenate([np.asarray(s.distances) for s in self.scenes])

    @cached_property
    def nearest_instance_distance(self) -> np.ndarray:
        """``(G, 22)`` float32 xz metres to the nearest instance (inf: absent)."""
        return np.concatenate([s.nearest_instance_distance for s in self.scenes])

    @cached_property
    def categories_present(self) -> np.ndarray:
        """``(S, 22)`` bool."""
        return np.stack([s.categories_present for s in self.scenes])

    def local(self, g: int) -> tuple[int, int]:
        """``(scene index, local state)`` of global state ``g``."""
        i = int(self.scene_of_state[g])
        return i, int(g - self.offsets[i])
