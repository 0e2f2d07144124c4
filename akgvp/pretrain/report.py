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

from ..constants import CATEGORIES, VIEWS_PER_POSITION

#: Categories need this many positive states in the training split (a quarter in the test split).
MIN_POS = 20


def fit_logistic(x: np.ndarray, y: np.ndarray, c: float = 0.05, max_iter: int = 500) -> tuple[np.ndarray, np.ndarray]:
    """One L2-regularised logistic regression per column of ``y (N, K)`` on ``x (N, F)``, all at once:
    ``(W (F, K), b (K,))`` minimising, per column, scikit-learn's ``LogisticRegression(C=c)``
    objective as it scales it, ``mean_i logloss_i + |w|^2 / (2 c N)`` (intercept not penalised;
    gradient tolerance 1e-5, scikit-learn's is 1e-4). The columns' problems
    are separate, so their sum has the same minimiser; torch's L-BFGS solves it with one
    ``(N, F) @ (F, K)`` matmul per step instead of K matrix-vector passes per step
    (tests/test_pretrain.py checks it against scikit-learn)."""
    import torch
    import torch.nn.functional as F

    xt, yt = torch.from_numpy(np.ascontiguousarray(x, np.float32)), torch.from_numpy(np.asarray(y, np.float32))
    w = torch.zeros(xt.shape[1], yt.shape[1], requires_grad=True)
    b = torch.zeros(yt.shape[1], requires_grad=True)
    opt = torch.optim.LBFGS([w, b], lr=1, max_iter=max_iter, history_size=20, tolerance_grad=1e-5,
                            tolerance_change=1e-12, line_search_fn="strong_wolfe")  # scikit-learn: gtol 1e-4
    scale = 1.0 / (c * len(xt))

    def closure():
        opt.zero_grad()
        loss = F.binary_cross_entropy_with_logits(xt @ w + b, yt, reduction="sum") / len(xt) + 0.5 * scale * (w * w).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return w.detach().numpy(), b.detach().numpy()


