"""``akgvp features build|verify``: fill and check the feature store of a world."""

from __future__ import annotations

import argparse
import os
import sys
import time

from ..errors import InputError
from ..fields import Positive, arg


def register(sub) -> None:
    p = sub.add_parser("features", help="encode every frame of a world into the feature store")
    fsub = p.add_subparsers(dest="features_command", metavar="FEATURES_COMMAND", required=True)
    b = fsub.add_parser("build", help="encode all scenes of a profile (resumable, refreshes stale scenes)")
    _common(b)
    b.add_argument("--batch", type=arg(Positive), default=64, help="frames per forward pass (default 64)")
    b.add_argument("--dtype", choices=("auto", "fp32", "bf16"), default="auto",
                   help="compute dtype; auto = bf16 where the hardware has native bf16 (a CPU with AMX, a CUDA device of compute capability 8.0+), else fp32 (docs/encoders.md)")
    b.add_argument("--threads", type=arg(Positive), default=None, help="torch threads (default: all cores)")
    b.add_argument("--deterministic", action="store_true", help="fp32 compute and 1 thread (same as --dtype fp32 --threads 1; docs/harness.md)")
    b.add_argument("--device", default="auto", help="auto (cuda if present, else cpu) | cpu | cuda[:N]")
    b.set_defaults(func=cmd_build)
    v = fsub.add_parser("verify", help="check a built store against the scenes, with full checksums")
    _common(v)
    v.set_defaults(func=cmd_verify)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="demo", help="world scale: tiny | demo | paper-size (default demo)")
    p.add_argument("--world", default="synthetic", help="world folder: synthetic | thor | savn (default synthetic)")
    p.add_argument("--data-root", default=None, help="data root (default $AKGVP_DATA or ./data)")
    p.add_argument("--encoder", default="clip-rn50", help="clip-rn50 | imagenet-rn50 (default clip-rn50)")
    p.add_argument("--weights", required=True, help="inworld (`akgvp pretrain`'s file of this world and profile) | openai | IMAGENET1K_V2 | a local weights file | random-init (explicit only)")
    p.add_argument("--scale", choices=("auto", "full", "tiny"), default="auto", help="encoder size (auto: the profile's)")


def _open(args):
    from ..paths import world_paths
    from ..profiles import get_profile
    from ..scenes.world import World
    from . import create_encoder

    profile = get_profile(args.profile)
    paths = world_paths(args.world, profile.name, args.data_root)
    world = World.open(paths.scenes, profile.all_scenes())
    scale = profile.encoder_scale if args.scale == "auto" else args.scale
    encoder = create_encoder(args.encoder, args.weights, scale, paths.pretrained)
    if encoder.is_random_init:
        print(f"WARNING: RANDOM-INIT weights for {encoder.tag}: the features carry no pretraining; "
              "every artifact downstream is stamped 'random-init'.", file=sys.stderr)
    return world, encoder, paths.features(encoder.tag)


def cmd_build(args) -> int:
    import torch
    from rich import progress as rp

    from .store import auto_compute, build_scene, record_compute, write_objects

    if getattr(args, "deterministic", False):
        args.dtype, args.threads = "fp32", 1
    torch.set_num_threads(args.threads or os.cpu_count() or 1)
    world, encoder, store_dir = _open(args)
    device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    try:
        encoder.trunk.to(device)
    except (RuntimeError, AssertionError) as e:
        raise InputError(None, "--device", "an available torch device", f"{args.device}: {e}") from None
    encoder.set_channels_last(True)
    compute, reason = auto_compute(device) if args.dtype == "auto" else (args.dtype, f"--dtype {args.dtype}")
    print(f"features: {encoder.tag} -> {store_dir}; {device} compute {compute} ({reason})", file=sys.stderr)
    write_objects(encoder, store_dir)
    t0, status = time.perf_counter(), {}
    columns = (rp.TextColumn("{task.description}"), rp.BarColumn(), rp.MofNCompleteColumn(), rp.TimeRemainingColumn())
    with rp.Progress(*columns, transient=False) as bar:
        task = bar.add_task("encoding frames", total=world.n_states)
        for i, scene in enumerate(world.scenes):
            bar.update(task, description=f"encoding {scene.name}")
            status[scene.name] = build_scene(
                scene, encoder, store_dir / scene.name, batch=args.batch, compute=compute,
                on_batch=lambda _n, rows, base=int(world.offsets[i]): bar.update(task, completed=base + rows),
            )
            bar.update(task, completed=int(world.offsets[i + 1]))
    record_compute(store_dir, reason)
    counts = {k: sum(v == k for v in status.values()) for k in ("built", "resumed", "up-to-date")}
    print(f"features: {world.n_states} states in {len(status)} scenes {counts}, {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


def cmd_verify(args) -> int:
    from .store import FeatureStore

    world, _, store_dir = _open(args)
    store = FeatureStore.open(store_dir, world, verify=True)
    print(f"features ok: {store_dir} ({len(world.scenes)} scenes, {world.n_states} states, image {store.image_shape}, "
          f"objects {tuple(store.object_features.shape)}, weights {store.weights_stamp})")
    return 0
