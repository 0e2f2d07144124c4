"""``akgvp graph build``: the four room-type knowledge graphs (continuous and discrete, full and
zero-shot) of a world's training scenes, their manifest, pictures, and a zone summary."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..constants import CATEGORIES, ROOM_TYPES, ZERO_SHOT_HELD_OUT
from ..errors import InputError
from ..fields import PositiveFloat, Seed, arg
from ..io import expect_path
from ..paths import world_paths
from ..profiles import get_profile

if TYPE_CHECKING:  # heavy modules (scikit-learn, torch) load only when a command runs
    from ..scenes.world import World
    from .build import BuildResult


def zones_of(value: str | int, profile) -> int:
    """``--zones``: an integer M >= 2, or ``auto`` for the profile's default (:attr:`Profile.zones`)."""
    if str(value) == "auto":
        return profile.zones
    try:
        m = int(value)
    except ValueError:
        raise InputError(None, "--zones", "an integer >= 2 or 'auto'", value) from None
    if m < 2:
        raise InputError(None, "--zones", "an integer >= 2 or 'auto'", value)
    return m


def register(sub) -> None:
    p = sub.add_parser("graph", help="knowledge graphs of the training scenes (paper III-B)")
    gsub = p.add_subparsers(dest="graph_command", metavar="GRAPH_COMMAND", required=True)
    b = gsub.add_parser("build", help="build the per-room-type zone graphs and their pictures")
    b.add_argument("--profile", default="demo", help="world scale: tiny | demo | paper-size")
    b.add_argument("--world", default="synthetic", help="world folder: synthetic | thor | savn")
    b.add_argument("--data-root", default=None, help="data root (default $AKGVP_DATA or ./data)")
    b.add_argument("--encoder", default="clip-rn50", help="encoder whose object features are used")
    b.add_argument("--weights", default="random-init", help="encoder weights: the --weights its feature store was built with (inworld | random-init | a tag | a file)")
    b.add_argument("--scale", default="auto", choices=("auto", "full", "tiny"), help="encoder scale (auto: the profile's)")
    b.add_argument("--zones", default="auto", help="M, K-means zones per room (auto: the profile's; HOZ's 8, tiny 4)")
    b.add_argument("--epsilon", type=arg(PositiveFloat), default=0.5, help="eq. 3 Manhattan threshold in metres")
    b.add_argument("--seed", type=arg(Seed), default=0, help="K-means seed")
    b.add_argument("--out", default=None, help="output folder (default <data>/<world>/<profile>/graphs/<tag>)")
    b.add_argument("--figures", default=None, help="picture folder (default reports/graph/<world>-<profile>/<tag>)")
    b.add_argument("--no-figures", action="store_true", help="skip the pictures")
    b.add_argument("--detector", choices=("oracle", "learned"), default="oracle",
                   help="what reports the goal objects of each view: oracle (ground truth) | learned (`akgvp pretrain detector`)")
    b.add_argument("--detector-weights", default=None, help="learned detector file (default <data>/<world>/<profile>/pretrained/detector.pt)")
    b.set_defaults(func=run_build)


