"""The zero-shot family (Table II) leaks nothing of the 6 held-out categories into training or
model selection, and sees everything at test time. The toy world here CONTAINS a held-out
category (a Bowl beside the Fridge and alone in one view), so each check can fail."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from akgvp.cli import main
from akgvp.constants import CATEGORY_INDEX, ROOM_TYPES, ZERO_SHOT_HELD_OUT, room_type_of
from akgvp.encoders import create_encoder
from akgvp.encoders.store import build_store
from akgvp.envs.episodes import SPLIT_FILES, load_episodes
from akgvp.envs.vec import VecObjectNav
from akgvp.paths import world_paths
from akgvp.profiles import get_profile
from akgvp.rl.config import RunConfig
from akgvp.rl.context import open_episodes, open_training, validation_split
from akgvp.scenes.contract import Scene, SceneObject, write_scene
from akgvp.scenes.grid import build_transitions, shortest_distances
from akgvp.scenes.world import World

torch.set_num_threads(1)
BOWL, FRIDGE = CATEGORY_INDEX["Bowl"], CATEGORY_INDEX["Fridge"]
HELD = [CATEGORY_INDEX[c] for c in ZERO_SHOT_HELD_OUT]


def bowl_scene(name: str, width: int = 3, depth: int = 2, grid: float = 0.5) -> Scene:
    """A grid with a Fridge and a Bowl seen together from the last column facing +x, and the
    Bowl seen alone from (0, 0) facing +z (heading 0)."""
    xs, zs = np.meshgrid(np.arange(width) * grid, np.arange(depth) * grid, indexing="ij")
    positions = np.stack([xs.ravel(), zs.ravel()], 1).astype(np.float32)
    transitions = build_transitions(positions, grid)
    n = len(transitions)
    objects = [SceneObject("Fridge|9|0|0", "Fridge", (width * grid, 0.9, 0.0), (0.6, 1.8, 0.6)),
               SceneObject("Bowl|9|1|0", "Bowl", (width * grid, 0.9, 0.3), (0.2, 0.1, 0.2)),
               SceneObject("Bowl|0|1|1", "Bowl", (0.0, 0.9, 0.6), (0.2, 0.1, 0.2))]
    vis: list[list[int]] = [[] for _ in range(n)]
    for s in range(n):
        p, r = s // 16, (s // 2) % 8
        x, z = positions[p]
        if abs(x - (width - 1) * grid) < 1e-6 and r == 2:
            vis[s] += [0, 1]
        if x == 0 and z == 0 and r == 0:
            vis[s].append(2)
    indptr = np.concatenate([[0], np.cumsum([len(v) for v in vis])]).astype(np.int64)
    mask = np.zeros((n, 22), dtype=bool)
    for s, v in enumerate(vis):
        for o in v:
            mask[s, CATEGORY_INDEX[objects[o].category]] = True
    return Scene(name=name, room_type=room_type_of(name), grid_size=grid, source="toy", objects=objects,
                 positions=positions, transitions=transitions, visible_indptr=indptr,
                 visible_objects=np.array([o for v in vis for o in v], dtype=np.int32),
                 distances=shortest_distances(transitions, mask),
                 frames=np.random.default_rng(0).integers(0, 255, (n, 8, 8, 3), dtype=np.uint8))


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """The tiny profile's scene names filled with Bowl scenes; real episodes, features, graphs."""
    root = tmp_path_factory.mktemp("data")
    paths = world_paths("synthetic", "tiny", root)
    prof = get_profile("tiny")
    for i, name in enumerate(prof.all_scenes()):
        write_scene(paths.scene(name), bowl_scene(name, 3 + i % 2))
    enc = create_encoder("clip-rn50", "random-init", "tiny")
    build_store(World.open(paths.scenes, prof.all_scenes()), enc, paths.features(enc.tag))
    assert main(["graph", "build", "--profile", "tiny", "--data-root", str(root), "--zones", "2", "--no-figures"]) == 0
    assert main(["episodes", "build", "--profile", "tiny", "--data-root", str(root)]) == 0
    return root


def _cfg(root, zero_shot: bool, **train) -> RunConfig:
    t = {"total_steps": 64, "workers": 1, "envs_per_worker": 4, "rollout": 8, "checkpoint_every": 32,
         "val_every": 32, "zero_shot": zero_shot, **train}
    return RunConfig.model_validate({"profile": "tiny", "data_root": str(root), "encoder": {"weights": "random-init"},
                                     "navigator": {"name": "akgvp-ci"}, "train": t,
                                     "eval": {"max_steps": 8, "max_steps_living_room": 8, "batch": 4}})


def test_training_sampler_never_draws_a_held_out_target(root):
    world = World.open(world_paths("synthetic", "tiny", root).scenes, get_profile("tiny").scenes("train"))

    def targets(which):
        env = VecObjectNav(world, 256, seed=0, train_targets=which)
        return set(env.reset().target.tolist())

    assert BOWL in targets("all")  # the toy world does hold a held-out target
    assert targets("seen") == {FRIDGE}


