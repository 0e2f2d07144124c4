"""The pre-training corpus: synthetic scenes that no navigation split uses, with per-frame labels.

The analogue of the internet / ImageNet / COCO data behind CLIP, ResNet and Faster R-CNN: the same
generator (:mod:`akgvp.scenes.synthetic`) at the profile's scale, but floor-plan numbers beyond the
navigation ones (31, 32, ... of each room type; iTHOR's navigation scenes are 1-30), so each corpus
scene draws its own layout from the generator's ``(seed, name)`` key and none is a navigation scene.

Per frame (every state of every corpus scene, contract order) the world gives:

* ``area (22,)`` float16: share of the frame's pixels that show the category, from the renderer's
  per-pixel object ids at the profile's native size (any distance);
* ``in_view (22,)`` bool: ``area >= MIN_AREA`` (what a caption or an image label may name);
* ``near (22,)`` bool: the contract's visibility (within 1.5 m, unoccluded, in the frustum), the
  label the navigation detector must report (the success criterion);
* ``boxes (22, 4)`` float32: ``x0, y0, x1, y1`` in [0, 1] of the category's pixels (NaN when not
  in view), from the same ray hits;
* ``room`` int8: the room type (index in :data:`~akgvp.constants.ROOM_TYPES`).

Frames are stored at the encoder's input side (:data:`akgvp.encoders.base.INPUT_SIZE`), resized
from the native render with the encoders' own preprocessing resize, so training sees what the
encoders see. Written per scene (``scenes/<name>.npz``, atomic), so a killed build resumes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..constants import CATEGORIES, CATEGORY_INDEX, ROOM_OFFSET, ROOM_TYPES, VIEWS_PER_POSITION
from ..errors import InputError
from ..io import expect_path

#: Corpus scenes per room type at each profile (navigation: 10 / 12 / 30 per type).
SCENES_PER_TYPE = {"tiny": 2, "demo": 10, "paper-size": 30, "paper": 30}
#: First corpus floor-plan number within a room type (navigation uses 1..30).
FIRST_NUMBER = 31
#: A category is "in view" when it covers at least this share of the frame (50 px at 224, 4 at 64).
MIN_AREA = 1e-3
ARRAYS = ("frames", "area", "in_view", "near", "boxes", "room")
VERSION = 1
#: Metres between corpus viewpoints, whatever the navigation grid: the corpus samples views of
#: rooms for pre-training, and a finer navigation grid (the demo's 0.25 m) would only multiply
#: near-duplicate frames and the corpus's build time and disk by four.
CORPUS_GRID = 0.5


def corpus_profile(profile):
    """``profile`` with the corpus's viewpoint grid (:data:`CORPUS_GRID`) in place of its own."""
    from dataclasses import replace

    return replace(profile, grid_size=CORPUS_GRID)


def corpus_scene_names(profile: str, per_type: int | None = None) -> list[str]:
    """``FloorPlan31, 32, ...`` of every room type: numbers beyond the navigation scenes (1-30)."""
    n = SCENES_PER_TYPE.get(profile, 2) if per_type is None else int(per_type)
    if not 1 <= n <= 99 - FIRST_NUMBER:
        raise InputError(None, "corpus scenes per type", f"1..{99 - FIRST_NUMBER}", n)
    return [f"FloorPlan{ROOM_OFFSET[rt] + FIRST_NUMBER + i}" for rt in ROOM_TYPES for i in range(n)]


def corpus_dir(base: Path, size: int) -> Path:
    """``<data>/<world>/<profile>/corpus/<size>px``."""
    return Path(base) / "corpus" / f"{int(size)}px"