def _object_features(store_dir: Path, encoder: str, weights: str, scale: str, pretrained_dir: Path) -> tuple[np.ndarray, str]:
    """``(22, D)`` object features and the weights stamp: the feature store's ``objects.npy``
    (written by ``akgvp features build``), else the encoder's text features computed here."""
    file = store_dir / "objects.npy"
    if file.is_file():
        try:
            feats = np.load(file, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise InputError(file, "objects", "a (22, D) float32 .npy", str(e)) from None
        if feats.ndim != 2 or feats.shape[0] != len(CATEGORIES) or not np.isfinite(feats).all():
            raise InputError(file, "objects", f"finite ({len(CATEGORIES)}, D) features", feats.shape)
        manifest = store_dir / "manifest.json"
        try:
            meta = json.loads(manifest.read_text()) if manifest.is_file() else {}
        except json.JSONDecodeError as e:
            raise InputError(manifest, f"line {e.lineno}", "valid JSON", e.msg) from None
        stamp = (meta.get("encoder") or {}).get("weights_stamp") or "objects.npy sha256:" + hashlib.sha256(feats.tobytes()).hexdigest()[:16]
        return feats.astype(np.float32), str(stamp)
    import torch

    from ..encoders import create_encoder

    model = create_encoder(encoder, weights, scale, pretrained_dir)
    with torch.no_grad():
        feats = model.encode_categories(list(CATEGORIES))
    return np.asarray(feats.float().cpu().numpy(), dtype=np.float32), str(model.weights_stamp)


def _summary(kind: str, result: BuildResult, object_features: np.ndarray | None) -> None:
    """Print which categories dominate each zone of each room type."""
    from .build import dominant_categories, text_dominant

    for rt, kg in result.graphs.items():
        print(f"[{kind}] {rt}: {len(kg.manifest['scenes'])} rooms, M={kg.n_zones}")
        freq = np.asarray(kg.manifest["zone_category_frequency"])
        near = text_dominant(kg.nodes, object_features) if object_features is not None else None
        for m, top in enumerate(dominant_categories(freq)):
            seen = ", ".join(f"{c} {s:.2f}" for c, s in top) or "(nothing seen)"
            tail = f"   | nearest text: {', '.join(near[m])}" if near else ""
            print(f"  zone {m}: {seen}{tail}")


def _stamp(tag: str) -> str:
    """Provenance for picture titles; random-init encoders are stamped loudly."""
    return f"{tag} (RANDOM-INIT ENCODER)" if tag.endswith("@random-init") else tag


def _draw(kind: str, result: BuildResult, world: World, object_features, fig_dir: Path, tag: str) -> list[Path]:
    from .build import dominant_categories
    from .draw import draw_graph, draw_zones

    out = []
    by_name = {s.name: s for s in world.scenes}
    for rt, kg in result.graphs.items():
        rooms = result.rooms[rt][:3]
        scenes = [by_name[r.scene] for r in rooms]
        if kind == "continuous":
            out.append(draw_zones(scenes, rooms, result.perms[rt][:3], fig_dir / f"zones-{rt}.png",
                                  f"{rt}: zones (colour = aligned zone) — {_stamp(tag)}"))
        top = dominant_categories(np.asarray(kg.manifest["zone_category_frequency"]), k=2)
        labels = [", ".join(c for c, _ in t) or "-" for t in top]
        out.append(draw_graph(kg, labels, fig_dir / f"graph-{kind}-{rt}.png", f"{rt} ({kind}, M={kg.n_zones}) — {_stamp(tag)}"))
    return out


def run_build(args) -> int:
    from rich.progress import Progress

    from ..scenes.world import World
    from .artifact import LEARNED_GRAPHS, save_graphs
    from .build import build_graphs
    from .observe import ground_truth_detector, masked_detector

    profile = get_profile(args.profile)
    args.zones = zones_of(args.zones, profile)
    paths = world_paths(args.world, profile.name, args.data_root)
    scale = profile.encoder_scale if args.scale == "auto" else args.scale
    from ..encoders import encoder_tag

    tag = encoder_tag(args.encoder, args.weights, scale)
    out = Path(args.out) if args.out else paths.graphs(tag + (LEARNED_GRAPHS if args.detector == "learned" else ""))
    fig_dir = Path(args.figures) if args.figures else Path("reports") / "graph" / f"{args.world}-{profile.name}" / tag
    expect_path(out, "--out", "out-dir", "a folder for the graphs")
    if not args.no_figures:
        expect_path(fig_dir, "--figures", "out-dir", "a folder for the pictures")
    obj, stamp = _object_features(paths.features(tag), args.encoder, args.weights, scale, paths.pretrained)
    base_det = None
    if args.detector == "learned":
        from ..pretrain.detector import LearnedDetector, default_detector_weights

        base_det = LearnedDetector(args.detector_weights or default_detector_weights(paths.base), paths.base / "detections")
    world = World.open(paths.scenes, profile.scenes("train"))
    common = {"encoder": tag, "weights_stamp": stamp, "world": args.world, "profile": profile.name,
              "zones": args.zones, "epsilon": args.epsilon, "seed": args.seed,
              "object_features_sha256": hashlib.sha256(obj.tobytes()).hexdigest(),
              "detector": "oracle" if base_det is None else base_det.stamp}
    jobs = [(k, zs) for zs in (False, True) for k in ("continuous", "discrete")]
    with Progress() as bar:
        task = bar.add_task("graph build", total=len(jobs) * len(world.scenes))
        for kind, zero_shot in jobs:
            det = masked_detector(ZERO_SHOT_HELD_OUT, base_det or ground_truth_detector) if zero_shot else base_det
            result = build_graphs(world.scenes, obj, kind=kind, zones=args.zones, epsilon=args.epsilon,
                                  seed=args.seed, detector=det, on_scene=lambda _n: bar.advance(task))
            held = list(ZERO_SHOT_HELD_OUT) if zero_shot else []
            save_graphs(out / "zeroshot" if zero_shot else out, result.graphs, kind, {**common, "held_out": held})
            if not zero_shot:
                bar.console.print(f"wrote {out / kind}")
                _summary(kind, result, obj if kind == "continuous" else None)
                if not args.no_figures:
                    for f in _draw(kind, result, world, obj, fig_dir, tag):
                        bar.console.print(f"wrote {f}")
    missing = [rt for rt in ROOM_TYPES if rt not in result.graphs]
    if missing:
        print(f"note: no training scenes of {missing}; the controller needs all four room types")
    return 0
