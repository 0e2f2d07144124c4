"""Feature store: store == fresh forward, resume == uninterrupted, stale and corrupt detection, CLI."""

from __future__ import annotations

import json
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest
import torch
from toys import toy_scene

from akgvp.cli import main
from akgvp.encoders import create_encoder
from akgvp.encoders.store import IMAGE, MANIFEST, PARTIAL, PROGRESS, FeatureStore, build_store
from akgvp.errors import InputError
from akgvp.paths import world_paths
from akgvp.profiles import get_profile
from akgvp.scenes.contract import write_scene
from akgvp.scenes.world import World

torch.set_num_threads(1)
NAMES = ["FloorPlan1", "FloorPlan2"]


@pytest.fixture(scope="module")
def encoder():
    return create_encoder("clip-rn50", "random-init", "tiny")


def make_world(root, names=NAMES, image=16, seed=0) -> World:
    for i, n in enumerate(names):
        scene = toy_scene(n, width=3 + i % 2, depth=2, image=image)
        scene.frames = np.random.default_rng((seed, i)).integers(0, 256, scene.frames.shape, dtype=np.uint8)
        write_scene(root / n, scene)
    return World.open(root, names)


@pytest.fixture
def world(tmp_path):
    return make_world(tmp_path / "scenes")


def store_bytes(store_dir, names=NAMES) -> dict[str, bytes]:
    files = ["objects.npy", MANIFEST] + [f"{n}/{f}" for n in names for f in (IMAGE, MANIFEST)]
    return {f: (store_dir / f).read_bytes() for f in files}


def test_store_equals_fresh_forward(tmp_path, world, encoder):
    status = build_store(world, encoder, tmp_path / "store", batch=32)
    assert status == {n: "built" for n in NAMES}
    store = FeatureStore.open(tmp_path / "store", world, verify=True)
    assert store.image_shape == (512, 2, 2) and store.object_features.shape == (22, 1024)
    img = store.scene("FloorPlan2").image
    assert isinstance(img, np.memmap) and img.dtype == np.float16 and not img.flags.writeable
    g = np.array([0, 95, 96, 97, world.n_states - 1, 5])
    got = store.gather(g)
    assert got.shape == (6, 512, 2, 2) and got.dtype == np.float16
    for row, gs in zip(got, g, strict=True):
        i, s = world.local(int(gs))
        fresh = encoder.encode_images(world.scenes[i].frames[s : s + 1])[0].numpy()
        np.testing.assert_allclose(row.astype(np.float32), fresh, rtol=1e-3, atol=1e-7)
    assert store.gather(g.reshape(2, 3)).shape == (2, 3, 512, 2, 2)
    np.testing.assert_array_equal(store.object_features, encoder.encode_categories().numpy())
    assert store.manifest["encoder"]["weights_stamp"] == "random-init"
    with pytest.raises(IndexError):
        store.gather(np.array([world.n_states]))


class Interrupt(Exception):
    pass


def crash_after(n: int):
    """An ``on_batch`` callback that raises :class:`Interrupt` at its n-th call."""
    calls = []

    def on_batch(name, rows):
        calls.append((name, rows))
        if len(calls) == n:
            raise Interrupt

    return on_batch


def test_resume_after_interruption_is_identical(tmp_path, world, encoder):
    build_store(world, encoder, tmp_path / "full", batch=16)
    crash_after_3 = crash_after(3)
    with pytest.raises(Interrupt):
        build_store(world, encoder, tmp_path / "cut", batch=16, on_batch=crash_after_3, checkpoint_s=0)
    cut = tmp_path / "cut" / "FloorPlan1"
    assert (cut / PARTIAL).is_file() and (cut / PROGRESS).is_file() and not (cut / MANIFEST).exists()
    with pytest.raises(InputError, match="interrupted"):
        FeatureStore.open(tmp_path / "cut", world)
    resumed = []
    status = build_store(world, encoder, tmp_path / "cut", batch=16, on_batch=lambda n, r: resumed.append((n, r)))
    assert status == {"FloorPlan1": "resumed", "FloorPlan2": "built"}
    assert resumed[0] == ("FloorPlan1", 64)  # continued after the 3 durable batches
    assert store_bytes(tmp_path / "cut") == store_bytes(tmp_path / "full")
    assert not (cut / PARTIAL).exists() and not (cut / PROGRESS).exists()
    assert build_store(world, encoder, tmp_path / "cut") == {n: "up-to-date" for n in NAMES}


