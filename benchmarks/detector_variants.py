"""Detector variants on the demo corpus: what more steps, a higher learning rate or 128-px frames buy.

    .venv/bin/python benchmarks/detector_variants.py --arch resnet --size 64 --steps 600 [--lr 1e-3]
    .venv/bin/python benchmarks/detector_variants.py --arch patch --size 128 --steps 600 --lr 2e-3

Trains one variant with the pre-trainings' own loop (:mod:`akgvp.pretrain.loop`: AdamW, warm-up +
cosine, the detector's BCE on near + in_view, flipped batches) on the corpus's training scenes and
prints, as one JSON line, the mean per-category AP on the corpus's held-out scenes (``val_ap``,
what the demo's steps and lr were chosen on) and on the navigation test scenes (``test_ap``, as
the perception report scores it), precision / recall at F1 thresholds, images/s, the CPU and the
load. ``--arch resnet`` is the shipped :class:`~akgvp.pretrain.detector.DetectorNet`; ``patch``
swaps its stem for an 8x8 stride-4 conv so 128-px frames cost what 64-px ones do. ``--size 128``
builds the 128-px corpus first if missing (``build_corpus``, ~8 min). Needs the demo world and
its 64-px corpus (``dvc repro`` up to the corpus stage). Nothing is written but the corpus.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from akgvp.paths import world_paths
from akgvp.pretrain import loop
from akgvp.pretrain.corpus import build_corpus, corpus_dir, load_corpus
from akgvp.pretrain.detector import DetectorNet, f1_thresholds
from akgvp.pretrain.report import operating_point, per_category_ap
from akgvp.profiles import get_profile
from akgvp.provenance import cpu_model
from akgvp.scenes.world import World


def make_net(arch: str, size: int) -> DetectorNet:
    net = DetectorNet(size)
    if arch == "patch":
        net.net.conv1 = nn.Conv2d(3, 64, kernel_size=8, stride=4, padding=2, bias=False).to(memory_format=torch.channels_last)
    return net


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", choices=("resnet", "patch"), default="resnet")
    ap.add_argument("--size", type=int, choices=(64, 128), default=64)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    paths = world_paths("synthetic", "demo")
    if not (corpus_dir(paths.base, a.size) / "manifest.json").is_file():
        build_corpus(paths.base, "demo", a.size)
    corpus = load_corpus(corpus_dir(paths.base, a.size))
    torch.manual_seed(0)
    model = make_net(a.arch, a.size)
    tr, va = corpus.split()
    target = torch.from_numpy(np.concatenate([corpus.near, corpus.in_view], 1).astype(np.float32))
    bce = nn.BCEWithLogitsLoss()

    def batch_loss(idx, flip):
        frames = torch.from_numpy(np.ascontiguousarray(corpus.frames[idx]))
        return bce(model(frames, None if flip is None else torch.from_numpy(flip)), target[idx])

    cfg = loop.LoopConfig(steps=a.steps, batch=a.batch, lr=a.lr, threads=a.threads)
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = loop.run(Path(tmp) / "variant.pt", model, cfg, loop.flipped_batch_loss(batch_loss, tr, cfg, 2), desc="variant", progress=False)
        secs = time.perf_counter() - t0
    val_conf = model.confidences(corpus.frames[va])
    th = f1_thresholds(val_conf, corpus.near[va])
    test_world = World.open(paths.scenes, get_profile("demo").scenes("test"))
    conf = np.concatenate([model.confidences(np.asarray(s.frames)) for s in test_world.scenes])
    y = np.asarray(test_world.category_visible, bool)
    test = operating_point(conf, y, th)
    print(json.dumps({"arch": a.arch, "size": a.size, "steps": a.steps, "batch": a.batch, "lr": a.lr,
                      "val_ap": round(float(np.mean(list(per_category_ap(val_conf, corpus.near[va]).values()))), 3),
                      "test_ap": round(test["ap_mean"], 3), "precision": round(test["precision_mean"], 3),
                      "recall": round(test["recall_mean"], 3), "worst": sorted((round(v["ap"], 2), k) for k, v in test["per_category"].items())[:5], "train_loss_last10": float(np.mean(res.losses[-10:])),
                      "images_per_s": round(a.steps * a.batch / secs), "cpu": cpu_model(), "load_before_after": [load0[0], os.getloadavg()[0]]}))


if __name__ == "__main__":
    main()
