"""The scene contract: one folder per scene, validated on load, memory-mapped.

The format is written down in ``docs/scene-format.md``. Every back end (synthetic, AI2-THOR,
the public offline data) writes scenes with :func:`write_scene`; everything downstream reads them
with :func:`load_scene` and never learns where a scene came from.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..constants import (
    CATEGORIES,
    CATEGORY_INDEX,
    HORIZONS,
    ROOM_TYPES,
    ROTATIONS,
    VIEWS_PER_POSITION,
)
from ..errors import InputError
from ..io import atomic_dir, atomic_write_json, expect_path, read_json
from .grid import split_state, state_key

FORMAT = "akgvp-scene"
VERSION = 1
META_FILE = "scene.json"

#: name -> (dtype, shape template). "N" states, "P" positions, "K" visible pairs, "C" categories.
ARRAYS: dict[str, tuple[str, tuple[str, ...]]] = {
    "positions": ("float32", ("P", "2")),
    "transitions": ("int32", ("N", "5")),
    "visible_indptr": ("int64", ("N+1",)),
    "visible_objects": ("int32", ("K",)),
    "distances": ("int16", ("N", "C")),
    "frames": ("uint8", ("N", "H", "W", "3")),
}


@dataclass(frozen=True)
class SceneObject:
    """One object instance: AI2-THOR style id (``"Pan|1.25|0.90|-0.50"``), category, centre, size."""

    id: str
    category: str
    position: tuple[float, float, float]
    size: tuple[float, float, float]

    def to_json(self) -> dict:
        return {"id": self.id, "category": self.category, "position": list(self.position), "size": list(self.size)}


@dataclass
class Scene:
    """A scene of the contract. Arrays are read-only memory maps when loaded from disk.

    Shapes: ``positions (P, 2)`` metric (x, z); ``transitions (N, 5)`` next state per moving
    action, N = 16 P; ``visible_indptr (N+1,)`` / ``visible_objects (K,)`` CSR lists of the
    objects visible from each state; ``distances (N, 22)`` fewest actions to a state where each
    category is visible (-1: unreachable/absent); ``frames (N, H, W, 3)`` RGB.
    """

    name: str
    room_type: str
    grid_size: float
    source: str
    objects: list[SceneObject]
    positions: np.ndarray
    transitions: np.ndarray
    visible_indptr: np.ndarray
    visible_objects: np.ndarray
    distances: np.ndarray
    frames: np.ndarray
    fov: float = 90.0
    seed: int | None = None
    #: Back-end specific extras (geometry for the top-down map, collection settings, ...).
    extra: dict = field(default_factory=dict)
    path: Path | None = None
    digest: str = ""

    @property
    def n_states(self) -> int:
        return len(self.transitions)

    @property
    def n_positions(self) -> int:
        return len(self.positions)

    def pose(self, s: int) -> tuple[float, float, int, int]:
        """``(x, z, rotation, horizon)`` of state ``s``."""
        p, r, h = split_state(int(s))
        x, z = self.positions[p]
        return float(x), float(z), ROTATIONS[r], HORIZONS[h]

    def key(self, s: int) -> str:
        """The public key ``"x|z|rotation|horizon"`` of state ``s``."""
        return state_key(*self.pose(s))

    @cached_property
    def state_of_key(self) -> dict[str, int]:
        return {self.key(s): s for s in range(self.n_states)}

    def visible(self, s: int) -> np.ndarray:
        """Indices into :attr:`objects` of the objects visible from state ``s``."""
        return self.visible_objects[self.visible_indptr[s] : self.visible_indptr[s + 1]]

    @cached_property
    def object_categories(self) -> np.ndarray:
        """``(n_objects,)`` category index of each object."""
        return np.array([CATEGORY_INDEX[o.category] for o in self.objects], dtype=np.int64)

    @cached_property
    def category_visible(self) -> np.ndarray:
        """``(N, 22)`` bool: category c visible from state s."""
        out = np.zeros((self.n_states, len(CATEGORIES)), dtype=bool)
        counts = np.diff(self.visible_indptr)
        rows = np.repeat(np.arange(self.n_states), counts)
        out[rows, self.object_categories[np.asarray(self.visible_objects)]] = True
        return out

    @cached_property
    def categories_present(self) -> np.ndarray:
        """``(22,)`` bool: the scene holds an instance of each category."""
        out = np.zeros(len(CATEGORIES), dtype=bool)
        out[self.object_categories] = True
        return out

    @cached_property
    def state_xz(self) -> np.ndarray:
        """``(N, 2)`` metric position of every state."""
        return np.repeat(np.asarray(self.positions), VIEWS_PER_POSITION, axis=0)

    @cached_property
    def nearest_instance_distance(self) -> np.ndarray:
        """``(N, 22)`` xz distance (m) from each state to the nearest instance of each category (inf if absent)."""
        out = np.full((self.n_states, len(CATEGORIES)), np.inf, dtype=np.float32)
        xz = self.state_xz
        for obj, c in zip(self.objects, self.object_categories, strict=True):
            d = np.hypot(xz[:, 0] - obj.position[0], xz[:, 1] - obj.position[2])
            np.minimum(out[:, c], d, out=out[:, c])
        return out


def _sha256_array(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).data).hexdigest()


def write_scene(path: str | Path, scene: Scene) -> str:
    """Write ``scene`` as a scene folder at ``path`` atomically; return its digest."""
    arrays = {name: np.ascontiguousarray(getattr(scene, name), dtype=ARRAYS[name][0]) for name in ARRAYS}
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "name": scene.name,
        "room_type": scene.room_type,
        "grid_size": scene.grid_size,
        "source": scene.source,
        "seed": scene.seed,
        "camera": {"fov": scene.fov, "image_size": list(arrays["frames"].shape[1:3])},
        "categories": list(CATEGORIES),
        "objects": [o.to_json() for o in scene.objects],
        "arrays": {
            name: {"file": f"{name}.npy", "dtype": str(a.dtype), "shape": list(a.shape), "sha256": _sha256_array(a)}
            for name, a in arrays.items()
        },
        "extra": scene.extra,
    }
    with atomic_dir(path) as tmp:
        for name, a in arrays.items():
            np.save(tmp / f"{name}.npy", a)
        atomic_write_json(tmp / META_FILE, meta)
    return _digest(meta)


def _digest(meta: dict) -> str:
    return hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()[:16]


def scene_digest(path: str | Path) -> str:
    """Content digest of a scene folder (hash of its header, which holds every array's sha256)."""
    return _digest(_read_meta(Path(path)))


def _read_meta(path: Path) -> dict:
    return read_json(path / META_FILE, "a scene header file (is this a scene folder?)")


def _require(meta: dict, key: str, kind: type | tuple, file: Path):
    if key not in meta:
        raise InputError(file, key, f"a field of type {getattr(kind, '__name__', kind)}", "missing")
    if not isinstance(meta[key], kind):
        raise InputError(file, key, f"type {getattr(kind, '__name__', kind)}", meta[key])
    return meta[key]


def load_scene(path: str | Path, verify: bool = False) -> Scene:
    """Load and validate a scene folder; arrays are memory-mapped (no copy).

    Validation is cheap (headers, shapes, dtypes, index ranges, the rotation/horizon structure of
    the transition table). ``verify=True`` also checks every array's sha256 (reads all bytes).
    Any problem raises :class:`~akgvp.errors.InputError` naming the file and the field.
    """
    path = Path(path)
    file = path / META_FILE
    meta = _read_meta(path)
    if meta.get("format") != FORMAT:
        raise InputError(file, "format", repr(FORMAT), meta.get("format"))
    if meta.get("version") != VERSION:
        raise InputError(file, "version", str(VERSION), meta.get("version"))
    name = _require(meta, "name", str, file)
    room_type = _require(meta, "room_type", str, file)
    if room_type not in ROOM_TYPES:
        raise InputError(file, "room_type", f"one of {ROOM_TYPES}", room_type)
    grid = _require(meta, "grid_size", (int, float), file)
    if grid <= 0:
        raise InputError(file, "grid_size", "a positive number of metres", grid)
    if meta.get("categories") != list(CATEGORIES):
        raise InputError(file, "categories", "the paper's 22 goal categories in akgvp.constants order")
    objects = _load_objects(_require(meta, "objects", list, file), file)
    arrays = _load_arrays(path, _require(meta, "arrays", dict, file), verify)
    scene = Scene(
        name=name, room_type=room_type, grid_size=float(grid), source=str(meta.get("source", "")),
        objects=objects, fov=float(meta.get("camera", {}).get("fov", 90.0)), seed=meta.get("seed"),
        extra=meta.get("extra") or {}, path=path, digest=_digest(meta), **arrays,
    )
    _check_structure(scene, path)
    return scene


def _load_objects(items: list, file: Path) -> list[SceneObject]:
    out = []
    for i, o in enumerate(items):
        where = f"objects[{i}]"
        if not isinstance(o, dict) or not {"id", "category", "position", "size"} <= o.keys():
            raise InputError(file, where, "an object with id, category, position [x,y,z], size [x,y,z]", o)
        if o["category"] not in CATEGORY_INDEX:
            raise InputError(file, f"{where}.category", "one of the 22 goal categories", o["category"])
        for k in ("position", "size"):
            v = o[k]
            if not (isinstance(v, list) and len(v) == 3 and all(isinstance(t, int | float) for t in v)):
                raise InputError(file, f"{where}.{k}", "a list of 3 numbers", v)
        out.append(SceneObject(str(o["id"]), o["category"], tuple(map(float, o["position"])), tuple(map(float, o["size"]))))
    return out


def _load_arrays(path: Path, spec: dict, verify: bool) -> dict[str, np.ndarray]:
    file = path / META_FILE
    out = {}
    for name, (dtype, _) in ARRAYS.items():
        entry = spec.get(name)
        if not isinstance(entry, dict) or not {"file", "dtype", "shape"} <= entry.keys():
            raise InputError(file, f"arrays.{name}", "an entry with file, dtype, shape, sha256", entry)
        if entry["dtype"] != dtype:
            raise InputError(file, f"arrays.{name}.dtype", dtype, entry["dtype"])
        afile = path / entry["file"]
        expect_path(afile, name, "file", "the array file named in scene.json")
        try:
            a = np.load(afile, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError) as e:
            raise InputError(afile, name, "a readable .npy array (file truncated or corrupt?)", str(e)) from None
        if str(a.dtype) != dtype or list(a.shape) != list(entry["shape"]):
            raise InputError(afile, name, f"{dtype} of shape {entry['shape']}", f"{a.dtype} {list(a.shape)}")
        if verify and _sha256_array(a) != entry.get("sha256"):
            raise InputError(afile, f"arrays.{name}.sha256", entry.get("sha256"), "a different content hash")
        out[name] = a
    return out


def _check_structure(scene: Scene, path: Path) -> None:
    file = path / META_FILE
    n, p = scene.n_states, scene.n_positions
    if n != p * VIEWS_PER_POSITION:
        raise InputError(path / "transitions.npy", "rows", f"16 states per position = {p * VIEWS_PER_POSITION}", n)
    t = np.asarray(scene.transitions)
    if t.size and (t.min() < 0 or t.max() >= n):
        raise InputError(path / "transitions.npy", "values", f"state indices in [0, {n})", f"[{t.min()}, {t.max()}]")
    s = np.arange(n)
    ps, rs, hs = split_state(s)
    pt, rt, ht = split_state(t)
    checks = {
        "MoveAhead (column 0) keeps heading and horizon": (rt[:, 0] == rs) & (ht[:, 0] == hs),
        "RotateLeft/RotateRight (columns 1-2) keep the position and turn 45 deg": (pt[:, 1] == ps)
        & (pt[:, 2] == ps) & (rt[:, 1] == (rs - 1) % 8) & (rt[:, 2] == (rs + 1) % 8),
        "LookDown/LookUp (columns 3-4) keep position and heading": (pt[:, 3:] == ps[:, None]).all(1)
        & (rt[:, 3:] == rs[:, None]).all(1) & (ht[:, 3] == np.minimum(hs + 1, 1)) & (ht[:, 4] == np.maximum(hs - 1, 0)),
    }
    for what, ok in checks.items():
        if not ok.all():
            bad = int(np.flatnonzero(~ok)[0])
            raise InputError(path / "transitions.npy", f"row {bad}", what, t[bad].tolist())
    ip = np.asarray(scene.visible_indptr)
    k = len(scene.visible_objects)
    if len(ip) != n + 1 or ip[0] != 0 or ip[-1] != k or (np.diff(ip) < 0).any():
        raise InputError(path / "visible_indptr.npy", "values", f"non-decreasing offsets from 0 to {k}")
    vo = np.asarray(scene.visible_objects)
    if k and (vo.min() < 0 or vo.max() >= len(scene.objects)):
        raise InputError(path / "visible_objects.npy", "values", f"object indices in [0, {len(scene.objects)})")
    if scene.distances.shape != (n, len(CATEGORIES)):
        raise InputError(path / "distances.npy", "shape", f"({n}, {len(CATEGORIES)})", scene.distances.shape)
    if scene.frames.shape[0] != n:
        raise InputError(path / "frames.npy", "rows", f"{n} frames, one per state", scene.frames.shape[0])
    if not scene.objects:
        raise InputError(file, "objects", "at least one object")
