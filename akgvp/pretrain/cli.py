"""``akgvp corpus build``, ``akgvp pretrain clip|imagenet|detector`` (resumable) and ``akgvp
detections build`` (the learned detector's confidences for every state of the world)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..fields import Index, Positive, PositiveFloat, Seed, arg
from ..io import expect_path

#: Steps and batch of each pre-training per profile (tiny: the tests, seconds).
STEPS = {"tiny": {"clip": 12, "imagenet": 12, "detector": 12},
         "demo": {"clip": 300, "imagenet": 150, "detector": 800}}
#: AdamW learning rate of each pre-training. The detector's lr, steps and network (:data:`DETECTOR`)
#: were chosen on its held-out corpus scenes' mean AP: docs/encoders.md, benchmarks/detector_variants.py.
LR = {"clip": 1e-3, "imagenet": 1e-3, "detector": 2e-3}
BATCH = {"tiny": 64, "demo": 128}
FULL_STEPS, FULL_BATCH = {"clip": 5000, "imagenet": 5000, "detector": 5000}, 256
WEIGHT_NAMES = {"clip": "clip-rn50", "imagenet": "imagenet-rn50", "detector": "detector"}


def detector_spec(profile: str, size: int | None = None):
    """The learned detector of ``profile`` (:class:`~.detector.DetectorSpec`), reading frames of
    side ``size`` (default: the profile's): the demo's network, side, sampling and start chosen on
    the corpus's held-out scenes' mean AP (docs/encoders.md), its thresholds at max F0.5 (chosen on
    the validation episodes of AKGVP (Base) and (CI) against F1: docs/encoders.md), the tiny
    profile's the same; paper-size: at its 224 px, from a random start (its ImageNet encoder is the
    full RN50, not the detector's trunk)."""
    from .detector import DetectorSpec

    demo = DetectorSpec(input_size=64, stem="resnet", head="fpn", sampling="repeat-factor", init="imagenet", threshold_beta=0.5)
    spec = {"tiny": demo, "demo": demo}.get(profile, demo.model_copy(update={"input_size": 224, "init": "random"}))
    return spec if size is None else DetectorSpec.model_validate({**spec.model_dump(), "input_size": size})


def register(sub) -> None:
    c = sub.add_parser("corpus", help="the pre-training corpus: scenes no navigation split uses, labelled")
    csub = c.add_subparsers(dest="corpus_command", metavar="CORPUS_COMMAND", required=True)
    b = csub.add_parser("build", help="render and label the corpus scenes (resumable)")
    _world_args(b)
    b.add_argument("--per-type", type=arg(Positive), default=None, help="corpus scenes per room type (default: the profile's)")
    b.add_argument("--seed", type=arg(Seed), default=0, help="world seed (the navigation world's)")
    b.add_argument("--detector-size", type=arg(Index), default=None,
                   help="side of the detector's frames, rendered at it (default: the profile's detector's; 0: none)")
    b.add_argument("--detector-per-type", type=arg(Positive), default=None,
                   help="detector corpus scenes per room type (default: the profile's, more than the encoders')")
    b.add_argument("--workers", type=arg(Positive), default=None, help="processes (default 2 for demo/paper-size, 1 for tiny)")
    b.set_defaults(func=cmd_corpus)

    p = sub.add_parser("pretrain", help="pre-train an encoder or the detector on the corpus (in-world weights)")
    psub = p.add_subparsers(dest="pretrain_command", metavar="PRETRAIN_COMMAND", required=True)
    for kind, text in (("clip", "open_clip CLIP, contrastive (ClipLoss) on frame captions"),
                       ("imagenet", "torchvision ResNet, multi-label classification of the categories in view"),
                       ("detector", "the navigators' detector: per-category confidence of 'visible within 1.5 m'")):
        q = psub.add_parser(kind, help=text)
        _world_args(q)
        q.add_argument("--steps", type=arg(Positive), default=None, help="optimisation steps (default: the profile's)")
        q.add_argument("--batch", type=arg(Positive), default=None, help="frames per step (default: the profile's)")
        q.add_argument("--lr", type=arg(PositiveFloat), default=LR[kind], help=f"AdamW learning rate (default {LR[kind]:g})")
        q.add_argument("--seed", type=arg(Seed), default=0, help="batch-order seed")
        q.add_argument("--out", default=None, help=f"weights file (default <data>/<world>/<profile>/pretrained/{WEIGHT_NAMES[kind]}[-tiny].pt)")
        q.add_argument("--threads", type=arg(Positive), default=None, help="torch threads (default: every core; a resumed run keeps its own)")
        q.add_argument("--device", default="auto", help="auto (cuda if present, else cpu) | cpu | cuda[:N]")
        if kind == "detector":
            q.add_argument("--size", type=arg(Positive), default=None,
                           help="side of its frames (a corpus/detector-<size>px must exist; default: the profile's detector's)")
            q.add_argument("--init-weights", default=None,
                           help="ImageNet encoder file its trunk starts from when its spec's init is imagenet "
                                "(default: the in-world one, <data>/<world>/<profile>/pretrained/imagenet-rn50[-tiny].pt)")
        q.set_defaults(func=cmd_pretrain, kind=kind)
    r = psub.add_parser("report", help="reports/<profile>/perception.md|json: probes, CLIP retrieval and the detector on the test scenes")
    _world_args(r)
    r.add_argument("--clip-weights", nargs="+", default=["random-init", "inworld"], help="CLIP weights to compare, each with its feature store built (default: random-init inworld)")
    r.add_argument("--imagenet-weights", nargs="+", default=["random-init", "inworld"], help="ImageNet weights to compare (default: random-init inworld)")
    r.add_argument("--detector-weights", default=None, help="learned detector file (default: <data>/<world>/<profile>/pretrained/detector.pt)")
    r.add_argument("--out", default=None, help="folder of perception.md and perception.json (default reports/<profile>)")
    r.set_defaults(func=cmd_report)

    d = sub.add_parser("detections", help="the learned detector's confidences of every state of the world (cached)")
    dsub = d.add_subparsers(dest="detections_command", metavar="DETECTIONS_COMMAND", required=True)
    db = dsub.add_parser("build", help="render every state at the detector's side, run it once, cache the confidences")
    _world_args(db)
    db.add_argument("--detector-weights", default=None, help="detector file (default: <data>/<world>/<profile>/pretrained/detector.pt)")
    db.add_argument("--workers", type=arg(Positive), default=None, help="processes (default 2 for demo/paper-size, 1 for tiny)")
    db.set_defaults(func=cmd_detections)


def _world_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="demo", help="world scale: tiny | demo | paper-size (default demo)")
    p.add_argument("--world", default="synthetic", help="world folder (the corpus is always synthetic)")
    p.add_argument("--data-root", default=None, help="data root (default $AKGVP_DATA or ./data)")
    p.add_argument("--scale", choices=("auto", "full", "tiny"), default="auto", help="encoder size (auto: the profile's)")


