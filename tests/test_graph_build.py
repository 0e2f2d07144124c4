"""``akgvp graph build`` end to end on small on-disk worlds (tiny scale)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
from test_graph_toys import ROOM_OBJECTS, grid_scene

from akgvp.cli import main
from akgvp.constants import CATEGORY_INDEX, ROOM_TYPES
from akgvp.graph.artifact import load_graphs
from akgvp.graph.controller import HighLevelController
from akgvp.graph.discrete import DiscreteHighLevelController
from akgvp.paths import world_paths
from akgvp.profiles import get_profile
from akgvp.scenes.contract import write_scene

os.environ.setdefault("HF_HUB_OFFLINE", "1")
torch.set_num_threads(1)
TAG = "clip-rn50-tiny@random-init"


@pytest.fixture(scope="module")
def toy_world(tmp_path_factory):
    """The tiny profile's training scenes as 6 x 3 grid rooms, plus a store's objects.npy."""
    root = tmp_path_factory.mktemp("data")
    paths = world_paths("synthetic", "tiny", root)
    for name in get_profile("tiny").scenes("train"):
        from akgvp.constants import room_type_of, scene_number

        rt = room_type_of(name)
        objs = [(c, x, z + 0.5 * (scene_number(name) - 1)) for c, x, z in ROOM_OBJECTS[rt]]
        write_scene(paths.scene(name), grid_scene(name, rt, 6, 3 + scene_number(name), objs))
    obj = np.random.default_rng(0).normal(size=(22, 16)).astype(np.float32)
    obj /= np.linalg.norm(obj, axis=1, keepdims=True)
    paths.features(TAG).mkdir(parents=True)
    np.save(paths.features(TAG) / "objects.npy", obj)
    return root, paths, obj


def test_graph_build_cli_writes_all_graphs_and_pictures(toy_world, tmp_path, capsys):
    root, paths, obj = toy_world
    figs = tmp_path / "figs"
    rc = main(["graph", "build", "--profile", "tiny", "--data-root", str(root), "--zones", "3",
               "--figures", str(figs)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "kitchen" in out and "zone 0" in out and "Sink" in out
    for sub, kind in [("", "continuous"), ("", "discrete"), ("zeroshot", "continuous"), ("zeroshot", "discrete")]:
        graphs = load_graphs(paths.graphs(TAG) / sub, kind)
        assert list(graphs) == list(ROOM_TYPES)
        kg = graphs["kitchen"]
        assert kg.nodes.shape == (3, 16 if kind == "continuous" else 22) and kg.edges.shape == (3, 3)
        assert kg.manifest["scenes"] == ["FloorPlan1", "FloorPlan2"] and kg.manifest["epsilon"] == 0.5
        assert kg.manifest["encoder"] == TAG and kg.manifest["weights_stamp"]
        np.testing.assert_allclose(kg.edges, kg.edges.T, atol=1e-6)
        # held-out categories where they are placed (ROOM_OBJECTS): Laptop in bedrooms, LightSwitch
        # in bathrooms; seen by the full graphs, invisible to the zero-shot ones
        for rt, cat in (("bedroom", "Laptop"), ("bathroom", "LightSwitch")):
            freq = np.asarray(graphs[rt].manifest["zone_category_frequency"])[:, CATEGORY_INDEX[cat]]
            assert (not freq.any()) if sub else freq.any(), (sub, kind, rt, cat)
            if kind == "discrete":  # 22-d presence nodes
                present = graphs[rt].nodes[:, CATEGORY_INDEX[cat]]
                assert (not present.any()) if sub else present.any(), (sub, rt, cat)
        assert bool(kg.manifest["held_out"]) == bool(sub)
    assert sorted(p.name for p in figs.iterdir()) == sorted(
        [f"zones-{rt}.png" for rt in ROOM_TYPES] + [f"graph-{k}-{rt}.png" for k in ("continuous", "discrete") for rt in ROOM_TYPES])
    ctl = HighLevelController(load_graphs(paths.graphs(TAG)))
    st = ctl.initial_state(torch.tensor([0, 1]), torch.from_numpy(obj[[CATEGORY_INDEX["Fridge"], CATEGORY_INDEX["Chair"]]]))
    f_gra, _, info = ctl(st, torch.from_numpy(obj[[CATEGORY_INDEX["Sink"], CATEGORY_INDEX["Television"]]]), torch.ones(2, dtype=torch.bool))
    assert f_gra.shape == (2, 16) and (info["current_zone"] != info["target_zone"]).all()
    assert DiscreteHighLevelController(load_graphs(paths.graphs(TAG), "discrete")).dim == 22


def test_graph_build_missing_scenes_is_exit_2(tmp_path, capsys):
    rc = main(["graph", "build", "--profile", "tiny", "--data-root", str(tmp_path), "--no-figures"])
    assert rc == 2
    assert "akgvp: error:" in capsys.readouterr().err


def test_graph_build_on_the_synthetic_tiny_world(tiny_world_root, tmp_path, capsys):
    """The real synthetic tiny world (scenes shared read-only; own data root for the features)."""
    mine = world_paths("synthetic", "tiny", tmp_path)
    mine.base.mkdir(parents=True)
    (mine.base / "scenes").symlink_to(world_paths("synthetic", "tiny", tiny_world_root).scenes)
    obj = np.random.default_rng(1).normal(size=(22, 32)).astype(np.float32)
    mine.features(TAG).mkdir(parents=True)
    np.save(mine.features(TAG) / "objects.npy", obj / np.linalg.norm(obj, axis=1, keepdims=True))
    rc = main(["graph", "build", "--profile", "tiny", "--data-root", str(tmp_path), "--zones", "4", "--no-figures"])
    assert rc == 0
    graphs = load_graphs(mine.graphs(TAG))
    assert list(graphs) == list(ROOM_TYPES) and all(kg.n_zones == 4 and kg.dim == 32 for kg in graphs.values())
    assert all(np.isfinite(kg.edges).all() and (np.diag(kg.edges) > 0).all() for kg in graphs.values())
    assert "[continuous] kitchen: 2 rooms, M=4" in capsys.readouterr().out
