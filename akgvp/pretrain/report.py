"""The perception report, ``reports/<profile>/perception.md`` and ``.json``: what the encoders and
the detector know about the navigation *test* scenes (never seen by any pre-training).

Per encoder (random-init and pre-trained in-world): the held-out linear-probe ROC-AUC of "goal
category visible in this view" (the contract's visibility, 1.5 m: what a navigator must tell)
from f_img, fitted on the training scenes' feature store and scored on the test scenes
(:func:`probe`, also ``benchmarks/feature_probe.py``). Per CLIP encoder: text -> frame
retrieval, per category the average precision of the prompt "a photo of a {category}." ranking
the test frames by cosine similarity, against the frames that show the category at any distance
(``in_view``, from the renderer's per-pixel object ids, as the corpus captions name them). For
the learned detector: per-category AP, and precision / recall at its operating thresholds,
against the contract's visibility (what it reports). JSON keys: docs/encoders.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..constants import CATEGORIES

#: Categories need this many positive states in the training split (a quarter in the test split).
MIN_POS = 20


def probe(x_tr: np.ndarray, y_tr: np.ndarray, x_te: np.ndarray, y_te: np.ndarray, min_pos: int = MIN_POS) -> dict[str, float]:
    """Held-out ROC-AUC per category (name -> AUC) with enough positives in both splits: a
    logistic regression (C 0.05) on standardised ``x`` ``(N, F)`` per category of ``y (N, 22)``."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.metrics import roc_auc_score

    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-8
    x_tr, x_te = (x_tr - mu) / sd, (x_te - mu) / sd
    aucs = {}
    for c in range(y_tr.shape[1]):
        if y_tr[:, c].sum() < min_pos or y_te[:, c].sum() < min_pos // 4 or y_te[:, c].all():
            continue
        m = LogisticRegression(C=0.05, max_iter=500).fit(x_tr, y_tr[:, c])
        aucs[CATEGORIES[c]] = float(roc_auc_score(y_te[:, c], m.decision_function(x_te)))
    return aucs


def per_category_ap(scores: np.ndarray, labels: np.ndarray, min_pos: int = 5) -> dict[str, float]:
    """Average precision per category (name -> AP) of ``scores (N, 22)`` against ``labels (N, 22)``."""
    from sklearn.metrics import average_precision_score

    return {CATEGORIES[c]: float(average_precision_score(labels[:, c], scores[:, c]))
            for c in range(labels.shape[1]) if labels[:, c].sum() >= min_pos}


def store_arrays(store_dir: Path, world) -> np.ndarray:
    """``(N, C*h*w)`` float32 f_img of every state of ``world`` from the store at ``store_dir``."""
    from ..encoders.store import FeatureStore

    store = FeatureStore.open(store_dir, world)
    n = int(np.prod(store.image_shape))
    return np.concatenate([np.asarray(store.scene(s.name).image, np.float32).reshape(-1, n) for s in world.scenes])


def in_view_labels(world, profile) -> np.ndarray:
    """``(N, 22)`` bool: the categories each state's frame shows at any distance (the corpus's
    ``in_view`` rule, re-rendered with object ids); the scenes' own visibility must come out the
    same, or the world was not built by this generator and seed."""
    from ..errors import InputError
    from .corpus import label_scene

    out = []
    for scene in world.scenes:
        seed = 0 if scene.seed is None else int(scene.seed)
        lab = label_scene(scene.name, profile, seed, 16)
        if lab["near"].shape != scene.category_visible.shape or not (lab["near"] == scene.category_visible).all():
            raise InputError(scene.path, "seed", f"a synthetic scene of generator seed {seed} (its visibility must re-render)", "another layout")
        out.append(lab["in_view"])
    return np.concatenate(out)


def clip_retrieval(weights: str, scale: str, test_world, labels: np.ndarray, pretrained_dir: Path | None = None) -> dict[str, float]:
    """Per-category AP of "a photo of a {category}." ranking the test frames (CLIP image
    embedding) against ``labels (N, 22)``."""
    import open_clip
    import torch

    from ..encoders.base import ImageTrunk, pretrained_file, resolve_weights
    from ..encoders.clip import HOW_TO, PROMPT, _create_model, category_phrase

    inworld = None if pretrained_dir is None else pretrained_file(pretrained_dir, "clip-rn50", scale)
    model = _create_model(scale, resolve_weights(weights, ("openai",) if scale == "full" else (), HOW_TO, inworld)).eval()
    prep = ImageTrunk(torch.nn.Identity(), model.visual.image_size[0], open_clip.OPENAI_DATASET_MEAN, open_clip.OPENAI_DATASET_STD)
    with torch.inference_mode():
        text = model.encode_text(open_clip.tokenize([PROMPT.format(category_phrase(c)) for c in CATEGORIES]), normalize=True)
        sims = []
        for scene in test_world.scenes:
            frames = np.asarray(scene.frames)
            for i in range(0, len(frames), 256):
                img = model.encode_image(prep.preprocess(torch.from_numpy(np.array(frames[i:i + 256]))), normalize=True)
                sims.append((img @ text.T).numpy())
    return per_category_ap(np.concatenate(sims), labels)


