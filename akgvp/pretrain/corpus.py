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
encoders see (``corpus/<size>px/``). The learned detector reads frames of its own side, rendered
at that side (:func:`detector_frames`, as the detections of the navigation scenes are), with the
same labels, in ``corpus/detector-<side>px/``. Written per scene (``scenes/<name>.npz``, atomic),
so a killed build resumes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..constants import CATEGORIES, CATEGORY_INDEX, ROOM_OFFSET, ROOM_TYPES, VIEWS_PER_POSITION
from ..errors import InputError
from ..io import expect_path, read_json

#: Corpus scenes per room type at each profile (navigation: 10 / 12 / 30 per type).
SCENES_PER_TYPE = {"tiny": 2, "demo": 10, "paper-size": 30, "paper": 30}
#: Scenes per room type of the detector's corpus: more than the encoders', because its rare
#: categories are near in under 1 % of the frames (Plate, DeskLamp: a few dozen frames in 10
#: scenes), and its frames cost one render at its side each.
DETECTOR_SCENES_PER_TYPE = {"tiny": 2, "demo": 30, "paper-size": 60, "paper": 60}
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
    """``<data>/<world>/<profile>/corpus/<size>px``: the encoders' frames."""
    return Path(base) / "corpus" / f"{int(size)}px"


def detector_corpus_dir(base: Path, size: int) -> Path:
    """``<data>/<world>/<profile>/corpus/detector-<size>px``: frames rendered at the detector's side."""
    return Path(base) / "corpus" / f"detector-{int(size)}px"


