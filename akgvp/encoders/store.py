"""The feature store: every frame of every scene encoded once, read back memory-mapped.

Layout under ``WorldPaths.features(encoder.tag)``::

    manifest.json            encoder description (tag, weights stamp, preprocessing), objects entry
    objects.npy              (22, D) float32 f_obj of the categories (CLIP text 1024-d / one-hot 22-d)
    <scene>/image.npy        (N_states, C, h, w) float16 f_img, row s = local state s of the scene
    <scene>/manifest.json    build key (encoder, scene digest, shape, dtype) + sha256 + compute mode

A scene is complete only once its ``manifest.json`` exists, and that is written last. While a
scene builds, rows go into ``image.npy.partial`` (a preallocated .npy, written in batches) and
``progress.json`` records how many rows are final, so an interrupted build continues at the
next batch. Finalising hashes the array, renames it to ``image.npy`` and writes the manifest.
A scene whose manifest disagrees with the current scene digest or encoder is rebuilt.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..constants import CATEGORIES
from ..errors import InputError
from ..io import atomic_write_bytes, atomic_write_json, expect_path, preallocate
from ..scenes.contract import Scene
from ..scenes.world import World
from .base import Encoder

FORMAT = "akgvp-features"
VERSION = 1
MANIFEST = "manifest.json"
OBJECTS = "objects.npy"
IMAGE = "image.npy"
PARTIAL = "image.npy.partial"
PROGRESS = "progress.json"
#: Relative L2 error ||bf16 - fp32|| / ||fp32|| that ``benchmarks/features.py`` compares bf16 against.
BF16_TOLERANCE = 3e-2
#: Compute modes: channels_last always (measured faster for RN50 on this CPU), dtype fp32 or bf16.
COMPUTE_MODES = ("fp32", "bf16")


def sha256_array(a: np.ndarray, rows: int = 256) -> str:
    """sha256 of the C-order bytes of ``a``, hashed ``rows`` rows at a time (no full copy)."""
    h = hashlib.sha256()
    for i in range(0, max(len(a), 1), rows):
        h.update(np.ascontiguousarray(a[i : i + rows]).data)
    return h.hexdigest()


def verify_array(a: np.ndarray, rows: int = 256) -> tuple[str, bool]:
    """sha256 (as :func:`sha256_array`) and whether every value is finite, in one pass over ``a``."""
    h, finite = hashlib.sha256(), True
    for i in range(0, max(len(a), 1), rows):
        chunk = np.ascontiguousarray(a[i : i + rows])
        h.update(chunk.data)
        finite = finite and bool(np.isfinite(chunk).all())
    return h.hexdigest(), finite


def read_json(path: Path) -> dict | None:
    try:
        obj = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return obj if isinstance(obj, dict) else None


def scene_key(encoder: Encoder, scene: Scene) -> dict:
    """What a scene's features depend on; a manifest with another key is stale."""
    return {
        "format": FORMAT, "version": VERSION, "encoder": encoder.description(), "scene": scene.name,
        "scene_digest": scene.digest, "shape": [scene.n_states, *encoder.image_shape], "dtype": "float16",
    }


def _same_key(manifest: dict | None, key: dict) -> bool:
    return manifest is not None and all(manifest.get(k) == v for k, v in key.items())


# ---------------------------------------------------------------------------------------- build


#: CPU flags of a native bf16 matrix unit (Intel AMX): where ``--dtype auto`` computes in bf16.
NATIVE_BF16_FLAGS = ("amx_bf16",)


def auto_compute(device: str, flags: set[str] | None = None) -> tuple[str, str]:
    """What ``--dtype auto`` means on ``device``, decided by what the hardware has, never by a
    timing (so one command on one machine always builds the same store): bf16 on a CPU with a
    native bf16 matrix unit (:data:`NATIVE_BF16_FLAGS` in its ``/proc/cpuinfo`` flags; ``flags``
    overrides them) or on a CUDA device of compute capability 8.0 or later, else fp32.
    Returns ``(mode, reason)``; the reason goes into the store's manifest."""
    if device.startswith("cuda"):
        major, minor = torch.cuda.get_device_capability(torch.device(device))
        ok = major >= 8
        return ("bf16" if ok else "fp32"), f"auto: CUDA compute capability {major}.{minor} ({'>=' if ok else '<'} 8.0, native bf16 {'yes' if ok else 'no'})"
    from ..machine import cpu_flags

    have = [f for f in NATIVE_BF16_FLAGS if f in (cpu_flags() if flags is None else flags)]
    if have:
        return "bf16", f"auto: the CPU has {have[0]} (native bf16)"
    return "fp32", f"auto: the CPU has none of {list(NATIVE_BF16_FLAGS)} (no native bf16)"