def _resolve(args):
    from ..encoders.base import INPUT_SIZE
    from ..paths import world_paths
    from ..profiles import get_profile

    profile = get_profile(args.profile)
    scale = profile.encoder_scale if args.scale == "auto" else args.scale
    base = world_paths(args.world, profile.name, args.data_root).base
    return profile, scale, base, INPUT_SIZE[scale]


def default_weights(base: Path, kind: str, scale: str) -> Path:
    """``<base>/pretrained/clip-rn50-tiny.pt``: the file that ``--weights inworld`` reads;
    ``detector.pt`` for the detector (one per world and profile)."""
    from ..encoders.base import pretrained_file

    if kind == "detector":
        return Path(base) / "pretrained" / "detector.pt"
    return pretrained_file(Path(base) / "pretrained", WEIGHT_NAMES[kind], scale)


def _workers(given: int | None, profile) -> int:
    import os

    return given or (1 if profile.name == "tiny" else min(2, os.cpu_count() or 1))


def cmd_corpus(args) -> int:
    import time

    from ..progress import step_bar
    from .corpus import (
        DETECTOR_SCENES_PER_TYPE,
        build_corpus,
        corpus_dir,
        corpus_scene_names,
        detector_corpus_dir,
    )

    profile, _scale, base, size = _resolve(args)
    det = detector_spec(profile.name).input_size if args.detector_size is None else args.detector_size
    det_per_type = args.detector_per_type or DETECTOR_SCENES_PER_TYPE.get(profile.name, 2)
    workers = _workers(args.workers, profile)
    parts = [(size, args.per_type, False, corpus_dir(base, size))]
    if det:
        parts.append((det, det_per_type, True, detector_corpus_dir(base, det)))
    t0 = time.perf_counter()
    for side, per_type, detector, folder in parts:
        names = corpus_scene_names(profile.name, per_type)
        bar = step_bar(len(names), 0, f"corpus ({profile.name}, {folder.name})", unit="scene")
        t = time.perf_counter()
        try:
            status = build_corpus(base, profile.name, side, args.seed, per_type, on_scene=lambda _n, b=bar: b.update(),
                                  workers=workers, detector=detector)
        finally:
            bar.close()
        counts = {k: sum(v == k for v in status.values()) for k in ("built", "up-to-date")}
        print(f"corpus: {len(names)} scenes {counts} -> {folder} in {time.perf_counter() - t:.1f} s", file=sys.stderr)
    print(f"corpus: done in {time.perf_counter() - t0:.1f} s ({workers} workers)", file=sys.stderr)
    return 0


