"""How much a feature store's f_img says about what is in view: scale and a linear probe.

    .venv/bin/python benchmarks/feature_probe.py                       # the demo's tiny stores
    .venv/bin/python benchmarks/feature_probe.py --tags clip-rn50@random-init --profile demo

For each store it prints the scale of f_img (mean, std, the std of one unit across states) and
the held-out ROC-AUC of a logistic regression per goal category, predicting "category visible in
this view" (the oracle detector's answer) from the flattened, standardised f_img. It is fitted on
the training scenes and scored on the test scenes, so it measures what a navigator without a
detector (EmbCLIP) could read off the features at best, linearly. Needs the world and its
feature stores built (`dvc repro` up to the features stages).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from akgvp.encoders.store import FeatureStore
from akgvp.errors import InputError
from akgvp.paths import world_paths
from akgvp.pretrain.report import probe
from akgvp.profiles import get_profile
from akgvp.scenes.world import World

DEFAULT_TAGS = ("clip-rn50-tiny@random-init", "imagenet-rn50-tiny@random-init")


def split_arrays(store_dir, scenes_dir, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(N, C*h*w)`` float32 f_img and ``(N, 22)`` bool visibility of the scenes ``names``."""
    world = World.open(scenes_dir, names)
    store = FeatureStore.open(store_dir, world)
    x = np.concatenate([np.asarray(store.scene(n).image, np.float32).reshape(-1, int(np.prod(store.image_shape))) for n in names])
    return x, world.category_visible


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="demo")
    ap.add_argument("--world", default="synthetic")
    ap.add_argument("--tags", nargs="+", default=list(DEFAULT_TAGS), help="feature-store tags")
    a = ap.parse_args()
    paths, prof = world_paths(a.world, a.profile), get_profile(a.profile)
    for tag in a.tags:
        x_tr, y_tr = split_arrays(paths.features(tag), paths.scenes, prof.scenes("train"))
        x_te, y_te = split_arrays(paths.features(tag), paths.scenes, prof.scenes("test"))
        print(f"{tag}: f_img mean {x_tr.mean():.3g}, std {x_tr.std():.3g}, per-unit std across states {x_tr.std(0).mean():.3g}")
        aucs = list(probe(x_tr, y_tr, x_te, y_te).values())  # the perception report's probe
        print(f"{tag}: visibility probe, train scenes -> test scenes: mean ROC-AUC {np.mean(aucs):.3f} "
              f"(min {min(aucs):.3f}, {len(aucs)} categories, {len(x_tr)} / {len(x_te)} states)")


if __name__ == "__main__":
    try:
        main()
    except InputError as e:  # a missing or malformed store: say which file and field, exit 2
        print(f"feature_probe: error: {e}", file=sys.stderr)
        sys.exit(2)
