"""Rates of the three in-world pre-trainings, and what the demo's defaults cost at those rates.

    .venv/bin/python benchmarks/pretrain_speed.py [--profile demo] [--scale tiny] [--steps 8]

Needs the corpus (`akgvp corpus build --profile demo --scale tiny`). For each of clip, imagenet
and detector it times ``--steps`` optimisation steps at the profile's batch (after one warm-up
step, threads chosen by the trainers' own probe), prints images/s and the projected wall time of
the profile's default steps, and their sum against the 15-minute budget. Prints the CPU and the
load, because a shared 2-core machine changes the figures several-fold.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from akgvp.encoders.base import INPUT_SIZE
from akgvp.errors import InputError
from akgvp.paths import world_paths
from akgvp.pretrain.cli import BATCH, STEPS, _trainer
from akgvp.pretrain.corpus import corpus_dir, load_corpus
from akgvp.pretrain.loop import LoopConfig
from akgvp.provenance import cpu_model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="demo")
    ap.add_argument("--scale", default="tiny")
    ap.add_argument("--steps", type=int, default=8, help="timed steps per trainer")
    a = ap.parse_args()
    base = world_paths("synthetic", a.profile).base
    corpus = load_corpus(corpus_dir(base, INPUT_SIZE[a.scale]))
    batch = BATCH.get(a.profile, 256)
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; load average {os.getloadavg()}")
    print(f"corpus {corpus.name}: {corpus.n} frames; batch {batch}")
    total = 0.0
    for kind in ("clip", "imagenet", "detector"):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = LoopConfig(steps=a.steps + 1, batch=batch, save_every=10**9)
            t0 = time.perf_counter()
            meta = _trainer(kind)(corpus, Path(tmp) / "w.pt", a.scale, cfg, progress=False)
            wall = time.perf_counter() - t0
        rate = a.steps * batch / max(meta["seconds"], 1e-9) * (a.steps + 1) / a.steps
        default = STEPS.get(a.profile, {}).get(kind, 0)
        proj = default * batch / rate
        total += proj
        print(f"{kind:9s} {rate:7.1f} images/s ({meta['seconds']:.1f} s for {a.steps + 1} steps, {wall:.1f} s with set-up); "
              f"default {default} steps x {batch} -> {proj / 60:.1f} min")
    print(f"all three at the defaults: {total / 60:.1f} min (budget 15 min); load average now {os.getloadavg()}")


if __name__ == "__main__":
    try:
        main()
    except InputError as e:
        print(f"pretrain_speed: error: {e}", file=sys.stderr)
        sys.exit(2)