def probe_compute(encoder: Encoder, frames: np.ndarray) -> dict:
    """Images/s of fp32 and bf16 on ``frames (n, H, W, 3)`` (one warm-up, one timed pass each) and
    the relative L2 error of bf16 against fp32: what ``benchmarks/features.py`` reports. Nothing
    in a build reads it (:func:`auto_compute` decides)."""
    rates, out = {}, {}
    for mode in COMPUTE_MODES:
        encoder.encode_images(frames, mode)
        t = time.perf_counter()
        out[mode] = encoder.encode_images(frames, mode)
        rates[mode] = len(frames) / (time.perf_counter() - t)
    err = float(torch.linalg.vector_norm(out["bf16"] - out["fp32"]) / torch.linalg.vector_norm(out["fp32"]).clamp_min(1e-30))
    return {"images_per_s": rates, "bf16_rel_err": err}


def record_compute(store_dir: Path, reason: str) -> None:
    """Write the compute mode(s) of the store's scenes into its ``manifest.json`` (``compute``)
    with why (``compute_reason``) when they changed; an unchanged store stays byte-identical."""
    manifest = read_json(store_dir / MANIFEST) or {}
    modes = ",".join(sorted({str((read_json(m) or {}).get("compute")) for m in store_dir.glob(f"*/{MANIFEST}")}))
    if manifest and manifest.get("compute") != modes:
        atomic_write_json(store_dir / MANIFEST, {**manifest, "compute": modes, "compute_reason": reason})


def write_objects(encoder: Encoder, store_dir: Path) -> None:
    """Write ``objects.npy`` (22, D) and the store manifest unless they already match ``encoder``."""
    manifest = read_json(store_dir / MANIFEST)
    if manifest and manifest.get("encoder") == encoder.description() and _objects_intact(store_dir, manifest):
        return
    obj = np.ascontiguousarray(encoder.encode_categories(CATEGORIES).numpy(), dtype=np.float32)
    buf = io.BytesIO()
    np.save(buf, obj, allow_pickle=False)
    atomic_write_bytes(store_dir / OBJECTS, buf.getvalue())
    atomic_write_json(store_dir / MANIFEST, {
        "format": FORMAT, "version": VERSION, "encoder": encoder.description(), "categories": list(CATEGORIES),
        "tag": encoder.tag, "weights_stamp": encoder.weights_stamp, "image_shape": list(encoder.image_shape), "image_dtype": "float16",
        "objects": {"file": OBJECTS, "shape": list(obj.shape), "dtype": "float32", "sha256": sha256_array(obj)},
    })