def probe(x_tr: np.ndarray, y_tr: np.ndarray, x_te: np.ndarray, y_te: np.ndarray, min_pos: int = MIN_POS) -> dict[str, float]:
    """Held-out ROC-AUC per category (name -> AUC) with enough positives in both splits: a
    logistic regression (C 0.05, :func:`fit_logistic`) on standardised ``x`` ``(N, F)`` per
    category of ``y (N, 22)``."""
    from sklearn.metrics import roc_auc_score

    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-8
    x_tr, x_te = (x_tr - mu) / sd, (x_te - mu) / sd
    cats = [c for c in range(y_tr.shape[1])
            if y_tr[:, c].sum() >= min_pos and y_te[:, c].sum() >= min_pos // 4 and not y_te[:, c].all()]
    if not cats:
        return {}
    w, b = fit_logistic(x_tr, y_tr[:, cats])
    scores = x_te @ w + b
    return {CATEGORIES[c]: float(roc_auc_score(y_te[:, c], scores[:, j])) for j, c in enumerate(cats)}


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


def rendered_areas(world, profile) -> np.ndarray:
    """``(N, 22)`` float32: the share of each state's frame showing each category at any distance
    (the corpus's ``area``, re-rendered with object ids); the scenes' own visibility must come out
    the same, or the world was not built by this generator and seed."""
    from ..errors import InputError
    from .corpus import label_scene

    out = []
    for scene in world.scenes:
        seed = 0 if scene.seed is None else int(scene.seed)
        lab = label_scene(scene.name, profile, seed, 16)
        if lab["near"].shape != scene.category_visible.shape or not (lab["near"] == scene.category_visible).all():
            raise InputError(scene.path, "seed", f"a synthetic scene of generator seed {seed} (its visibility must re-render)", "another layout")
        out.append(lab["area"].astype(np.float32))
    return np.concatenate(out)


def in_view_labels(world, profile) -> np.ndarray:
    """``(N, 22)`` bool: the categories each state's frame shows at any distance (the corpus's
    ``in_view`` rule: :func:`rendered_areas` >= ``MIN_AREA``)."""
    from .corpus import MIN_AREA

    return rendered_areas(world, profile) >= MIN_AREA


def object_sizes(areas: np.ndarray, near: np.ndarray, min_pos: int = 5) -> dict[str, float]:
    """Per category (name -> share of the frame): the median area of the category in the frames
    where it is visible in the contract's sense (within 1.5 m), the size a detector must see."""
    return {CATEGORIES[c]: float(np.median(areas[near[:, c], c])) for c in range(near.shape[1]) if near[:, c].sum() >= min_pos}


def size_correlation(scores: dict[str, float], sizes: dict[str, float]) -> float | None:
    """Spearman rank correlation between per-category scores (AP, AUC) and object sizes."""
    from scipy.stats import spearmanr

    common = sorted(set(scores) & set(sizes))
    if len(common) < 3:
        return None
    return float(spearmanr([scores[c] for c in common], [sizes[c] for c in common]).statistic)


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


def operating_point(conf: np.ndarray, y: np.ndarray, thresholds: np.ndarray) -> dict:
    """Per category with >= 5 positives (name -> dict): AP of ``conf (N, 22)`` against ``y (N, 22)``
    and precision / recall of ``conf >= thresholds (22,)``; ``<key>_mean`` over those categories."""
    pred = conf >= thresholds[None]
    per = {}
    for name, ap in per_category_ap(conf, y).items():
        c = CATEGORIES.index(name)
        tp = int((pred[:, c] & y[:, c]).sum())
        per[name] = {"ap": ap, "precision": tp / max(int(pred[:, c].sum()), 1), "recall": tp / max(int(y[:, c].sum()), 1),
                     "threshold": float(thresholds[c]), "positives": int(y[:, c].sum())}
    mean = {k: float(np.mean([v[k] for v in per.values()])) for k in ("ap", "precision", "recall")} if per else {}
    return {"per_category": per, **{f"{k}_mean": v for k, v in mean.items()}}


def first_success_state(scene, start: int, category: int) -> int:
    """The first state where ``category`` is visible on the shortest path from ``start``: each step
    takes the first moving action (in action order) that lowers the scene's distance by one."""
    d = np.asarray(scene.distances[:, category])
    if d[start] < 0:
        raise ValueError(f"{scene.name}: category {CATEGORIES[category]} unreachable from state {start}")
    s = int(start)
    while d[s] > 0:
        s = next(int(t) for t in scene.transitions[s] if d[t] == d[s] - 1)
    return s


def goal_detection(hits: dict[str, np.ndarray], scenes: dict, episodes, recall: dict[str, float]) -> dict:
    """Per goal category of ``episodes`` (name -> dict): its episodes, the detector's recall at
    its operating point (``recall``, over the test states), and the share of its episodes whose
    goal the detector reports (``hits[scene] (N, 22)`` bool) at :func:`first_success_state`; the
    same share over all episodes."""
    from ..constants import CATEGORY_INDEX

    seen: dict[str, list[bool]] = {}
    for ep in episodes:
        c = CATEGORY_INDEX[ep.target]
        s = first_success_state(scenes[ep.scene], ep.start, c)
        seen.setdefault(ep.target, []).append(bool(hits[ep.scene][s, c]))
    per = {k: {"episodes": len(v), "recall": recall.get(k), "reported_at_first_success": float(np.mean(v))}
           for k, v in sorted(seen.items())}
    every = [x for v in seen.values() for x in v]
    return {"episodes": len(every), "reported_at_first_success": float(np.mean(every)) if every else None, "per_category": per}


def detector_metrics(det, test_world, episodes=None) -> dict:
    """AP, precision and recall at the operating thresholds, per category and their means; with
    the test ``episodes``, their goals' recall and :func:`goal_detection`."""
    conf = {s.name: det.confidences(s) for s in test_world.scenes}
    y = np.asarray(test_world.category_visible, bool)
    out = {"stamp": det.stamp, "file": str(det.path), "input_size": int(det.input_size),
           **operating_point(np.concatenate(list(conf.values())), y, det.thresholds)}
    if episodes:
        hits = {k: v >= det.thresholds[None] for k, v in conf.items()}
        recall = {k: v["recall"] for k, v in out["per_category"].items()}
        out["goals"] = goal_detection(hits, {s.name: s for s in test_world.scenes}, episodes, recall)
    return out


def test_episodes(paths, test_world) -> list:
    """The world's test episode list, checked against its scenes (empty when none was built)."""
    from ..envs.episodes import SPLIT_FILES, load_episodes

    file = Path(paths.episodes) / SPLIT_FILES["test"]
    return load_episodes(file, {s.name: s for s in test_world.scenes}) if file.is_file() else []


#: "Small": the category's median share of the frame where visible (1.5 m) is under this.
SMALL_SHARE = 0.01


def small_categories_ap(per_category: dict[str, dict], sizes: dict[str, float]) -> dict:
    """``small_categories`` (median size under :data:`SMALL_SHARE`) and their mean AP ``ap_small_mean``."""
    small = [c for c in per_category if sizes.get(c, 1.0) < SMALL_SHARE]
    return {"small_categories": small, "ap_small_mean": float(np.mean([per_category[c]["ap"] for c in small])) if small else None}


def _summary(values: dict[str, float]) -> dict:
    v = list(values.values())
    return {"mean": float(np.mean(v)) if v else None, "min": float(np.min(v)) if v else None, "n": len(v), "per_category": values}


#: The probe is fit on at most this many training states: all 16 views of every k-th position
#: (all of them below it). Neighbouring positions of a 0.25 m grid see nearly the same frames,
#: and the full demo grid (64k training states) made the four probes most of the report's time.
PROBE_TRAIN_STATES = 16384


def probe_rows(n: int, cap: int = PROBE_TRAIN_STATES, views: int = VIEWS_PER_POSITION) -> np.ndarray:
    """Indices of the training states the probe is fit on: the ``views`` states of every k-th
    position, k = ``ceil(n / cap)`` (every view direction and horizon stays represented)."""
    k = -(-n // cap)
    positions = np.arange(0, n // views, k)
    return (positions[:, None] * views + np.arange(views)[None]).reshape(-1)


def build_report(paths, profile, encoders: list[tuple[str, str, str]], detector=None) -> dict:
    """``encoders``: ``(name, weights, scale)`` whose stores exist; ``detector``: a LearnedDetector."""
    from ..encoders import encoder_tag
    from ..encoders.store import FeatureStore
    from ..scenes.world import World

    train = World.open(paths.scenes, profile.scenes("train"))
    test = World.open(paths.scenes, profile.scenes("test"))
    out: dict = {"world": paths.world, "profile": profile.name, "test_scenes": test.names, "test_states": int(test.n_states),
                 "train_states": int(train.n_states), "probe_train_states": int(len(probe_rows(train.n_states))), "labels": {
                     "probe_auc": "contract visibility (goal category visible within 1.5 m)",
                     "retrieval_ap": "in view at any distance (>= 0.1 % of the frame's pixels, renderer object ids)",
                     "detector": "contract visibility (what the detector reports)"},
                 "encoders": {}}
    from ..encoders.base import INPUT_SIZE
    from .corpus import MIN_AREA

    areas = rendered_areas(test, profile)
    sizes = object_sizes(areas, np.asarray(test.category_visible, bool))
    out["object_size"] = {"rule": "median share of the frame covered by the category in the test frames where it is visible (1.5 m)",
                          "per_category": sizes, "pixels_at_input": {
                              str(px): {k: v * px**2 for k, v in sizes.items()}
                              for px in sorted({INPUT_SIZE[e[2]] for e in encoders} | ({detector.input_size} if detector else set()))}}
    for name, weights, scale in encoders:
        tag = encoder_tag(name, weights, scale)
        store_dir = paths.features(tag)
        rows = probe_rows(train.n_states)
        aucs = probe(store_arrays(store_dir, train)[rows], np.asarray(train.category_visible)[rows],
                     store_arrays(store_dir, test), test.category_visible)
        entry = {"encoder": name, "weights": weights, "scale": scale,
                 "weights_stamp": FeatureStore.open(store_dir, test).weights_stamp, "probe_auc": _summary(aucs),
                 "probe_auc_vs_size": size_correlation(aucs, sizes)}
        if name == "clip-rn50":
            entry["retrieval_ap"] = _summary(clip_retrieval(weights, scale, test, areas >= MIN_AREA, paths.pretrained))
        out["encoders"][tag] = entry
    if detector is not None:
        out["detector"] = detector_metrics(detector, test, test_episodes(paths, test))
        out["detector"]["ap_vs_size"] = size_correlation({k: v["ap"] for k, v in out["detector"]["per_category"].items()}, sizes)
        out["detector"].update(small_categories_ap(out["detector"]["per_category"], sizes))
    return out


def _f(x) -> str:
    return "–" if x is None else f"{x:.3f}"


def render_markdown(rep: dict) -> str:
    """The Markdown form of :func:`build_report`'s dict."""
    lines = [f"# Perception on the test scenes ({rep['world']} world, {rep['profile']} profile)", "",
             f"Test scenes {', '.join(rep['test_scenes'])} ({rep['test_states']} states; probes fitted on the "
             f"{rep.get('probe_train_states', rep['train_states'])} of the {rep['train_states']} training states: all views of every k-th position). Labels: probe — {rep['labels']['probe_auc']}; retrieval — "
             f"{rep['labels']['retrieval_ap']}; detector — {rep['labels']['detector']}. Written by `akgvp pretrain report`.", "",
             "| encoder | weights | probe ROC-AUC mean (min, n) | probe AUC vs object size (Spearman) | CLIP retrieval AP mean (min, n) |",
             "|---|---|---|---|---|"]
    for tag, e in rep["encoders"].items():
        p, r = e["probe_auc"], e.get("retrieval_ap")
        ret = f"{_f(r['mean'])} ({_f(r['min'])}, {r['n']})" if r else "–"
        stamp = "**RANDOM-INIT** (no pretraining)" if e["weights_stamp"] == "random-init" else e["weights_stamp"]
        lines.append(f"| `{tag}` | {stamp} | {_f(p['mean'])} ({_f(p['min'])}, {p['n']}) | {_f(e.get('probe_auc_vs_size'))} | {ret} |")
    d = rep.get("detector")
    sizes = rep.get("object_size", {}).get("per_category", {})
    if d:
        px = d["input_size"]
        small = d.get("small_categories")
        lines += ["", f"Detector: {d['stamp']}, reading {px}-px frames — mean AP {_f(d.get('ap_mean'))}, precision {_f(d.get('precision_mean'))}, "
                  f"recall {_f(d.get('recall_mean'))} at its thresholds; mean AP of the {len(small or [])} categories under "
                  f"{SMALL_SHARE:.0%} of the frame {_f(d.get('ap_small_mean'))}; Spearman correlation of per-category AP with the "
                  f"object's size: {_f(d.get('ap_vs_size'))}.", "",
                  f"| category | positives | median size (% of frame; px at {px} px) | AP | precision | recall | threshold |",
                  "|---|---|---|---|---|---|---|"]
        for c, v in d["per_category"].items():
            share = sizes.get(c)
            size = "–" if share is None else f"{100 * share:.2f} % ({share * px**2:.0f} px)"
            lines.append(f"| {c} | {v['positives']} | {size} | {v['ap']:.3f} | {v['precision']:.3f} | {v['recall']:.3f} | {v['threshold']:.2f} |")
        lines += _goal_lines(d.get("goals"), sizes)
    return "\n".join(lines) + "\n"


def _goal_lines(goals: dict | None, sizes: dict[str, float]) -> list[str]:
    """The goal categories of the test episodes: recall at the operating point, and whether the
    detector reports the goal where the shortest path first reaches it."""
    if not goals or not goals["episodes"]:
        return []
    lines = ["", f"Goals of the {goals['episodes']} test episodes: the detector reports the goal at the first success state "
             f"of the shortest path (the first state from which it is visible within 1.5 m, following the scene's "
             f"distances from the start) in **{100 * goals['reported_at_first_success']:.1f} %** of them.", "",
             "| goal category | test episodes | median size (% of frame) | recall at its threshold (test states) | reported at the first success state |",
             "|---|---|---|---|---|"]
    for c, v in goals["per_category"].items():
        share = sizes.get(c)
        lines.append(f"| {c} | {v['episodes']} | {'–' if share is None else f'{100 * share:.2f} %'} | {_f(v['recall'])} | "
                     f"{100 * v['reported_at_first_success']:.1f} % |")
    return lines
