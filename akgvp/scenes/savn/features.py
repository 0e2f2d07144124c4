"""Precomputed image features of the public data (``clip_featuremap.hdf5``), reused as the store.

nuoxu/AKGVP's ``create_image_feat.py`` writes, per scene folder, one dataset per state key:
CLIP RN50's visual trunk without the attention pool on the 224x224 preprocessed frame,
``(1, 2048, 7, 7)`` float32. Reading them in the contract's state order gives the feature
store's image array ``(N, 2048, 7, 7)`` float16 without re-encoding.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import InputError
from ...io import expect_path, json_or_empty
from ..contract import Scene
from .format import parse_state, read_hdf5

FEATURE_FILE = "clip_featuremap.hdf5"
#: The CLIP RN50 map of the public file: 2048 channels on a 7 x 7 grid.
CLIP_SHAPE = (2048, 7, 7)


def read_savn_features(folder: str | Path, scene: Scene, file_name: str = FEATURE_FILE,
                       shape: tuple[int, int, int] | None = CLIP_SHAPE) -> np.ndarray:
    """``(N, C, 7, 7)`` float16 features of ``scene``'s states from ``folder/file_name``.

    Datasets may be ``(1, C, h, w)`` (as AKGVP writes them) or ``(C, h, w)``; every state of the
    scene must have one, all of the same shape (``shape`` if given; None accepts any (C, h, w)).
    """
    file = Path(folder) / file_name
    expect_path(file, file_name, "file", "an hdf5 file of one feature map per state key")
    with read_hdf5(file, "an hdf5 file of one feature map per state key") as f:
        raw = {parse_state(k, file, k): k for k in f}
        out = None
        for s in range(scene.n_states):
            x, z, r, h = scene.pose(s)
            k = (round(x, 2) + 0.0, round(z, 2) + 0.0, r, h)
            if k not in raw:
                raise InputError(file, scene.key(s), "a feature map for every state of the scene", "missing")
            a = np.asarray(f[raw[k]][()])
            a = a[0] if a.ndim == 4 and a.shape[0] == 1 else a
            want = shape or (out.shape[1:] if out is not None else a.shape)
            if a.ndim != 3 or tuple(a.shape) != tuple(want):
                raise InputError(file, raw[k], f"a feature map of shape (1, {', '.join(map(str, want))})", list(a.shape))
            half = a.astype(np.float16)
            if not np.isfinite(half).all():  # NaN / inf, or beyond float16's range: refused now, not at the next load
                raise InputError(file, raw[k], "finite feature values within float16's range (this file cannot be reused: "
                                 "drop --features and encode the frames with `akgvp features build` instead)",
                                 "NaN or inf" if not np.isfinite(a).all() else f"|f| up to {np.abs(a).max():.3g}")
            if out is None:
                out = np.empty((scene.n_states, *a.shape), dtype=np.float16)
            out[s] = half
    return out


def write_feature_store(world, folders: dict[str, Path], encoder, store_dir: str | Path,
                        file_name: str = FEATURE_FILE, progress: bool = True) -> dict[str, str]:
    """Write the public per-state features of ``world``'s scenes as the feature store of ``encoder``.

    Layout and manifests are those of :mod:`akgvp.encoders.store` (``<scene>/image.npy``
    ``(N, C, h, w)`` float16, ``<scene>/manifest.json`` written last), so ``FeatureStore.open``
    reads it as if ``akgvp features build`` had encoded the frames; ``compute`` records
    ``"precomputed:<file>"``. ``encoder`` supplies the description, the expected ``(C, h, w)``
    and f_obj (``objects.npy``, its text side). Returns each scene's status ("written" | "up-to-date").
    """
    from ...encoders import store
    from ...io import atomic_write_json

    store_dir = Path(store_dir)
    for scene in world.scenes:  # every file opens before anything is written
        file = Path(folders[scene.name]) / file_name
        expect_path(file, file_name, "file", "an hdf5 file of one feature map per state key")
        with read_hdf5(file, "an hdf5 file of one feature map per state key"):
            pass
    status = {}
    from ...progress import track

    for scene in track(world.scenes, "savn features", unit="scene", enabled=progress):
        out = store_dir / scene.name
        key = store.scene_key(encoder, scene)
        old = json_or_empty(out / store.MANIFEST)
        if all(old.get(k) == v for k, v in key.items()) and (out / store.IMAGE).is_file():
            status[scene.name] = "up-to-date"
            continue
        image = read_savn_features(folders[scene.name], scene, file_name, tuple(encoder.image_shape))
        out.mkdir(parents=True, exist_ok=True)
        (out / store.MANIFEST).unlink(missing_ok=True)  # incomplete until the manifest is back
        with open(out / store.PARTIAL, "wb") as f:
            np.save(f, image, allow_pickle=False)
        (out / store.PARTIAL).replace(out / store.IMAGE)
        atomic_write_json(out / store.MANIFEST, {**key, "sha256": store.sha256_array(image),
                                                  "built_states": scene.n_states, "compute": f"precomputed:{file_name}"})
        status[scene.name] = "written"
    store.write_objects(encoder, store_dir)  # the store's manifest last: complete only now
    return status