def test_changed_scene_invalidates_its_features(tmp_path, world, encoder):
    store_dir = tmp_path / "store"
    build_store(world, encoder, store_dir, batch=64)
    kept = (store_dir / "FloorPlan1" / IMAGE).stat().st_ino
    changed = make_world(tmp_path / "scenes", names=["FloorPlan2"], seed=1)
    world2 = World.open(tmp_path / "scenes", NAMES)
    assert world2.scenes[1].digest == changed.scenes[0].digest != world.scenes[1].digest
    with pytest.raises(InputError, match="scene_digest"):
        FeatureStore.open(store_dir, world2)
    assert build_store(world2, encoder, store_dir) == {"FloorPlan1": "up-to-date", "FloorPlan2": "built"}
    assert (store_dir / "FloorPlan1" / IMAGE).stat().st_ino == kept
    store = FeatureStore.open(store_dir, world2, verify=True)
    fresh = encoder.encode_images(world2.scenes[1].frames[:2]).numpy()
    np.testing.assert_allclose(store.scene("FloorPlan2").image[:2].astype(np.float32), fresh, rtol=1e-3, atol=1e-7)


def test_changed_encoder_is_rebuilt_not_reused(tmp_path, world, encoder):
    store_dir = tmp_path / "store"
    build_store(world, encoder, store_dir)
    other = create_encoder("imagenet-rn50", "random-init", "tiny")
    assert build_store(world, other, store_dir) == {n: "built" for n in NAMES}
    store = FeatureStore.open(store_dir, world)
    assert store.image_shape == (2048, 2, 2) and store.object_features.shape == (22, 22)
    assert store.encoder_tag == "imagenet-rn50-tiny@random-init"


