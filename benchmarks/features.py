"""Feature-store throughput on this machine: whole build vs bare trunk, fp32 vs bf16, unfrozen cost.

    .venv/bin/python benchmarks/features.py                  # clip-rn50 full (RN50, 224x224)
    .venv/bin/python benchmarks/features.py --scale tiny --frames 512
    .venv/bin/python benchmarks/features.py --device cuda --frames 512 --batch 128 --skip-probe

Encodes a temporary world (toy scenes from tests/toys.py at the encoder's input size, written
with the scene contract), so it needs no built world. Random-init weights: throughput does not
depend on the weight values. Prints one ``name: value`` line per figure.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from toys import toy_scene  # noqa: E402

from akgvp.encoders import create_encoder  # noqa: E402
from akgvp.encoders.base import INPUT_SIZE  # noqa: E402
from akgvp.encoders.store import (  # noqa: E402
    BF16_TOLERANCE,
    auto_compute,
    build_scene,
    probe_compute,
    write_objects,
)
from akgvp.scenes.contract import write_scene  # noqa: E402
from akgvp.scenes.world import World  # noqa: E402


def temp_world(root: Path, n_frames: int, size: int) -> World:
    """Toy scenes of 96 states each (size x size frames) until ``n_frames`` states exist."""
    names = [f"FloorPlan{i + 1}" for i in range(max(1, -(-n_frames // 96)))]
    for i, n in enumerate(names):
        scene = toy_scene(n, width=3, depth=2, image=size)
        scene.frames = np.random.default_rng(i).integers(0, 256, scene.frames.shape, dtype=np.uint8)
        write_scene(root / n, scene)
    return World.open(root, names)


def _clocks() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _rates(n: int, start: tuple[float, float]) -> tuple[float, float]:
    """images/s by wall clock and by this process's CPU time (robust to other users' load)."""
    wall, cpu = _clocks()
    return n / (wall - start[0]), n / (cpu - start[1])


def bare_rate(encoder, frames: np.ndarray, batch: int) -> tuple[float, float]:
    """images/s of the trunk body alone on already preprocessed channels_last batches (wall, cpu)."""
    device = encoder.trunk.mean.device
    xs = [encoder.trunk.preprocess(torch.from_numpy(np.array(frames[i : i + batch])).to(device)).contiguous(memory_format=torch.channels_last)
          for i in range(0, len(frames), batch)]
    with torch.inference_mode():
        start = _clocks()
        for x in xs:
            encoder.trunk.body(x)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return _rates(len(frames), start)


def build_rate(world: World, encoder, batch: int) -> dict[str, float]:
    """The build as `akgvp features build` runs it: one-off objects/manifest, then every scene
    (read frames, preprocess, forward, fp16, write, flush, progress, hash, manifest)."""
    with tempfile.TemporaryDirectory(prefix="akgvp-bench-") as d:
        store = Path(d) / "store"
        start = _clocks()
        write_objects(encoder, store)
        one_off = _clocks()
        for s in world.scenes:
            build_scene(s, encoder, store / s.name, batch=batch, compute="fp32")
        loop = _rates(world.n_states, one_off)
        whole = _rates(world.n_states, start)
    return {"whole_wall": whole[0], "whole_cpu": whole[1], "scenes_wall": loop[0], "scenes_cpu": loop[1],
            "one_off_s": one_off[0] - start[0]}


def unfrozen_step(encoder, size: int, batch: int = 16, reps: int = 2) -> tuple[float, float]:
    """Seconds of one forward+backward through the trunk for ``batch`` uint8 frames, and of a frozen forward."""
    trunk = encoder.unfreeze()
    x = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (batch, size, size, 3), dtype=np.uint8))
    trunk(x).mean().backward()  # warm-up
    t = time.perf_counter()
    for _ in range(reps):
        trunk.zero_grad(set_to_none=True)
        trunk(x).mean().backward()
    step = (time.perf_counter() - t) / reps
    with torch.inference_mode():
        t = time.perf_counter()
        trunk(x)
        frozen = time.perf_counter() - t
    return step, frozen


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--encoder", default="clip-rn50")
    ap.add_argument("--scale", choices=("full", "tiny"), default="full")
    ap.add_argument("--frames", type=int, default=64, help="states of the temporary world (rounded up to 96 per scene)")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--skip-probe", action="store_true", help="only the build-vs-bare figures")
    ap.add_argument("--device", default="cpu", help="auto | cpu | cuda[:N] (as `akgvp features build --device`)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    size = INPUT_SIZE[args.scale]
    print(f"machine: {os.cpu_count()} cores, torch {torch.__version__}, threads {args.threads}, load avg {os.getloadavg()[0]:.1f}")
    encoder = create_encoder(args.encoder, "random-init", args.scale)
    encoder.set_channels_last(True)
    device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    encoder.trunk.to(device)
    print(f"device: {device}" + (f" ({torch.cuda.get_device_name(device)})" if device.startswith("cuda") else ""))
    with tempfile.TemporaryDirectory(prefix="akgvp-bench-") as d:
        world = temp_world(Path(d), args.frames, size)
        frames = np.concatenate([np.asarray(s.frames) for s in world.scenes])
        print(f"world: {len(world.scenes)} toy scenes, {world.n_states} frames {size}x{size}, encoder {encoder.tag}, image {encoder.image_shape}")
        bare1 = bare_rate(encoder, frames, args.batch)
        build = build_rate(world, encoder, args.batch)
        bare2 = bare_rate(encoder, frames, args.batch)
    wall, cpu = (bare1[0] + bare2[0]) / 2, (bare1[1] + bare2[1]) / 2
    print(f"bare trunk fp32 channels_last: {wall:.2f} images/s wall (runs {bare1[0]:.2f}, {bare2[0]:.2f}), {cpu:.2f} per CPU-s")
    print(f"whole features build fp32: {build['whole_wall']:.2f} images/s wall = {100 * build['whole_wall'] / wall:.1f}% of bare; "
          f"{build['whole_cpu']:.2f} per CPU-s = {100 * build['whole_cpu'] / cpu:.1f}% (goal >= 90%)")
    print(f"  of which one-off objects.npy (22 prompts through the text tower): {build['one_off_s']:.1f} s; "
          f"scene loop alone: {build['scenes_wall']:.2f} images/s wall = {100 * build['scenes_wall'] / wall:.1f}%, "
          f"{build['scenes_cpu']:.2f} per CPU-s = {100 * build['scenes_cpu'] / cpu:.1f}%")
    if args.skip_probe:
        return
    probe = np.asarray(frames[: min(16, len(frames))])
    encoder.set_channels_last(False)
    contiguous = probe_compute(encoder, probe)
    encoder.set_channels_last(True)
    cl = probe_compute(encoder, probe)
    mode, why = auto_compute(device)
    r = cl["images_per_s"]
    print(f"fp32 contiguous: {contiguous['images_per_s']['fp32']:.2f} images/s; fp32 channels_last: {r['fp32']:.2f}; "
          f"bf16 channels_last: {r['bf16']:.2f} images/s ({len(probe)}-frame probe)")
    print(f"bf16 vs fp32 relative L2 error: {cl['bf16_rel_err']:.2e} (reference {BF16_TOLERANCE:.0e}); `--dtype auto` builds {mode} ({why})")
    step, frozen = unfrozen_step(encoder, size)
    print(f"unfrozen step (16 frames, forward+backward incl. preprocessing): {step:.2f} s; frozen forward of 16: {frozen:.2f} s")


if __name__ == "__main__":
    main()