def frame_labels(ids: np.ndarray, categories: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per-view category areas ``(V, 22)`` and boxes ``(V, 22, 4)`` from pixel object ids ``(V, S, S)``
    (pixel counts per view, and per view row / column, by one ``bincount`` each)."""
    v, s, _ = ids.shape
    c = len(CATEGORIES)
    cat_of = np.array([CATEGORY_INDEX[k] for k in categories] + [c], dtype=np.int64)
    cats = cat_of[np.where(ids < 0, len(categories), ids)]  # (V, S, S), c = no goal object
    view, line = np.arange(v)[:, None, None], np.arange(s)

    def counts(key: np.ndarray, n: int) -> np.ndarray:
        return np.bincount((key * (c + 1) + cats).ravel(), minlength=n * (c + 1)).reshape(-1, c + 1)[:, :c]

    area = counts(np.broadcast_to(view, cats.shape), v) / (s * s)
    rows = counts(view * s + line[None, :, None], v * s).reshape(v, s, c) > 0  # category present in that row
    cols = counts(view * s + line[None, None, :], v * s).reshape(v, s, c) > 0  # ... in that column
    first = lambda a: a.argmax(1)  # noqa: E731
    last = lambda a: s - a[:, ::-1].argmax(1)  # noqa: E731
    boxes = np.stack([first(cols), first(rows), last(cols), last(rows)], -1).astype(np.float32) / s
    boxes[area == 0] = np.nan
    return area, boxes


def detector_frames(geom, xz: np.ndarray, size: int) -> np.ndarray:
    """The 16 views ``(16, size, size, 3)`` uint8 the learned detector reads at position ``xz``,
    rendered at ``size``: its corpus (:func:`detector_scene`) and the navigation scenes'
    detections (:func:`~.detector.scene_frames`) go through this one function."""
    from ..scenes.synthetic.render import render_position

    return render_position(geom, xz, size)


def _label(name: str, profile, seed: int, render: int, size: int, stored_geometry: bool) -> dict[str, np.ndarray]:
    """Frames (rendered at ``render``, resized to ``size``) and labels (from the same render's
    object ids) of every state of ``name``; ``stored_geometry``: render the geometry as a scene
    stores it (JSON, rounded), as the detections of a navigation scene do."""
    from ..constants import room_type_of
    from ..scenes.synthetic.build import layout
    from ..scenes.synthetic.geometry import Geometry
    from ..scenes.synthetic.render import render_position, resize_frames

    geom, cats, positions, vis, _attempt, _shape = layout(name, profile, seed)
    if stored_geometry:
        geom = Geometry.from_json(geom.to_json())
    frames, areas, boxes = [], [], []
    for xz in positions:
        rgb, ids, _depth = render_position(geom, xz, render, with_ids=True)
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


def label_scene(name: str, profile, seed: int, size: int) -> dict[str, np.ndarray]:
    """Frames and labels of one scene (any scene name: corpus or navigation), rendered at the
    profile's ``image_size`` and resized to ``size``, as the encoders' frames are."""
    return _label(name, profile, seed, profile.image_size, size, stored_geometry=False)


def detector_scene(name: str, profile, seed: int, size: int) -> dict[str, np.ndarray]:
    """Frames rendered at ``size`` (:func:`detector_frames`) and their labels: what the detector
    reads. At the profile's own ``image_size`` the scene's own render (what its scenes store)."""
    return _label(name, profile, seed, size, size, stored_geometry=size != profile.image_size)


def _scene_meta(name: str, profile: str, seed: int, size: int, frames: str = "resized") -> dict:
    from ..scenes.synthetic.build import GENERATOR, GENERATOR_VERSION

    meta = {"scene": name, "profile": profile, "seed": seed, "size": size, "corpus_version": VERSION, "grid_size": CORPUS_GRID,
            "generator": GENERATOR, "generator_version": GENERATOR_VERSION, "min_area": MIN_AREA}
    return meta if frames == "resized" else {**meta, "frames": frames}


#: zlib level of the detector corpus's deflated scene files: level 1 shrinks the synthetic frames
#: about 8x at a third of the default level's time (which shrinks them about 12x).
DEFLATE_LEVEL = 1


def _write_scene(path: Path, arrays: dict[str, np.ndarray], meta: dict, compress: bool = False) -> None:
    """One scene's ``.npz`` (``compress``: deflated at :data:`DEFLATE_LEVEL`, as the detector's
    larger frames are; ``np.load`` reads both)."""
    import io
    import zipfile

    from ..io import atomic_write_bytes

    buf = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(buf, "w", method, compresslevel=DEFLATE_LEVEL if compress else None) as zf:
        for key, arr in {"meta": np.array(json.dumps(meta, sort_keys=True)), **arrays}.items():
            with zf.open(f"{key}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(arr), allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())


def _read_scene(path: Path, keys: tuple[str, ...] = ARRAYS) -> tuple[dict, dict[str, np.ndarray]]:
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in keys}
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as e:
        raise InputError(path, "corpus scene", f"an .npz with meta and {list(ARRAYS)} (rerun `akgvp corpus build`)",
                         f"{type(e).__name__}: {e}"[:200]) from None
    return meta, arrays


def _is_current(path: Path, meta: dict) -> bool:
    if not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta"])) == meta
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return False


#: ``frames`` of a detector corpus (manifest and scene files): rendered at its side, not resized.
DETECTOR_FRAMES = "rendered at the detector's side"


def _build_scene(base: str, profile_name: str, seed: int, size: int, detector: bool, name: str) -> tuple[str, str]:
    """Label ``name`` into its folder unless it is current there (runs in a worker)."""
    from ..profiles import get_profile

    folder = detector_corpus_dir(Path(base), size) if detector else corpus_dir(Path(base), size)
    file = folder / "scenes" / f"{name}.npz"
    meta = _scene_meta(name, profile_name, seed, size, DETECTOR_FRAMES if detector else "resized")
    if _is_current(file, meta):
        return name, "up-to-date"
    import torch

    torch.set_num_threads(1)  # one scene per core: the resize of each scene is small
    profile = corpus_profile(get_profile(profile_name))
    _write_scene(file, (detector_scene if detector else label_scene)(name, profile, seed, size), meta, compress=detector)
    return name, "built"


def held_out_per_type(per_type: int) -> int:
    """Scenes of each room type held out (thresholds, eval loss): a tenth, at least one."""
    return max(1, per_type // 10) if per_type > 1 else 0


#: Held-out positives a category needs in the covering split's score (``min(positives, this)``):
#: enough frames for an AP and a threshold to mean something.
COVER_POSITIVES = 20


def covering_held_out(counts: np.ndarray, k: int, enough: int = COVER_POSITIVES) -> tuple[int, ...]:
    """The ``k`` scenes (rows of ``counts (S, 22)``: near-positive frames per scene and category)
    whose frames give the held-out set the most positives of every category, each counted up to
    ``enough`` (``sum_c min(positives_c, enough)``), so a rare category gets held-out frames
    before a common one gets more; ties go to the latest scenes (when the last ``k`` already
    cover every category, the split is the "last" one). Every k-subset is scored (30 scenes,
    k = 3: 4,060 subsets)."""
    from itertools import combinations

    combos = np.array(list(combinations(range(len(counts)), k)), dtype=np.int64)
    if combos.size == 0:
        return ()
    score = np.minimum(counts[combos].sum(1), enough).sum(1)  # (n_combos,)
    best = np.flatnonzero(score == score.max())
    return tuple(int(i) for i in max(combos[best].tolist(), key=lambda c: sorted(c, reverse=True)))


def _manifest(profile, seed: int, size: int, names: list[str], nav: set[str], frames: str) -> dict:
    return {"kind": "akgvp-pretraining-corpus", "version": VERSION, "profile": profile.name, "seed": seed,
            "size": size, "frames": frames, "grid_size": CORPUS_GRID, "scenes": names,
            "held_out_per_type": held_out_per_type(len(names) // len(ROOM_TYPES)),
            "held_out": "cover" if frames == DETECTOR_FRAMES else "last",
            "navigation_scenes_excluded": sorted(nav), "min_area": MIN_AREA,
            "labels": {"area": "share of frame pixels per category (renderer ray hits, any distance)",
                       "in_view": f"area >= {MIN_AREA}", "near": "contract visibility (1.5 m)",
                       "boxes": "x0 y0 x1 y1 in [0, 1] of the category's pixels (NaN absent)", "room": list(ROOM_TYPES)}}


def build_corpus(base: Path, profile_name: str, size: int, seed: int = 0, per_type: int | None = None,
                 on_scene=None, workers: int = 1, detector: bool = False) -> dict:
    """Write every corpus scene not yet current under :func:`corpus_dir` (``detector``: frames
    rendered at ``size``, under :func:`detector_corpus_dir`), then ``manifest.json``; ``workers``
    processes label scenes side by side. Returns ``name -> "built" | "up-to-date"``."""
    from ..io import atomic_write_json
    from ..profiles import get_profile

    profile = corpus_profile(get_profile(profile_name))
    names = corpus_scene_names(profile.name, per_type)
    nav = set(profile.all_scenes())
    assert not nav & set(names), "corpus scenes overlap the navigation splits"
    args = (str(base), profile.name, seed, size, detector)
    status = {}
    if workers <= 1:
        for name in names:
            status[name] = _build_scene(*args, name)[1]
            if on_scene:
                on_scene(name)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            for fut in as_completed([pool.submit(_build_scene, *args, n) for n in names]):
                name, status[name] = fut.result()
                if on_scene:
                    on_scene(name)
    out = detector_corpus_dir(base, size) if detector else corpus_dir(base, size)
    atomic_write_json(out / "manifest.json", _manifest(profile, seed, size, names, nav, DETECTOR_FRAMES if detector else "resized"))
    return {n: status[n] for n in names}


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
        """Short id used in stamps: ``demo-64px`` (encoders), ``demo-det128px`` (frames rendered at the detector's side)."""
        prefix = "det" if self.manifest.get("frames") == DETECTOR_FRAMES else ""
        return f"{self.manifest['profile']}-{prefix}{self.manifest['size']}px"

    def split(self, held_out_per_type: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Frame indices ``(train, val)``: ``held_out_per_type`` scenes of each room type (default:
        the manifest's, else 1) are the validation scenes (thresholds, early checks), never
        trained on. Which ones, the manifest's ``held_out``: ``last`` (the last of each type; the
        encoders' corpora and corpora written before the key) or ``cover`` (the detector's:
        :func:`covering_held_out` on the near labels, so every category a room type holds has
        held-out frames to set its threshold on)."""
        names = self.manifest["scenes"]
        per_type = len(names) // len(ROOM_TYPES)
        if held_out_per_type is None:
            held_out_per_type = int(self.manifest.get("held_out_per_type", 1))
        if per_type <= 1 or held_out_per_type <= 0:
            val_scenes = []
        elif self.manifest.get("held_out", "last") == "cover":
            counts = np.zeros((len(names), len(CATEGORIES)), np.int64)
            np.add.at(counts, self.scene.astype(np.int64), self.near.astype(np.int64))
            val_scenes = [t * per_type + i for t in range(len(names) // per_type)
                          for i in covering_held_out(counts[t * per_type:(t + 1) * per_type], held_out_per_type)]
        else:
            val_scenes = [i for i in range(len(names)) if i % per_type >= per_type - held_out_per_type]
        is_val = np.isin(self.scene, val_scenes)
        return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def load_corpus(path: Path) -> Corpus:
    """Read a corpus folder written by :func:`build_corpus`; missing or bad files name the file.
    The labels first, then the frames straight into one array (no second copy of the largest
    part), two scenes at a time (deflate releases the GIL)."""
    from concurrent.futures import ThreadPoolExecutor

    path = Path(path)
    mfile = path / "manifest.json"
    expect_path(mfile, "corpus", "file", "a pre-training corpus (run `akgvp corpus build`)")
    manifest = read_json(mfile, "a corpus manifest")
    if manifest.get("held_out", "last") not in ("last", "cover"):
        raise InputError(mfile, "held_out", "'last' or 'cover'", manifest.get("held_out"))
    files = [path / "scenes" / f"{name}.npz" for name in manifest.get("scenes", [])]
    if not files:
        raise InputError(mfile, "scenes", "at least one corpus scene", manifest.get("scenes"))
    for f in files:
        expect_path(f, "corpus scene", "file", "a built corpus scene (rerun `akgvp corpus build`)")
    labels = [k for k in ARRAYS if k != "frames"]
    with ThreadPoolExecutor(2) as pool:
        parts = [a for _m, a in pool.map(lambda f: _read_scene(f, tuple(labels)), files)]
        ends = np.cumsum([len(a["near"]) for a in parts])
        first = _read_scene(files[0], ("frames",))[1]["frames"]
        frames = np.empty((int(ends[-1]), *first.shape[1:]), first.dtype)

        def fill(i: int) -> None:
            got = first if i == 0 else _read_scene(files[i], ("frames",))[1]["frames"]
            if got.shape[1:] != first.shape[1:] or len(got) != ends[i] - (ends[i - 1] if i else 0):
                raise InputError(files[i], "frames", f"{len(parts[i]['near'])} frames of {first.shape[1:]}", got.shape)
            frames[ends[i] - len(got):ends[i]] = got

        list(pool.map(fill, range(len(files))))
    arrays = {k: np.concatenate([a[k] for a in parts]) for k in labels}
    scene = np.concatenate([np.full(len(a["near"]), i, np.int16) for i, a in enumerate(parts)])
    return Corpus(path, manifest, frames=frames, scene=scene, **arrays)