def detector_metrics(det, test_world) -> dict:
    """AP, precision and recall at the operating thresholds, per category and their means."""
    conf = np.concatenate([det.confidences(s) for s in test_world.scenes])
    y = np.asarray(test_world.category_visible, bool)
    pred = conf >= det.thresholds[None]
    ap = per_category_ap(conf, y)
    per = {}
    for c, name in enumerate(CATEGORIES):
        if name not in ap:
            continue
        tp = int((pred[:, c] & y[:, c]).sum())
        per[name] = {"ap": ap[name], "precision": tp / max(int(pred[:, c].sum()), 1), "recall": tp / max(int(y[:, c].sum()), 1),
                     "threshold": float(det.thresholds[c]), "positives": int(y[:, c].sum())}
    mean = {k: float(np.mean([v[k] for v in per.values()])) for k in ("ap", "precision", "recall")} if per else {}
    return {"stamp": det.stamp, "file": str(det.path), "per_category": per, **{f"{k}_mean": v for k, v in mean.items()}}


def _summary(values: dict[str, float]) -> dict:
    v = list(values.values())
    return {"mean": float(np.mean(v)) if v else None, "min": float(np.min(v)) if v else None, "n": len(v), "per_category": values}


def build_report(paths, profile, encoders: list[tuple[str, str, str]], detector=None) -> dict:
    """``encoders``: ``(name, weights, scale)`` whose stores exist; ``detector``: a LearnedDetector."""
    from ..encoders import encoder_tag
    from ..encoders.store import FeatureStore
    from ..scenes.world import World

    train = World.open(paths.scenes, profile.scenes("train"))
    test = World.open(paths.scenes, profile.scenes("test"))
    out: dict = {"world": paths.world, "profile": profile.name, "test_scenes": test.names, "test_states": int(test.n_states),
                 "train_states": int(train.n_states), "labels": {
                     "probe_auc": "contract visibility (goal category visible within 1.5 m)",
                     "retrieval_ap": "in view at any distance (>= 0.1 % of the frame's pixels, renderer object ids)",
                     "detector": "contract visibility (what the detector reports)"},
                 "encoders": {}}
    shown = None
    for name, weights, scale in encoders:
        tag = encoder_tag(name, weights, scale)
        store_dir = paths.features(tag)
        aucs = probe(store_arrays(store_dir, train), train.category_visible, store_arrays(store_dir, test), test.category_visible)
        entry = {"encoder": name, "weights": weights, "scale": scale,
                 "weights_stamp": FeatureStore.open(store_dir, test).weights_stamp, "probe_auc": _summary(aucs)}
        if name == "clip-rn50":
            shown = in_view_labels(test, profile) if shown is None else shown
            entry["retrieval_ap"] = _summary(clip_retrieval(weights, scale, test, shown, paths.pretrained))
        out["encoders"][tag] = entry
    if detector is not None:
        out["detector"] = detector_metrics(detector, test)
    return out


def _f(x) -> str:
    return "–" if x is None else f"{x:.3f}"


def render_markdown(rep: dict) -> str:
    """The Markdown form of :func:`build_report`'s dict."""
    lines = [f"# Perception on the test scenes ({rep['world']} world, {rep['profile']} profile)", "",
             f"Test scenes {', '.join(rep['test_scenes'])} ({rep['test_states']} states; probes fitted on the "
             f"{rep['train_states']} training states). Labels: probe — {rep['labels']['probe_auc']}; retrieval — "
             f"{rep['labels']['retrieval_ap']}; detector — {rep['labels']['detector']}. Written by `akgvp pretrain report`.", "",
             "| encoder | weights | probe ROC-AUC mean (min, n) | CLIP retrieval AP mean (min, n) |", "|---|---|---|---|"]
    for tag, e in rep["encoders"].items():
        p, r = e["probe_auc"], e.get("retrieval_ap")
        ret = f"{_f(r['mean'])} ({_f(r['min'])}, {r['n']})" if r else "–"
        stamp = "**RANDOM-INIT** (no pretraining)" if e["weights_stamp"] == "random-init" else e["weights_stamp"]
        lines.append(f"| `{tag}` | {stamp} | {_f(p['mean'])} ({_f(p['min'])}, {p['n']}) | {ret} |")
    d = rep.get("detector")
    if d:
        lines += ["", f"Detector: {d['stamp']} — mean AP {_f(d.get('ap_mean'))}, precision {_f(d.get('precision_mean'))}, "
                  f"recall {_f(d.get('recall_mean'))} at its thresholds.", "",
                  "| category | positives | AP | precision | recall | threshold |", "|---|---|---|---|---|---|"]
        for c, v in d["per_category"].items():
            lines.append(f"| {c} | {v['positives']} | {v['ap']:.3f} | {v['precision']:.3f} | {v['recall']:.3f} | {v['threshold']:.2f} |")
    return "\n".join(lines) + "\n"