def cmd_detections(args) -> int:
    from ..errors import InputError
    from ..paths import world_paths
    from ..progress import step_bar
    from .detections import build_detections
    from .detector import LearnedDetector, default_detector_weights

    profile, _scale, base, _size = _resolve(args)
    paths = world_paths(args.world, profile.name, args.data_root)
    weights = Path(args.detector_weights) if args.detector_weights else default_detector_weights(base)
    det = LearnedDetector(weights, base / "detections")  # a missing / foreign file: InputError before any work
    if det.cache_root is None:
        raise InputError(weights, "detections", "a cache folder", None)
    names = profile.all_scenes()
    workers = _workers(args.workers, profile)
    bar = step_bar(len(names), 0, f"detections ({profile.name}, {det.input_size}px)", unit="scene")
    try:
        r = build_detections(weights, base / "detections", paths.scenes, names, workers, on_scene=lambda _n: bar.update())
    finally:
        bar.close()
    print(f"detections: {r['scenes']} scenes ({r['computed']} computed), {r['states']} states at {det.input_size} px -> "
          f"{det.cache_root} in {r['wall_s']:.1f} s ({workers} workers; summed over them: render {r['render_s']:.1f} s, "
          f"network {r['network_s']:.1f} s)", file=sys.stderr)
    return 0


def cmd_pretrain(args) -> int:
    import torch

    from ..errors import InputError
    from .corpus import corpus_dir, detector_corpus_dir, load_corpus
    from .loop import LoopConfig

    profile, scale, base, size = _resolve(args)
    table = STEPS.get(profile.name, FULL_STEPS) if scale == "tiny" else FULL_STEPS
    steps = args.steps or table[args.kind]
    batch = args.batch or (BATCH.get(profile.name, FULL_BATCH) if scale == "tiny" else FULL_BATCH)
    if steps < 1 or batch < 2:
        raise InputError(None, "--steps/--batch", "steps >= 1 and batch >= 2", (steps, batch))
    device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device
    if device != "cpu":
        print(f"pretrain: note: {device} requested; this trainer runs on the CPU", file=sys.stderr)
    spec = detector_spec(profile.name, args.size) if args.kind == "detector" else None
    corpus = load_corpus(detector_corpus_dir(base, spec.input_size) if spec else corpus_dir(base, size))
    out = expect_path(Path(args.out) if args.out else default_weights(base, args.kind, scale), "--out", "out-file", "a weights file to write")
    cfg = LoopConfig(steps=steps, batch=batch, lr=args.lr, seed=args.seed, threads=args.threads)
    if spec is None:
        meta = _trainer(args.kind)(corpus, out, scale, cfg)
    else:
        init = Path(args.init_weights) if args.init_weights else default_weights(base, "imagenet", scale)
        if spec.init == "imagenet" and not init.is_file():
            raise InputError(init, "file", "the ImageNet encoder the detector's trunk starts from (run `akgvp pretrain imagenet` first)", "missing")
        meta = _trainer(args.kind)(corpus, out, scale, cfg, spec, init_weights=init if spec.init == "imagenet" else None)
    print(f"pretrain {args.kind}: {out} stamp {meta['stamp']}; eval loss {meta['eval_loss_before']:.4f} -> "
          f"{meta['eval_loss_after']:.4f}; {_rate(steps, meta.get('resumed_at') or 0, batch, meta['seconds'])}", file=sys.stderr)
    return 0


def _rate(steps: int, resumed_at: int, batch: int, seconds: float) -> str:
    """What this invocation trained and how fast: a resumed one counts only its own steps."""
    done = steps - resumed_at
    if done <= 0:
        return f"all {steps} steps x {batch} were already done (resumed)"
    head = f"{steps} steps" if not resumed_at else f"{done} of {steps} steps (resumed at {resumed_at})"
    return f"{head} x {batch} in {seconds:.1f} s ({done * batch / max(seconds, 1e-9):.0f} images/s)"


def _trainer(kind: str):
    if kind == "clip":
        from .clip import train_clip

        return train_clip
    if kind == "imagenet":
        from .imagenet import train_imagenet

        return train_imagenet
    from .detector import train_detector

    return train_detector


def cmd_report(args) -> int:
    from ..errors import InputError
    from ..io import atomic_write_bytes, atomic_write_json
    from ..paths import world_paths
    from .detector import LearnedDetector, default_detector_weights
    from .report import build_report, render_markdown

    profile, scale, base, _size = _resolve(args)
    paths = world_paths(args.world, profile.name, args.data_root)
    encoders = [(name, w, scale) for name, given in (("clip-rn50", args.clip_weights), ("imagenet-rn50", args.imagenet_weights))
                for w in given]
    det_file = Path(args.detector_weights) if args.detector_weights else default_detector_weights(base)
    if args.detector_weights and not det_file.is_file():
        raise InputError(det_file, "--detector-weights", "a detector file (`akgvp pretrain detector`)", "missing")
    det = LearnedDetector(det_file, base / "detections") if det_file.is_file() else None
    rep = build_report(paths, profile, encoders, det)
    out = expect_path(Path(args.out) if args.out else Path("reports") / profile.name, "--out", "out-dir", "a folder for perception.md / .json")
    atomic_write_json(out / "perception.json", rep)
    atomic_write_bytes(out / "perception.md", render_markdown(rep).encode())
    print(f"wrote {out / 'perception.md'} and {out / 'perception.json'}", file=sys.stderr)
    return 0
