"""``akgvp scenes import --format savn PATH`` and ``akgvp scenes export --format savn``."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from ...errors import InputError
from ...fields import PositiveFloat, arg
from ...io import expect_path
from ...paths import world_paths
from ...profiles import get_profile
from ...progress import track
from .format import GRAPH_FILE


def register(scene_sub) -> None:
    p = scene_sub.add_parser(
        "import", help="import the public SAVN/HOZ offline data (Scene_Data) as scene folders",
        description="Read PATH (a Scene_Data folder of FloorPlan folders, or one scene folder) and write "
        "scene folders under <data-root>/savn/<profile>/scenes.",
    )
    p.add_argument("path", help="Scene_Data folder or one scene folder")
    p.add_argument("--format", choices=["savn"], required=True, help="offline data format")
    p.add_argument("--profile", default="paper-size", help="profile: its scenes are imported (default: paper-size)")
    p.add_argument("--scenes", nargs="+", default=None, help="only these scene folders")
    p.add_argument("--all", action="store_true", help="every scene folder under PATH, not only the profile's")
    p.add_argument("--data-root", default=None, help="data root (default: $AKGVP_DATA or ./data)")
    p.add_argument("--visible-map", default=None, help="visibility file (default: visible_object_map_1.5.json)")
    p.add_argument("--horizons", choices=["reject", "drop"], default="reject",
                   help="data with horizons other than 0/30: reject (default) or drop those views")
    p.add_argument("--incomplete", choices=["reject", "drop"], default="reject",
                   help="grid points lacking some of their 16 views: reject (default) or drop them")
    p.add_argument("--room-type", default=None, help="room type for folders not named FloorPlanN")
    p.add_argument("--grid-size", type=arg(PositiveFloat), default=None, help="grid step in metres (default: inferred)")
    p.add_argument("--force", action="store_true", help="re-import scenes already imported")
    p.add_argument("--features", default=None, metavar="FILE",
                   help="also reuse this per-state feature hdf5 of each folder (e.g. clip_featuremap.hdf5) "
                   "as the feature store instead of encoding the frames")
    p.add_argument("--encoder", default="clip-rn50", help="encoder the features came from (default: clip-rn50)")
    p.add_argument("--weights", default="openai", help="its weights, for the manifest and f_obj (default: openai)")
    p.set_defaults(func=run_import)

    e = scene_sub.add_parser(
        "export", help="write scenes in the public SAVN/HOZ offline format",
        description="Export scene folders of a world (or given scene folders) as SAVN/HOZ scene folders.",
    )
    e.add_argument("--format", choices=["savn"], required=True, help="offline data format")
    e.add_argument("--out", required=True, help="output Scene_Data folder (one folder per scene)")
    e.add_argument("--world", default="synthetic", help="world to export (default: synthetic)")
    e.add_argument("--profile", default="demo", help="profile of the world (default: demo)")
    e.add_argument("--scenes", nargs="+", default=None, help="only these scenes (default: the profile's)")
    e.add_argument("--scene-dir", nargs="+", default=None, help="export these scene folders instead")
    e.add_argument("--data-root", default=None, help="data root (default: $AKGVP_DATA or ./data)")
    e.set_defaults(func=run_export)


def scene_folders(path: Path) -> dict[str, Path]:
    """name -> folder of every scene folder at or directly under ``path`` (those with graph.json)."""
    expect_path(path, "path", "dir", "a Scene_Data folder or a scene folder")
    if (path / GRAPH_FILE).is_file():
        return {path.name.removesuffix("_physics"): path}
    found = {d.name.removesuffix("_physics"): d for d in sorted(path.iterdir()) if (d / GRAPH_FILE).is_file()}
    if not found:
        raise InputError(path, GRAPH_FILE, "scene folders holding grid.json, graph.json, visible_object_map*.json", "none")
    return found


def _chosen(found: dict[str, Path], args: argparse.Namespace) -> list[str]:
    if args.scenes:
        missing = [n for n in args.scenes if n not in found]
        if missing:
            raise InputError(args.path, "scenes", f"scene folders {missing}", "missing")
        return list(args.scenes)
    if args.all or len(found) == 1:
        return list(found)
    names = [n for n in get_profile(args.profile).all_scenes() if n in found]
    if not names:
        raise InputError(args.path, "scenes", f"scene folders of profile {args.profile!r} (or --all)", "none")
    skipped = sorted(set(found) - set(names))
    if skipped:
        print(f"note: {len(skipped)} scene folder(s) under {args.path} are not in profile {args.profile!r} and are "
              f"not imported: {', '.join(skipped)} (use --all or --scenes to import them)", file=sys.stderr)
    return names


def run_import(args: argparse.Namespace) -> int:
    from ..contract import META_FILE, write_scene
    from .format import import_savn

    found = scene_folders(Path(args.path))
    out = world_paths("savn", get_profile(args.profile).name, args.data_root).scenes
    names = [n for n in _chosen(found, args) if args.force or not (out / n / META_FILE).is_file()]
    for name in track(names, "import savn", unit="scene"):
        scratch = out / f".{name}.scratch"
        try:
            scene = import_savn(found[name], room_type=args.room_type, visible_map=args.visible_map,
                                horizons=args.horizons, incomplete=args.incomplete, grid_size=args.grid_size, scratch=scratch)
            write_scene(out / name, scene)
            if scene.grid_size != get_profile(args.profile).grid_size:
                print(f"note: {name} has a {scene.grid_size} m grid; profile {args.profile!r} assumes "
                           f"{get_profile(args.profile).grid_size} m (paper-size matches the public data)", file=sys.stderr)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    print(f"imported {len(names)} scenes into {out}")
    if args.features:
        _import_features(args, found, out)
    return 0


def _import_features(args: argparse.Namespace, found: dict[str, Path], scenes_dir: Path) -> None:
    from ...encoders import create_encoder
    from ..world import World
    from .features import write_feature_store

    names = _chosen(found, args)
    world = World.open(scenes_dir, names)
    paths = world_paths("savn", get_profile(args.profile).name, args.data_root)
    encoder = create_encoder(args.encoder, args.weights, get_profile(args.profile).encoder_scale, paths.pretrained)
    if args.weights == "random-init":
        print(f"warning: the public feature maps of {args.features} come from a pretrained CLIP, but --weights random-init "
              "gives f_obj a RANDOM text tower that is not aligned with them (pass --weights openai or a weights file)",
              file=sys.stderr)
    store_dir = paths.features(encoder.tag)
    status = write_feature_store(world, {n: found[n] for n in names}, encoder, store_dir, args.features)
    print(f"features of {sum(v == 'written' for v in status.values())} scenes written to {store_dir}")


def run_export(args: argparse.Namespace) -> int:
    from ..contract import load_scene
    from .format import export_savn

    if args.scene_dir:
        dirs = [Path(d) for d in args.scene_dir]
    else:
        base = world_paths(args.world, get_profile(args.profile).name, args.data_root).scenes
        dirs = [base / n for n in (args.scenes or get_profile(args.profile).all_scenes())]
    out = expect_path(args.out, "--out", "out-dir", "a Scene_Data folder to write (one folder per scene)")
    for d in track(dirs, "export savn", unit="scene"):
        scene = load_scene(d)
        export_savn(scene, out / scene.name)
    print(f"exported {len(dirs)} scenes to {out}")
    return 0
