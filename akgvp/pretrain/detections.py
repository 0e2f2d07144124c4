"""``akgvp detections build``: the learned detector's confidences for every state of a world, once.

The detector reads frames of its own side (:attr:`~.detector.DetectorSpec.input_size`), which the
scenes do not store (they keep the encoders' 64 px): this stage renders each navigation position
at that side from the geometry the scene stores (the renderer is deterministic, the same
function as the corpus's frames, :func:`~.corpus.detector_frames`), runs the network once and
caches ``(N, 22)`` float16 confidences per scene in
``<data>/<world>/<profile>/detections/det-<sha12>/<scene>-<digest12>.npy``. Everything after it
(graphs, runs, the perception report) reads that table through
:class:`~.detector.LearnedDetector`; only the confidences are kept on disk (44 bytes a state).
Scenes run side by side in ``workers`` processes of one torch thread each; a killed build keeps
the scenes it finished.
"""

from __future__ import annotations

import time
from pathlib import Path


def _scene_job(weights: str, cache_root: str, scene_path: str) -> tuple[str, int, bool, dict]:
    """Confidences of one scene into the cache (runs in a worker): ``(name, states, computed, seconds)``."""
    import torch

    from ..scenes.world import open_scene
    from .detector import LearnedDetector

    torch.set_num_threads(1)
    det = LearnedDetector(weights, cache_root)
    scene = open_scene(scene_path)
    hit = det.cached(scene) is not None
    if not hit:
        det.confidences(scene)
    return scene.name, scene.n_states, not hit, dict(det.seconds)


def build_detections(weights: Path, cache_root: Path, scenes_dir: Path, names: list[str], workers: int = 1,
                     on_scene=None) -> dict:
    """Cache the confidences of the scenes ``names`` under ``scenes_dir``; a summary dict
    (states, scenes computed / cached, wall seconds, render and network seconds summed over workers)."""
    from ..scenes.world import World

    world = World.open(scenes_dir, names)  # a missing scene folder is an InputError before any work
    order = sorted(world.scenes, key=lambda s: -s.n_states)  # largest first: the pool ends together
    jobs = [(str(weights), str(cache_root), str(s.path)) for s in order]
    t0 = time.perf_counter()
    results = []
    if workers <= 1 or len(jobs) == 1:
        for job in jobs:
            results.append(_scene_job(*job))
            if on_scene:
                on_scene(results[-1][0])
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            for fut in as_completed([pool.submit(_scene_job, *job) for job in jobs]):
                results.append(fut.result())
                if on_scene:
                    on_scene(results[-1][0])
    return {"scenes": len(results), "states": sum(r[1] for r in results), "computed": sum(r[2] for r in results),
            "wall_s": time.perf_counter() - t0, "render_s": sum(r[3]["render"] for r in results),
            "network_s": sum(r[3]["network"] for r in results)}
