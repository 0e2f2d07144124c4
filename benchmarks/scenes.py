"""Scene figures: synthetic scenes built per minute (demo profile), states per scene, and the
time to open a scene (``load_scene``; ``open_scene`` cached second call).

    .venv/bin/python benchmarks/scenes.py [--scenes FloorPlan1 FloorPlan201 ...] [--workers 1]

Builds into a temporary data root (nothing under ./data is touched) and prints the figures.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from akgvp.paths import world_paths
from akgvp.scenes.contract import load_scene
from akgvp.scenes.synthetic.build import build_world
from akgvp.scenes.world import open_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="demo")
    ap.add_argument("--scenes", nargs="+", default=["FloorPlan1", "FloorPlan201", "FloorPlan301", "FloorPlan401"])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=20, help="timed opens per scene")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as root:
        t0 = time.perf_counter()
        res = build_world(args.profile, root, names=args.scenes, workers=args.workers, progress=False)
        dt = time.perf_counter() - t0
        print(f"profile {args.profile}: {len(res)} scenes built in {dt:.1f} s with {args.workers} worker(s) "
              f"= {60 * len(res) / dt:.1f} scenes/min")
        for name, _, n in res:
            print(f"  {name}: {n} states ({n // 16} positions)")
        print(f"  mean {np.mean([r[2] for r in res]):.0f} states per scene")
        base = world_paths("synthetic", args.profile, root).scenes
        for name in args.scenes:
            path = base / name
            t = time.perf_counter()
            for _ in range(args.repeat):
                load_scene(path)
            t_load = (time.perf_counter() - t) / args.repeat
            open_scene(path)
            t = time.perf_counter()
            for _ in range(args.repeat):
                open_scene(path)
            t_open = (time.perf_counter() - t) / args.repeat
            t = time.perf_counter()
            load_scene(path, verify=True)
            t_verify = time.perf_counter() - t
            print(f"  open {name}: load_scene {1e3 * t_load:.2f} ms, open_scene (cached) {1e3 * t_open:.3f} ms, "
                  f"load_scene(verify=True) {1e3 * t_verify:.0f} ms")


if __name__ == "__main__":
    main()
