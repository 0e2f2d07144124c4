"""``akgvp scenes collect --backend thor``: record AI2-THOR FloorPlans into scene folders."""

from __future__ import annotations

import argparse

from ...fields import Index, Positive, PositiveFloat, arg
from ...paths import world_paths
from ...profiles import get_profile


def register(scene_sub) -> None:
    p = scene_sub.add_parser(
        "collect", help="collect scenes from a live simulator (AI2-THOR; needs its Unity build)",
        description="Teleport to every reachable position x heading x horizon of each FloorPlan and "
        "write scene folders under <data-root>/thor/<profile>/scenes (resumable per scene).",
    )
    p.add_argument("--backend", choices=["thor"], required=True, help="simulator back end")
    p.add_argument("--profile", default="paper-size", help="profile whose scenes to collect (default: paper-size)")
    p.add_argument("--scenes", nargs="+", default=None, help="only these FloorPlans (default: all of the profile)")
    p.add_argument("--data-root", default=None, help="data root (default: $AKGVP_DATA or ./data)")
    p.add_argument("--settings", default=None, help="YAML file of ThorSettings fields")
    p.add_argument("--platform", choices=["CloudRendering", "Linux64", "OSXIntel64", "auto"], default=None)
    p.add_argument("--grid-size", type=arg(PositiveFloat), default=None, help="metres (default: the profile's)")
    p.add_argument("--fov", type=arg(PositiveFloat), default=None, help="degrees (default 90)")
    p.add_argument("--width", type=arg(Positive), default=None, help="pixels (default: the profile's image size)")
    p.add_argument("--height", type=arg(Positive), default=None, help="pixels (default: the profile's image size)")
    p.add_argument("--x-display", default=None, help="X display for Linux64")
    p.add_argument("--gpu-device", type=arg(Index), default=None, help="GPU index for CloudRendering")
    p.add_argument("--local-executable-path", default=None, help="a Unity build already on disk")
    p.add_argument("--force", action="store_true", help="recollect scenes that exist with other settings")
    p.set_defaults(func=run_collect)


def run_collect(args: argparse.Namespace) -> int:
    from .collect import collect
    from .settings import load_settings

    profile = get_profile(args.profile)
    defaults = {"grid_size": profile.grid_size, "width": profile.image_size, "height": profile.image_size}
    settings = load_settings(
        args.settings, defaults, platform=args.platform, grid_size=args.grid_size, fov=args.fov,
        width=args.width, height=args.height, x_display=args.x_display,
        gpu_device=args.gpu_device, local_executable_path=args.local_executable_path,
    )
    scenes = args.scenes or profile.all_scenes()
    out = world_paths("thor", profile.name, args.data_root).scenes
    done = collect(settings, scenes, out, force=args.force)
    print(f"{len(done)} scenes in {out}")
    return 0