def test_model_selection_uses_seen_targets_only(root):
    paths = world_paths("synthetic", "tiny", root)
    val = load_episodes(paths.episodes / SPLIT_FILES["val"])
    seen = load_episodes(paths.episodes / SPLIT_FILES["val-seen"])
    assert "Bowl" in {e.target for e in val}  # the all-category val list would leak
    assert seen and {e.target for e in seen} == {"Fridge"}
    assert validation_split(_cfg(root, True)) == "val-seen" and validation_split(_cfg(root, False)) == "val"


def _bowl_alone(world: World) -> np.ndarray:
    """Global states whose view shows the Bowl and no other goal category."""
    cv = np.asarray(world.category_visible)
    return np.flatnonzero(cv[:, BOWL] & (cv.sum(1) == 1))


def test_training_inputs_hide_held_out_categories(root):
    zs, full = open_training(_cfg(root, True)), open_training(_cfg(root, False))
    assert full.builder.visible[:, BOWL].any()  # without zero-shot the detector reports it
    assert not zs.builder.visible[:, HELD].any()  # Obs.visible: detection rows and the Done gate
    alone = _bowl_alone(zs.world)
    assert len(alone) and full.builder.view_has_object[alone].all()
    # eq. 1 / eq. 4 input: a view seeing only the Bowl carries nothing, one with Fridge + Bowl
    # carries the Fridge's text feature alone
    assert not zs.builder.view_has_object[alone].any() and not zs.builder.view_feature[alone].any()
    both = np.flatnonzero(np.asarray(zs.world.category_visible)[:, [BOWL, FRIDGE]].all(1))
    fridge = torch.from_numpy(np.asarray(zs.builder.store.object_features[FRIDGE], dtype=np.float32))
    torch.testing.assert_close(zs.builder.view_feature[both], fridge.expand(len(both), -1))
    assert zs.context["graphs_dir"].name == "zeroshot"


def test_priors_hide_held_out_categories(root):
    zs, full = open_training(_cfg(root, True)), open_training(_cfg(root, False))
    k = ROOM_TYPES.index("kitchen")
    assert full.context["priors"].alpha[k, FRIDGE, BOWL] > 1  # co-seen in the toy: counted
    a = zs.context["priors"].alpha[:, :, HELD]
    assert (zs.context["priors"].alpha[:, HELD][:, :, [FRIDGE]] == 1).all() and (a[:, [FRIDGE]] == 1).all()


def test_validation_hides_and_test_shows_held_out(root):
    cfg = _cfg(root, True)
    _, _, val_builder = open_episodes(cfg, "val-seen")
    _, _, test_builder = open_episodes(cfg, "zeroshot-test")
    assert not val_builder.visible[:, HELD].any()
    assert test_builder.visible[:, BOWL].any()  # at test time everything is available
    eps = load_episodes(world_paths("synthetic", "tiny", root).episodes / SPLIT_FILES["zeroshot-test"])
    assert {e.target for e in eps} == {"Bowl"}


def test_zero_shot_run_trains_and_validates_on_seen(root, tmp_path, monkeypatch):
    import akgvp.rl.train as rl_train

    opened = []

    def spy(cfg, split):
        opened.append(split)
        return open_episodes(cfg, split)

    monkeypatch.setattr(rl_train, "open_episodes", spy)
    result = rl_train.train(_cfg(root, True), tmp_path / "run")
    assert result.steps >= 64 and any("val_SR" in p for p in result.curves)
    assert opened == ["val-seen"]
    # evaluation of the CI navigator records its per-step TDE scale (metrics + histogram files)
    from akgvp.rl.evaluate import evaluate

    cfg = _cfg(root, True)
    ev = evaluate(result.best_checkpoint, cfg.model_copy(update={"eval": cfg.eval.model_copy(update={"episodes": "zeroshot-test"})}), tmp_path / "eval")
    assert "SR_prox" not in ev.metrics  # the second success reading is off by default
    steps = sum(r["L"] for r in ev.rows)
    assert len(ev.tde_scale) == steps == ev.metrics["tde_steps"]
    assert ev.metrics["tde_scale_mean"] == pytest.approx(float(ev.tde_scale.astype(np.float64).mean()))
    hist = json.loads((tmp_path / "eval" / "tde_scale.json").read_text())
    assert sum(hist["counts"]) == steps and (tmp_path / "eval" / "tde_scale.png").stat().st_size > 0
    on = cfg.eval.model_copy(update={"episodes": "zeroshot-test", "proximity_success": True})
    prox = evaluate(result.best_checkpoint, cfg.model_copy(update={"eval": on}), tmp_path / "eval-prox").metrics
    near = np.array([r["final_distance"] <= 1.5 for r in ev.rows])
    assert prox["SR_prox"] == pytest.approx(near.mean()) and prox["SR"] == ev.metrics["SR"]