def _objects_intact(store_dir: Path, manifest: dict) -> bool:
    try:
        obj = np.load(store_dir / OBJECTS, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return False
    return sha256_array(obj) == (manifest.get("objects") or {}).get("sha256")


def _image_loads(file: Path, shape: list[int]) -> bool:
    """Cheap check of an image array file: it exists, maps, and is float16 of ``shape``."""
    try:
        a = np.load(file, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return False
    return a.dtype == np.float16 and list(a.shape) == list(shape)


def _clear(out: Path, *names: str) -> None:
    for n in names:
        (out / n).unlink(missing_ok=True)


def _resume_point(out: Path, key: dict, compute: str) -> int:
    """Rows already final in ``out``'s partial file; clears stale or foreign leftovers (-> 0)."""
    progress = read_json(out / PROGRESS)
    ours = progress and progress.get("key") == key and progress.get("compute") == compute
    if ours and _image_loads(out / PARTIAL, key["shape"]):
        return int(progress["done"])
    _clear(out, MANIFEST, IMAGE, PARTIAL, PROGRESS)
    return 0


def _finalize(out: Path, image: np.ndarray, key: dict, compute: str) -> None:
    """Hash the partial array, rename it to image.npy, then write the manifest (completion mark)."""
    sha = sha256_array(image)
    os.replace(out / PARTIAL, out / IMAGE)
    atomic_write_json(out / MANIFEST, {**key, "sha256": sha, "built_states": key["shape"][0], "compute": compute})
    _clear(out, PROGRESS)


def build_scene(scene: Scene, encoder: Encoder, out: Path, *, batch: int = 64, compute: str = "fp32",
                on_batch: Callable[[str, int], None] | None = None, checkpoint_s: float = 1.0) -> str:
    """Encode every frame of ``scene`` into ``out`` (resumable); returns "up-to-date" | "built" | "resumed".

    Progress is made durable (flush + progress.json) after a batch once ``checkpoint_s`` seconds
    passed since the last time (0: after every batch). ``on_batch(scene_name, rows_done)`` runs
    after each batch (progress bars, tests).
    """
    key = scene_key(encoder, scene)
    if _same_key(read_json(out / MANIFEST), key) and _image_loads(out / IMAGE, key["shape"]):
        return "up-to-date"
    out.mkdir(parents=True, exist_ok=True)
    done = _resume_point(out, key, compute)
    n = scene.n_states
    image = np.lib.format.open_memmap(out / PARTIAL, mode="r+" if done else "w+", dtype=np.float16, shape=tuple(key["shape"]))
    preallocate(out / PARTIAL, (out / PARTIAL).stat().st_size)  # a full disk: an error now, not SIGBUS later
    if not done:
        atomic_write_json(out / PROGRESS, {"key": key, "compute": compute, "done": 0})
    last = time.perf_counter()
    for start in range(done, n, batch):
        stop = min(start + batch, n)
        image[start:stop] = _encode_half(encoder, scene, start, stop, compute)
        if time.perf_counter() - last >= checkpoint_s:
            image.flush()
            atomic_write_json(out / PROGRESS, {"key": key, "compute": compute, "done": stop})
            last = time.perf_counter()
        if on_batch:
            on_batch(scene.name, stop)
    image.flush()
    _finalize(out, image, key, compute)
    del image
    return "resumed" if done else "built"


def _encode_half(encoder: Encoder, scene: Scene, start: int, stop: int, compute: str) -> np.ndarray:
    """float16 f_img ``(stop - start, C, h, w)`` of frames ``start:stop``; overflow is an error."""
    feats = encoder.encode_images(np.asarray(scene.frames[start:stop]), compute).cpu().numpy()
    half = feats.astype(np.float16)
    if not np.isfinite(half).all():
        raise ValueError(f"{scene.name}: features overflow float16 (max |f| = {np.abs(feats).max():.3g})")
    return half


def build_store(world: World, encoder: Encoder, store_dir: str | Path, *, batch: int = 64, compute: str = "fp32",
                on_batch: Callable[[str, int], None] | None = None, checkpoint_s: float = 1.0) -> dict[str, str]:
    """Build (or resume, or refresh) the features of every scene of ``world`` under ``store_dir``.

    Returns the status of each scene ("up-to-date" | "built" | "resumed").
    """
    store_dir = Path(store_dir)
    encoder.set_channels_last(True)
    write_objects(encoder, store_dir)
    return {s.name: build_scene(s, encoder, store_dir / s.name, batch=batch, compute=compute, on_batch=on_batch,
                                checkpoint_s=checkpoint_s) for s in world.scenes}


# ----------------------------------------------------------------------------------------- read


@dataclass
class SceneFeatures:
    """One scene's f_img: ``image (N_states, C, h, w)`` float16, a read-only memory map."""

    name: str
    image: np.ndarray
    manifest: dict
    path: Path


def _load_npy(file: Path, field: str, dtype: str, shape: list[int], mmap: bool) -> np.ndarray:
    expect_path(file, field, "file", "the array file of the feature store")
    try:
        a = np.load(file, mmap_mode="r" if mmap else None, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise InputError(file, field, "a readable .npy array (file truncated or corrupt? rerun `akgvp features build`)", str(e)) from None
    if str(a.dtype) != dtype or list(a.shape) != list(shape):
        raise InputError(file, field, f"{dtype} of shape {list(shape)}", f"{a.dtype} {list(a.shape)}")
    return a


#: Image files verified by this process: (path, inode, size, mtime_ns, sha256 of the manifest).
_VERIFIED: set[tuple] = set()


def _open_scene(store_dir: Path, scene: Scene, encoder: dict, verify: bool) -> SceneFeatures:
    out = store_dir / scene.name
    mfile = out / MANIFEST
    m = read_json(mfile)
    hint = "rerun `akgvp features build` with the same --profile/--encoder/--weights"
    if m is None:
        raise InputError(mfile, "manifest.json", f"complete features of {scene.name} (never built, or interrupted: {hint} to resume)", "missing")
    if m.get("scene_digest") != scene.digest:
        raise InputError(mfile, "scene_digest", f"{scene.digest}, the scene's current digest (the scene changed: {hint})", m.get("scene_digest"))
    if m.get("encoder") != encoder:
        raise InputError(mfile, "encoder", f"the store's encoder {encoder.get('tag')} ({hint})", (m.get("encoder") or {}).get("tag"))
    image = _load_npy(out / IMAGE, "image", "float16", m.get("shape", []), mmap=True)
    st = (out / IMAGE).stat()
    seen = (str(out / IMAGE), st.st_ino, st.st_size, st.st_mtime_ns, m.get("sha256"))
    if verify and seen not in _VERIFIED:  # once per process and file version (a run opens it 3-4 times)
        sha, finite = verify_array(image)
        if sha != m.get("sha256"):
            raise InputError(out / IMAGE, "sha256", f"{m.get('sha256')} from manifest.json (corrupt: delete {out} and {hint})", "a different content hash")
        if not finite:
            raise InputError(out / IMAGE, "image", f"finite features (NaN or inf found: delete {out} and {hint})", "non-finite values")
        _VERIFIED.add(seen)
    return SceneFeatures(scene.name, image, m, out)


class FeatureStore:
    """Read side of the store, aligned to a :class:`~akgvp.scenes.world.World`'s global states."""

    def __init__(self, path: Path, world: World, manifest: dict, objects: np.ndarray, scenes: list[SceneFeatures]):
        self.path, self.world, self.manifest = path, world, manifest
        self.object_features = objects
        self._scenes = scenes
        self._by_name = {s.name: s for s in scenes}

    @classmethod
    def open(cls, store_dir: str | Path, world: World, verify: bool = True) -> FeatureStore:
        """Validate every scene of ``world`` against its manifest and memory-map its features.

        Cheap checks always (manifest present, scene digest, encoder, shape, dtype, file length,
        objects sha256 and finiteness); ``verify=True`` (the default: every run's train and
        evaluation open it so) also compares every image array's sha256 and checks it is finite,
        in one pass that reads all bytes (``benchmarks/verify_cost.py`` measures what it costs).
        """
        store_dir = Path(store_dir)
        manifest = read_json(store_dir / MANIFEST)
        if manifest is None or manifest.get("format") != FORMAT:
            raise InputError(store_dir / MANIFEST, "manifest.json", "a feature store (run `akgvp features build`)", "missing or unreadable")
        entry = manifest.get("objects") or {}
        objects = _load_npy(store_dir / OBJECTS, "objects", "float32", entry.get("shape", []), mmap=False)
        sha, finite = verify_array(objects)
        if sha != entry.get("sha256"):
            raise InputError(store_dir / OBJECTS, "sha256", f"{entry.get('sha256')} from manifest.json", "a different content hash")
        if not finite:
            raise InputError(store_dir / OBJECTS, "objects", "finite object features", "NaN or inf")
        scenes = [_open_scene(store_dir, s, manifest.get("encoder"), verify) for s in world.scenes]
        shape = manifest.get("image_shape")
        for sf in scenes:
            if list(sf.image.shape[1:]) != shape:
                raise InputError(sf.path / IMAGE, "shape", f"(N, *{shape}) as in the store manifest", list(sf.image.shape))
        return cls(store_dir, world, manifest, objects, scenes)

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """``(C, h, w)`` of f_img: (2048, 7, 7) for RN50; smaller for the tiny encoders."""
        return tuple(self.manifest["image_shape"])

    @property
    def encoder_tag(self) -> str:
        return self.manifest["encoder"]["tag"]

    @property
    def weights_stamp(self) -> str:
        return self.manifest["encoder"]["weights_stamp"]

    def scene(self, name: str) -> SceneFeatures:
        if name not in self._by_name:
            raise InputError(self.path, "scene", f"one of the world's scenes {list(self._by_name)}", name)
        return self._by_name[name]

    def gather(self, global_states: np.ndarray) -> np.ndarray:
        """f_img of global states ``(B,)`` (any shape S) -> ``(*S, C, h, w)`` float16.

        Vectorised per scene: one fancy-index read of the memory map for each scene present.
        """
        g = np.asarray(global_states, dtype=np.int64)
        flat = g.ravel()
        if flat.size and (flat.min() < 0 or flat.max() >= self.world.n_states):
            raise IndexError(f"global states must be in [0, {self.world.n_states}), got [{flat.min()}, {flat.max()}]")
        sc = self.world.scene_of_state[flat]
        local = flat - self.world.offsets[sc]
        out = np.empty((flat.size, *self.image_shape), dtype=np.float16)
        for i in np.unique(sc):
            m = sc == i
            out[m] = self._scenes[i].image[local[m]]
        return out.reshape(*g.shape, *self.image_shape)