def frame_labels(ids: np.ndarray, categories: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per-view category areas ``(V, 22)`` and boxes ``(V, 22, 4)`` from pixel object ids ``(V, S, S)``."""
    v, s, _ = ids.shape
    c = len(CATEGORIES)
    cat_of = np.array([CATEGORY_INDEX[k] for k in categories] + [c], dtype=np.int64)
    cats = cat_of[np.where(ids < 0, len(categories), ids)]  # (V, S, S), c = no goal object
    onehot = np.zeros((v, s, s, c + 1), bool)
    np.put_along_axis(onehot, cats[..., None], True, axis=-1)
    onehot = onehot[..., :c]
    area = onehot.sum((1, 2)) / (s * s)
    rows, cols = onehot.any(2), onehot.any(1)  # (V, S, 22): category present in that row / column
    first = lambda a: a.argmax(1)  # noqa: E731
    last = lambda a: s - a[:, ::-1].argmax(1)  # noqa: E731
    boxes = np.stack([first(cols), first(rows), last(cols), last(rows)], -1).astype(np.float32) / s
    boxes[area == 0] = np.nan
    return area, boxes


def label_scene(name: str, profile, seed: int, size: int) -> dict[str, np.ndarray]:
    """Frames and labels of one scene (any scene name: corpus or navigation)."""
    from ..constants import room_type_of
    from ..scenes.synthetic.build import layout
    from ..scenes.synthetic.render import render_position, resize_frames

    geom, cats, positions, vis, _attempt, _shape = layout(name, profile, seed)
    frames, areas, boxes = [], [], []
    for xz in positions:
        rgb, ids, _depth = render_position(geom, xz, profile.image_size, with_ids=True)
        a, b = frame_labels(ids, cats)
        frames.append(resize_frames(rgb, size))
        areas.append(a)
        boxes.append(b)
    area = np.concatenate(areas)
    cat_idx = np.array([CATEGORY_INDEX[c] for c in cats])
    near = np.zeros((len(vis), len(CATEGORIES)), bool)
    rows, objs = np.nonzero(vis)
    near[rows, cat_idx[objs]] = True
    assert len(area) == len(positions) * VIEWS_PER_POSITION
    return {"frames": np.concatenate(frames), "area": area.astype(np.float16), "in_view": area >= MIN_AREA,
            "near": near, "boxes": np.concatenate(boxes),
            "room": np.full(len(area), ROOM_TYPES.index(room_type_of(name)), np.int8)}


def _scene_meta(name: str, profile: str, seed: int, size: int) -> dict:
    from ..scenes.synthetic.build import GENERATOR, GENERATOR_VERSION

    return {"scene": name, "profile": profile, "seed": seed, "size": size, "corpus_version": VERSION, "grid_size": CORPUS_GRID,
            "generator": GENERATOR, "generator_version": GENERATOR_VERSION, "min_area": MIN_AREA}


def _write_scene(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    import io

    from ..io import atomic_write_bytes

    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    atomic_write_bytes(path, buf.getvalue())


def _read_scene(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in ARRAYS}
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as e:
        raise InputError(path, "corpus scene", f"an .npz with meta and {list(ARRAYS)} (rerun `akgvp corpus build`)",
                         f"{type(e).__name__}: {e}"[:200]) from None
    return meta, arrays


def build_corpus(base: Path, profile_name: str, size: int, seed: int = 0, per_type: int | None = None,
                 on_scene=None) -> dict:
    """Write every corpus scene not yet current under :func:`corpus_dir`, then ``manifest.json``."""
    from ..io import atomic_write_json
    from ..profiles import get_profile

    profile = corpus_profile(get_profile(profile_name))
    out = corpus_dir(base, size)
    names = corpus_scene_names(profile.name, per_type)
    nav = set(profile.all_scenes())
    assert not nav & set(names), "corpus scenes overlap the navigation splits"
    status = {}
    for name in names:
        path = out / "scenes" / f"{name}.npz"
        meta = _scene_meta(name, profile.name, seed, size)
        current = False
        if path.is_file():
            try:
                current = _read_scene(path)[0] == meta
            except InputError:
                current = False
        if not current:
            _write_scene(path, label_scene(name, profile, seed, size), meta)
        status[name] = "up-to-date" if current else "built"
        if on_scene:
            on_scene(name)
    manifest = {"kind": "akgvp-pretraining-corpus", "version": VERSION, "profile": profile.name, "seed": seed,
                "size": size, "grid_size": CORPUS_GRID, "scenes": names, "navigation_scenes_excluded": sorted(nav), "min_area": MIN_AREA,
                "labels": {"area": "share of frame pixels per category (renderer ray hits, any distance)",
                           "in_view": f"area >= {MIN_AREA}", "near": "contract visibility (1.5 m)",
                           "boxes": "x0 y0 x1 y1 in [0, 1] of the category's pixels (NaN absent)", "room": list(ROOM_TYPES)}}
    atomic_write_json(out / "manifest.json", manifest)
    return status


@dataclass
class Corpus:
    """All corpus frames and labels in memory (arrays as in the module docstring, plus ``scene``)."""

    path: Path
    manifest: dict
    frames: np.ndarray
    area: np.ndarray
    in_view: np.ndarray
    near: np.ndarray
    boxes: np.ndarray
    room: np.ndarray
    scene: np.ndarray

    @property
    def n(self) -> int:
        return len(self.frames)

    @property
    def name(self) -> str:
        """Short id used in stamps: ``demo-64px``."""
        return f"{self.manifest['profile']}-{self.manifest['size']}px"

    def split(self, held_out_per_type: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Frame indices ``(train, val)``: the last ``held_out_per_type`` scenes of each room type
        are the validation scenes (thresholds, early checks), never trained on."""
        names = self.manifest["scenes"]
        per_type = len(names) // len(ROOM_TYPES)
        val_scenes = [i for i in range(len(names)) if i % per_type >= per_type - held_out_per_type] if per_type > 1 else []
        is_val = np.isin(self.scene, val_scenes)
        return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def load_corpus(path: Path) -> Corpus:
    """Read a corpus folder written by :func:`build_corpus`; missing or bad files name the file."""
    path = Path(path)
    mfile = path / "manifest.json"
    expect_path(mfile, "corpus", "file", "a pre-training corpus (run `akgvp corpus build`)")
    from ..io import read_json

    manifest = read_json(mfile, "a corpus manifest")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (*ARRAYS, "scene")}
    for i, name in enumerate(manifest.get("scenes", [])):
        spath = path / "scenes" / f"{name}.npz"
        expect_path(spath, "corpus scene", "file", "a built corpus scene (rerun `akgvp corpus build`)")
        _, arrays = _read_scene(spath)
        for k in ARRAYS:
            parts[k].append(arrays[k])
        parts["scene"].append(np.full(len(arrays["frames"]), i, np.int16))
    if not parts["frames"]:
        raise InputError(mfile, "scenes", "at least one corpus scene", manifest.get("scenes"))
    return Corpus(path, manifest, **{k: np.concatenate(v) for k, v in parts.items()})
