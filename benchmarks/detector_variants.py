"""Detector variants side by side on the corpus's held-out scenes: what a network, a frame side,
a loss, a sampling or a budget buys, in one run and one table.

    .venv/bin/python benchmarks/detector_variants.py --data-root DATA --variants fpn-64-rfs-imagenet fpn-64-rfs
    .venv/bin/python benchmarks/detector_variants.py --list
    .venv/bin/python benchmarks/detector_variants.py --print results.jsonl --data-root DATA  # the table again, no training

Each variant (:data:`VARIANTS`: a :class:`~akgvp.pretrain.detector.DetectorSpec` and a budget) is
trained by the pre-training's own code (:func:`akgvp.pretrain.detector.fit_detector`: the loop,
its AdamW schedule, flipped batches) on the training scenes of the demo corpus whose frames have
the variant's side (``corpus/detector-<side>px``, built first when missing: ``build_corpus``;
``init: imagenet`` variants start from the world's in-world ImageNet encoder file), and
scored on the corpus's held-out scenes, never on a navigation scene: mean per-category AP of the
near label (categories with >= 5 positives), the mean over the categories whose median size where
near is under 1 % of the frame, the goal categories of the demo's test episodes (by name) under
0.3, the worst categories, the training seconds and images/s, the CPU
and the load. Every result is a JSON line (``--out`` appends them), and the table is printed from
those lines. ``--steps`` / ``--batch`` scale every budget down for a quick look.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from akgvp.constants import CATEGORIES, ROOM_TYPES
from akgvp.pretrain.detector import DetectorSpec

#: Named variants: spec fields and budget (steps, batch, lr), and ``train_scenes``: the first k
#: training scenes of each room type only (default: all of the corpus's). ``today`` is the
#: detector before this comparison (global pool, 64 px, the encoders' corpus's 9 training scenes
#: a type), on frames rendered at 64 px.
FPN = {"stem": "patch", "head": "fpn"}
VARIANTS: dict[str, dict] = {
    "today": {"spec": {"input_size": 64}, "train_scenes": 9},
    "fpn-64-9scenes": {"spec": {"input_size": 64, "head": "fpn"}, "train_scenes": 9},
    "fpn-64": {"spec": {"input_size": 64, "head": "fpn"}},
    "fpn-64-rfs": {"spec": {"input_size": 64, "head": "fpn", "sampling": "repeat-factor"}},
    "fpn-64-focal": {"spec": {"input_size": 64, "head": "fpn", "loss": "focal"}},
    "fpn-64-lr4e-3": {"spec": {"input_size": 64, "head": "fpn"}, "lr": 4e-3},
    "fpn-96": {"spec": {"input_size": 96, "head": "fpn"}},
    "fpn-96-rfs": {"spec": {"input_size": 96, "head": "fpn", "sampling": "repeat-factor"}},
    "fpn-96-rfs-imagenet": {"spec": {"input_size": 96, "head": "fpn", "sampling": "repeat-factor", "init": "imagenet"}},
    "fpn-64-rfs-imagenet": {"spec": {"input_size": 64, "head": "fpn", "sampling": "repeat-factor", "init": "imagenet"}},
    # the demo's detector with the rare categories drawn more often (t 0.3: sqrt(0.3 / f) instead of
    # sqrt(0.1 / f)), or trained 1.5x longer: the small goal categories are the ones below 0.3
    "fpn-64-rfs0.3-imagenet": {"spec": {"input_size": 64, "head": "fpn", "sampling": "repeat-factor", "repeat_threshold": 0.3,
                                        "init": "imagenet"}},
    "fpn-64-rfs-imagenet-1200": {"spec": {"input_size": 64, "head": "fpn", "sampling": "repeat-factor", "init": "imagenet"}, "steps": 1200},
    "fpn1-64-rfs": {"spec": {"input_size": 64, "head": "fpn", "sampling": "repeat-factor", "levels": [1, 2, 3, 4]}},
    "fpn-64-rfs-lr4e-3": {"spec": {"input_size": 64, "head": "fpn", "sampling": "repeat-factor"}, "lr": 4e-3},
    "fpn-patch-96": {"spec": {"input_size": 96, **FPN}},
    "fpn-patch-128": {"spec": {"input_size": 128, **FPN}},
    "fpn1-patch-128": {"spec": {"input_size": 128, **FPN, "levels": [1, 2, 3, 4]}},
    "pool-patch-128": {"spec": {"input_size": 128, "stem": "patch"}},
    "fpn-patch-128-rfs": {"spec": {"input_size": 128, **FPN, "sampling": "repeat-factor"}},
    "fpn-patch-128-focal": {"spec": {"input_size": 128, **FPN, "loss": "focal"}},
    "fpn-patch-128-lr4e-3": {"spec": {"input_size": 128, **FPN}, "lr": 4e-3},
}
BUDGET = {"steps": 800, "batch": 128, "lr": 2e-3}
#: A category is "small" when its median share of the frame, where near, is under this.
SMALL = 0.01


def held_out_scores(conf: np.ndarray, near: np.ndarray, area: np.ndarray) -> dict:
    """Mean AP, small-category mean AP and per-category AP of ``conf (N, 22)`` against ``near``."""
    from akgvp.pretrain.report import object_sizes, per_category_ap

    ap = per_category_ap(conf, near)
    sizes = object_sizes(area.astype(np.float32), near)
    small = [c for c in ap if sizes.get(c, 1.0) < SMALL]
    return {"ap": float(np.mean(list(ap.values()))), "small_ap": float(np.mean([ap[c] for c in small])) if small else None,
            "small": small, "per_category": ap}


def goal_categories(base: Path) -> list[str] | None:
    """The categories that are goals of the demo's test episodes (their names only: no navigation
    scene is read), or None without an episodes file."""
    from akgvp.envs.episodes import load_episodes

    path = base / "episodes" / "test.json"
    return sorted({ep.target for ep in load_episodes(path)}) if path.is_file() else None


def run_variant(name: str, data_root: str | None, steps_scale: float, batch: int | None, threads: int) -> dict:
    from akgvp.paths import world_paths
    from akgvp.pretrain.cli import default_weights
    from akgvp.pretrain.corpus import (
        DETECTOR_SCENES_PER_TYPE,
        build_corpus,
        detector_corpus_dir,
        load_corpus,
    )
    from akgvp.pretrain.detector import fit_detector
    from akgvp.pretrain.loop import LoopConfig
    from akgvp.provenance import cpu_model

    v = {**BUDGET, **VARIANTS[name]}
    spec = DetectorSpec.model_validate(v["spec"])
    base = world_paths("synthetic", "demo", data_root).base
    folder = detector_corpus_dir(base, spec.input_size)
    if not (folder / "manifest.json").is_file():
        build_corpus(base, "demo", spec.input_size, per_type=DETECTOR_SCENES_PER_TYPE["demo"], detector=True)
    corpus = load_corpus(folder)
    tr, va = corpus.split()
    if v.get("train_scenes"):
        per_type = len(corpus.manifest["scenes"]) // len(ROOM_TYPES)
        tr = tr[corpus.scene[tr] % per_type < v["train_scenes"]]
    cfg = LoopConfig(steps=max(20, round(v["steps"] * steps_scale)), batch=batch or v["batch"], lr=v["lr"], threads=threads)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        model, info = fit_detector(corpus, spec, cfg, Path(tmp) / "variant.pt", desc=name, progress=False, train_idx=tr,
                                   init_weights=default_weights(base, "imagenet", "tiny"))
        secs = info["result"].seconds
        total = time.perf_counter() - t0
    scores = held_out_scores(model.confidences(corpus.frames[va]), corpus.near[va], corpus.area[va])
    return {"variant": name, "spec": spec.model_dump(mode="json"), "steps": cfg.steps, "batch": cfg.batch, "lr": cfg.lr,
            "corpus": corpus.name, "train_frames": int(len(tr)), "held_out_frames": int(len(va)), "held_out_ap": round(scores["ap"], 4),
            "held_out_small_ap": None if scores["small_ap"] is None else round(scores["small_ap"], 4),
            "small_categories": scores["small"], "goal_categories": goal_categories(base), "per_category": {k: round(x, 4) for k, x in scores["per_category"].items()},
            "train_s": round(secs, 1), "total_s": round(total, 1), "images_per_s": round(cfg.steps * cfg.batch / secs, 1),
            "train_loss_last10": float(np.mean(info["result"].losses[-10:])), "threads": threads, "cpu": cpu_model(),
            "load_before_after": [load0, os.getloadavg()[0]]}


def table(rows: list[dict]) -> str:
    """The Markdown table of result lines."""
    out = ["| variant | px | stem | head | init | loss | sampling | training frames | steps x batch | lr | held-out AP | small AP "
           "| goals < 0.3 | worst 3 | train s | img/s | load |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = r["spec"]
        worst = ", ".join(f"{k} {v:.2f}" for k, v in sorted(r["per_category"].items(), key=lambda kv: kv[1])[:3])
        small = "–" if r["held_out_small_ap"] is None else f"{r['held_out_small_ap']:.3f}"
        head = s["head"] + ("" if s["head"] == "pool" else f"{''.join(map(str, s['levels']))}")
        goals = r.get("goal_categories")
        weak = "–" if goals is None else ", ".join(f"{k} {v:.2f}" for k, v in sorted(r["per_category"].items()) if k in goals and v < 0.3) or "none"
        unscored = [] if goals is None else [k for k in goals if k not in r["per_category"]]  # < 5 held-out positives
        weak += f" (no AP: {', '.join(unscored)})" if unscored else ""
        out.append(f"| {r['variant']} | {s['input_size']} | {s['stem']} | {head} | {s.get('init', 'random')} | {s['loss']} | {s['sampling']} | "
                   f"{r.get('train_frames', '–')} | {r['steps']} x {r['batch']} | {r['lr']:g} | {r['held_out_ap']:.3f} | {small} | {weak} | {worst} | "
                   f"{r['train_s']:.0f} | "
                   f"{r['images_per_s']:.0f} | {r['load_before_after'][0]:.1f}-{r['load_before_after'][1]:.1f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", nargs="+", default=["fpn-64-rfs-imagenet", "fpn-64-rfs"], help="names from --list")
    ap.add_argument("--data-root", default=None, help="data root with the demo world's corpus (default $AKGVP_DATA or ./data)")
    ap.add_argument("--steps-scale", type=float, default=1.0, help="multiply every variant's steps (a quick look: 0.25)")
    ap.add_argument("--batch", type=int, default=None, help="frames per step for every variant (default: each variant's)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None, help="append each result as a JSON line to this file")
    ap.add_argument("--print", dest="reprint", default=None, help="print the table of a results file and stop")
    ap.add_argument("--list", action="store_true", help="list the variants and stop")
    a = ap.parse_args()
    if a.list:
        for k, v in VARIANTS.items():
            v = {**BUDGET, **v}
            scenes = f", first {v['train_scenes']} training scenes a type" if v.get("train_scenes") else ""
            print(f"{k}: {DetectorSpec.model_validate(v['spec']).describe()}; {v['steps']} steps x {v['batch']}, lr {v['lr']:g}{scenes}")
        return
    if a.reprint:
        from akgvp.paths import world_paths

        goals = goal_categories(world_paths("synthetic", "demo", a.data_root).base)  # for lines written without them
        rows = [json.loads(line) for line in Path(a.reprint).read_text().splitlines() if line.strip()]
        print(table([{"goal_categories": goals, **r} for r in rows]))
        return
    unknown = [v for v in a.variants if v not in VARIANTS]
    if unknown:
        sys.exit(f"unknown variants {unknown}; known: {sorted(VARIANTS)}")
    rows = []
    for name in a.variants:
        rows.append(run_variant(name, a.data_root, a.steps_scale, a.batch, a.threads))
        print(json.dumps(rows[-1]), flush=True)
        if a.out:
            with open(a.out, "a") as f:
                f.write(json.dumps(rows[-1]) + "\n")
    print(table(rows))
    print(f"categories: {len(CATEGORIES)}; small = median share where near < {SMALL:.0%} of the frame in the held-out scenes")


if __name__ == "__main__":
    main()