def test_truncated_or_corrupt_feature_file_is_a_clear_error(tmp_path, world, encoder):
    store_dir = tmp_path / "store"
    build_store(world, encoder, store_dir)
    f = store_dir / "FloorPlan2" / IMAGE
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated") as e:
        FeatureStore.open(store_dir, world)
    assert str(f) in str(e.value)
    assert build_store(world, encoder, store_dir) == {"FloorPlan1": "up-to-date", "FloorPlan2": "built"}
    data = f.read_bytes()
    f.write_bytes(data[:-2] + bytes([data[-2] ^ 0xFF, data[-1]]))
    FeatureStore.open(store_dir, world, verify=False)  # cheap checks pass ...
    with pytest.raises(InputError, match="sha256"):
        FeatureStore.open(store_dir, world)  # ... the full checksum (the default on load) does not
    (store_dir / "objects.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(InputError, match="objects.npy"):
        FeatureStore.open(store_dir, world)


def test_cli_build_and_verify(tmp_path, capsys):
    profile = get_profile("tiny")
    paths = world_paths("synthetic", "tiny", tmp_path)
    make_world(paths.scenes, names=profile.all_scenes(), image=8)
    argv = ["--profile", "tiny", "--data-root", str(tmp_path), "--encoder", "clip-rn50", "--weights", "random-init"]
    assert main(["features", "build", *argv, "--dtype", "fp32", "--batch", "128", "--threads", "1"]) == 0
    err = capsys.readouterr().err
    assert "RANDOM-INIT" in err and "built" in err
    assert main(["features", "verify", *argv]) == 0
    assert "features ok" in capsys.readouterr().out
    assert main(["features", "build", *argv, "--threads", "1"]) == 0  # --dtype auto: the fp32 store stays
    assert "'up-to-date': 16" in capsys.readouterr().err
    manifest = json.loads((paths.features("clip-rn50-tiny@random-init") / "manifest.json").read_text())
    assert manifest["compute"] == "fp32" and manifest["compute_reason"] == "--dtype fp32"
    bad = ["features", "build", "--profile", "tiny", "--data-root", str(tmp_path), "--weights", str(tmp_path / "x.pt")]
    assert main(bad) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "x.pt" in err


def test_bf16_build_over_an_fp32_partial_build_restarts(tmp_path, encoder):
    """A partial fp32 build must not be continued in bf16 (one file would mix two compute modes):
    the bf16 build starts from row 0 and ends byte-identical to a clean bf16 build (one scene)."""
    world = make_world(tmp_path / "scenes", names=NAMES[:1])
    build_store(world, encoder, tmp_path / "clean", batch=16, compute="bf16")
    with pytest.raises(Interrupt):
        build_store(world, encoder, tmp_path / "cut", batch=16, compute="fp32", on_batch=crash_after(3), checkpoint_s=0)
    assert json.loads((tmp_path / "cut/FloorPlan1" / PROGRESS).read_text())["done"] == 48
    rows = []
    status = build_store(world, encoder, tmp_path / "cut", batch=16, compute="bf16", on_batch=lambda n, r: rows.append((n, r)))
    assert status == {"FloorPlan1": "built"}
    assert rows[0] == ("FloorPlan1", 16)  # restarted at row 0, not at the 48 fp32 rows
    assert json.loads((tmp_path / "cut/FloorPlan1" / MANIFEST).read_text())["compute"] == "bf16"
    assert store_bytes(tmp_path / "cut", NAMES[:1]) == store_bytes(tmp_path / "clean", NAMES[:1])


def test_dtype_auto_is_what_the_cpu_has_never_a_timing():
    from akgvp.encoders.store import auto_compute

    assert auto_compute("cpu", {"avx2", "amx_bf16", "amx_tile"})[0] == "bf16"
    mode, reason = auto_compute("cpu", {"avx2", "avx512f"})
    assert mode == "fp32" and "amx_bf16" in reason


def test_the_same_build_under_different_load_gives_byte_identical_stores(tmp_path, monkeypatch):
    """``features build --dtype auto`` twice, once with fp32 and once with bf16 running slower
    (another job on the cores): the same mode, the same bytes, the mode and why in the manifest."""
    import time

    from akgvp.encoders import base
    from akgvp.encoders.store import auto_compute

    monkeypatch.setattr("akgvp.machine.cpu_flags", lambda: {"avx2"})
    real, names = base.Encoder.encode_images, get_profile("tiny").all_scenes()
    stores = []
    for slowed in ("fp32", "bf16"):
        calls = []

        def loaded(self, frames, dtype="fp32", _slowed=slowed, _calls=calls):
            t, out = time.perf_counter(), real(self, frames, dtype)
            _calls.append(dtype)
            if dtype == _slowed and len(_calls) <= 4:  # the load is there while the build starts
                time.sleep(4 * (time.perf_counter() - t) + 0.02)
            return out

        monkeypatch.setattr(base.Encoder, "encode_images", loaded)
        root = tmp_path / slowed
        make_world(world_paths("synthetic", "tiny", root).scenes, names=names, image=8)
        argv = ["--profile", "tiny", "--data-root", str(root), "--weights", "random-init", "--device", "cpu"]
        assert main(["features", "build", *argv, "--threads", "1", "--batch", "512"]) == 0
        store = world_paths("synthetic", "tiny", root).features("clip-rn50-tiny@random-init")
        stores.append({str(f.relative_to(store)): f.read_bytes() for f in sorted(store.rglob("*")) if f.is_file()})
    assert stores[0] == stores[1]
    manifest = json.loads(stores[0]["manifest.json"])
    assert manifest["compute"] == auto_compute("cpu", {"avx2"})[0] == "fp32" and "amx_bf16" in manifest["compute_reason"]
