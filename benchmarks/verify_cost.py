"""What verifying a feature store on load costs (it runs on every load, so it must stay cheap): sha256 + finiteness in one pass.

    python benchmarks/verify_cost.py [STORE_DIR --profile P --world W --data-root R]

Without a store: times :func:`akgvp.encoders.store.verify_array` on a memory-mapped float16 array
of the paper's shape per scene (N states x 2048 x 7 x 7; N = 1,000 ~ 200 MB) and prints MB/s
(page cache warm: the second read). With a store: ``FeatureStore.open`` with and without verify.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np


def _time(fn, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def synthetic(n: int) -> None:
    from akgvp.encoders.store import sha256_array, verify_array

    with tempfile.TemporaryDirectory() as d:
        a = np.lib.format.open_memmap(Path(d) / "image.npy", mode="w+", dtype=np.float16, shape=(n, 2048, 7, 7))
        a[:] = np.random.default_rng(0).standard_normal((1, 2048, 7, 7)).astype(np.float16)
        a.flush()
        r = np.load(Path(d) / "image.npy", mmap_mode="r")
        mb = r.nbytes / 1e6
        t_sha = _time(lambda: sha256_array(r))
        t_all = _time(lambda: verify_array(r))
        print(f"array {r.shape} float16 = {mb:,.0f} MB (page cache warm)")
        print(f"  sha256 only        {t_sha:6.3f} s  {mb / t_sha:8,.0f} MB/s")
        print(f"  sha256 + isfinite  {t_all:6.3f} s  {mb / t_all:8,.0f} MB/s")


def store(path: str, profile: str, world: str, data_root: str | None) -> None:
    from akgvp.encoders.store import FeatureStore
    from akgvp.paths import world_paths
    from akgvp.profiles import get_profile
    from akgvp.scenes.world import World

    names = get_profile(profile).all_scenes()
    w = World.open(world_paths(world, profile, data_root).scenes, names)
    size = sum(f.stat().st_size for f in Path(path).glob("*/image.npy")) / 1e6
    cheap = _time(lambda: FeatureStore.open(path, w, verify=False))
    full = _time(lambda: FeatureStore.open(path, w, verify=True))
    print(f"store {path}: {size:,.1f} MB, {len(names)} scenes")
    print(f"  open (cheap checks)  {cheap:6.3f} s;  open verify=True {full:6.3f} s  (+{full - cheap:.3f} s, {size / max(full - cheap, 1e-9):,.0f} MB/s)")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("store", nargs="?")
    p.add_argument("--profile", default="demo")
    p.add_argument("--world", default="synthetic")
    p.add_argument("--data-root", default=None)
    p.add_argument("--states", type=int, default=1000)
    a = p.parse_args()
    print(f"cpu: {platform.processor() or platform.machine()}  ({__import__('akgvp.provenance').provenance.compute_env()['cpu']})")
    if a.store:
        store(a.store, a.profile, a.world, a.data_root)
    else:
        synthetic(a.states)


if __name__ == "__main__":
    main()
