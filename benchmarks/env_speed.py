"""Vectorized ObjectNav env steps/s (goal: >= 200,000 steps/s for 64 episodes on one core).

Usage: python benchmarks/env_speed.py [--profile demo] [--data-root data] [--envs 64] [--seconds 5]
Needs the world built first (`akgvp scenes build --profile demo`).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from akgvp.envs.vec import VecObjectNav  # noqa: E402
from akgvp.paths import world_paths  # noqa: E402
from akgvp.profiles import get_profile  # noqa: E402
from akgvp.scenes.world import World  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="demo")
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    profile = get_profile(args.profile)
    paths = world_paths("synthetic", profile.name, args.data_root)
    t0 = time.perf_counter()
    world = World.open(paths.scenes, profile.scenes("train"))
    _ = world.transitions, world.category_visible, world.nearest_instance_distance
    print(f"world: {len(world.scenes)} train scenes, {world.n_states} states, opened in {time.perf_counter() - t0:.2f} s")
    env = VecObjectNav(world, args.envs, max_steps=30, seed=0)
    env.reset()
    actions = np.random.default_rng(0).integers(0, 6, size=(4096, args.envs))
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < args.seconds:
        for a in actions[:256]:
            env.step(a)
        steps += 256 * args.envs
    dt = time.perf_counter() - t0
    print(f"vectorized env: {steps / dt:,.0f} steps/s ({args.envs} parallel episodes, one core, random actions)")


if __name__ == "__main__":
    main()
