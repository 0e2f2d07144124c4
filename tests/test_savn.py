"""The public SAVN / HOZ offline format: the hand-written fixture, round trips, malformed input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from networkx.readwrite import json_graph
from toys import toy_scene

import akgvp.cli
import akgvp.scenes.cli
from akgvp.cli import main
from akgvp.constants import CATEGORY_INDEX
from akgvp.errors import InputError
from akgvp.scenes.contract import load_scene, write_scene
from akgvp.scenes.savn import export_savn, import_savn, scene_differences
from akgvp.scenes.savn.features import read_savn_features

FIXTURE = Path(__file__).parent / "fixtures" / "savn" / "FloorPlan1"
FRIDGE = "Fridge|+00.50|+00.90|+00.00"
SINK = "Sink|-00.40|+00.95|+00.25|SinkBasin"


@pytest.fixture
def fixture_copy(tmp_path) -> Path:
    return Path(shutil.copytree(FIXTURE, tmp_path / "FloorPlan1"))


def _edit_json(file: Path, edit) -> None:
    data = json.loads(file.read_text())
    edit(data)
    file.write_text(json.dumps(data))


def test_fixture_imports_to_the_expected_states():
    scene = import_savn(FIXTURE)
    assert (scene.name, scene.room_type, scene.grid_size, scene.source) == ("FloorPlan1", "kitchen", 0.25, "savn")
    assert scene.positions.tolist() == [[0.0, 0.0], [0.25, 0.0], [0.0, 0.25]] and scene.n_states == 48
    assert scene.fov == 90.0 and scene.extra["savn"]["non_goal_objects"] == 1  # the Mug


def test_fixture_transitions_follow_graph_edges():
    scene = import_savn(FIXTURE)
    s = scene.state_of_key

    def nxt(key: str, action: int) -> str:
        return scene.key(int(scene.transitions[s[key], action]))

    assert nxt("0.00|0.00|90|0", 0) == "0.25|0.00|90|0"
    assert nxt("0.00|0.00|0|30", 0) == "0.00|0.25|0|30"
    assert nxt("0.00|0.25|135|0", 0) == "0.25|0.00|135|0"  # diagonal move
    assert nxt("0.25|0.00|315|0", 0) == "0.25|0.00|315|0"  # neighbour cell, but no edge: blocked
    assert nxt("0.00|0.00|45|0", 0) == "0.00|0.00|45|0"  # no position there
    assert nxt("0.00|0.00|0|0", 1) == "0.00|0.00|315|0" and nxt("0.00|0.00|315|0", 2) == "0.00|0.00|0|0"
    assert nxt("0.25|0.00|90|0", 3) == "0.25|0.00|90|30" and nxt("0.25|0.00|90|30", 3) == "0.25|0.00|90|30"
    assert nxt("0.25|0.00|90|30", 4) == "0.25|0.00|90|0" and nxt("0.25|0.00|90|0", 4) == "0.25|0.00|90|0"


def test_fixture_visibility_objects_frames_and_distances():
    scene = import_savn(FIXTURE)
    seen = {scene.key(s): [scene.objects[o].id for o in scene.visible(s)] for s in range(scene.n_states)}
    assert {k: v for k, v in seen.items() if v} == {
        "0.25|0.00|90|0": [FRIDGE], "0.25|0.00|90|30": [FRIDGE], "0.00|0.25|270|0": [SINK],
        "0.00|0.25|270|30": [SINK], "0.00|0.00|315|30": [SINK],
    }
    assert [(o.category, o.position) for o in scene.objects] == [("Fridge", (0.5, 0.9, 0.0)), ("Sink", (-0.4, 0.95, 0.25))]
    np.testing.assert_array_equal(scene.frames[scene.state_of_key["0.25|0.00|90|30"]], np.full((4, 4, 3), (80, 60, 200)))
    start = scene.state_of_key["0.00|0.00|90|0"]
    assert scene.distances[start, CATEGORY_INDEX["Fridge"]] == 1  # MoveAhead
    assert scene.distances[start, CATEGORY_INDEX["Sink"]] == 4  # 3 x RotateLeft, LookDown
    assert scene.distances[start, CATEGORY_INDEX["Pot"]] == -1


def test_imported_scene_satisfies_the_contract(tmp_path):
    write_scene(tmp_path / "s", import_savn(FIXTURE))
    assert load_scene(tmp_path / "s", verify=True).n_states == 48


@pytest.mark.parametrize("scene", [toy_scene(), toy_scene("FloorPlan205", width=4, depth=3, grid=0.25, image=6)],
                         ids=["kitchen-0.5m", "living-0.25m"])
def test_round_trip_of_synthetic_scenes(tmp_path, scene):
    folder = export_savn(scene, tmp_path / scene.name)
    assert scene_differences(scene, import_savn(folder)) == []
    # Other groups' reader: networkx node-link graph, moves along its edges.
    graph = json_graph.node_link_graph(json.loads((folder / "graph.json").read_text()), edges="links").to_directed()
    s = 0
    assert set(graph.neighbors(scene.key(s))) == {scene.key(int(t)) for t in scene.transitions[s] if t != s}
    with h5py.File(folder / "images.hdf5") as f:
        np.testing.assert_array_equal(f[scene.key(5)][()], scene.frames[5])


def test_round_trip_of_a_generated_synthetic_scene(tmp_path):
    build = pytest.importorskip("akgvp.scenes.synthetic.build")
    from akgvp.profiles import get_profile

    scene = build.generate_scene("FloorPlan201", get_profile("tiny"), seed=0)
    digest = write_scene(tmp_path / "a" / scene.name, scene)
    back = import_savn(export_savn(load_scene(tmp_path / "a" / scene.name), tmp_path / "savn" / scene.name))
    assert scene_differences(scene, back) == []
    assert write_scene(tmp_path / "b" / scene.name, back) == digest  # byte-identical scene folder content


def test_round_trip_of_the_tiny_synthetic_world(request, tmp_path):
    try:
        root = Path(request.getfixturevalue("tiny_world_root"))
    except pytest.FixtureLookupError:
        pytest.skip("no tiny_world_root fixture in conftest yet")
    folders = sorted(p.parent for p in root.rglob("scene.json"))[:2]
    assert folders, f"no scene folders under {root}"
    for d in folders:
        scene = load_scene(d)
        assert scene_differences(scene, import_savn(export_savn(scene, tmp_path / scene.name))) == []


def test_without_sidecar_the_public_files_alone_import(tmp_path):
    scene = toy_scene("FloorPlan3")
    folder = export_savn(scene, tmp_path / "FloorPlan3")
    (folder / "akgvp.json").unlink()
    back = import_savn(folder)
    assert scene_differences(scene, back) == ["source", "objects", "extra"]
    np.testing.assert_array_equal(back.transitions, scene.transitions)


def test_export_refuses_moves_the_format_cannot_hold(tmp_path):
    scene = toy_scene()
    scene.transitions = scene.transitions.copy()
    scene.transitions[0, 0] = 16 * 5  # a jump two cells away
    with pytest.raises(InputError, match="MoveAhead one grid step"):
        export_savn(scene, tmp_path / "x")


def test_missing_key_names_file_and_key(fixture_copy):
    _edit_json(fixture_copy / "graph.json", lambda d: d.pop("links"))
    with pytest.raises(InputError, match=r"graph\.json: links: expected a list"):
        import_savn(fixture_copy)


def test_grid_point_without_z(fixture_copy):
    _edit_json(fixture_copy / "grid.json", lambda d: d[1].pop("z"))
    with pytest.raises(InputError, match=r"grid\.json: \[1\]"):
        import_savn(fixture_copy)


def test_wrong_frame_shape_names_the_state(fixture_copy):
    with h5py.File(fixture_copy / "images.hdf5", "a") as f:
        del f["0.00|0.25|90|0"]
        f.create_dataset("0.00|0.25|90|0", data=np.zeros((4, 4), dtype=np.uint8))
    with pytest.raises(InputError, match=r"images\.hdf5: 0\.00\|0\.25\|90\|0: expected a uint8 frame of shape \(4, 4, 3\)"):
        import_savn(fixture_copy)


def test_visible_state_not_in_graph(fixture_copy):
    _edit_json(fixture_copy / "visible_object_map_1.5.json", lambda d: d[FRIDGE].append("9.00|9.00|0|0"))
    with pytest.raises(InputError, match=r"visible_object_map_1\.5\.json: Fridge\|.*\[2\]: expected a state of graph\.json"):
        import_savn(fixture_copy)


def test_missing_view_and_foreign_edge(fixture_copy, tmp_path):
    other = Path(shutil.copytree(fixture_copy, tmp_path / "other" / "FloorPlan1"))
    _edit_json(fixture_copy / "graph.json", lambda d: (
        d["nodes"].remove({"id": "0.25|0.00|45|30"}),
        d.__setitem__("links", [x for x in d["links"] if "0.25|0.00|45|30" not in x.values()])))
    with pytest.raises(InputError, match=r"all 16 views.*missing 0\.25\|0\.00\|45\|30"):
        import_savn(fixture_copy)
    kept = import_savn(fixture_copy, incomplete="drop")
    assert kept.positions.tolist() == [[0.0, 0.0], [0.0, 0.25]] and kept.extra["savn"]["dropped_positions"] == [[0.25, 0.0]]
    assert kept.key(int(kept.transitions[kept.state_of_key["0.00|0.00|90|0"], 0])) == "0.00|0.00|90|0"
    _edit_json(other / "graph.json", lambda d: d["links"].append({"source": "0.00|0.00|0|0", "target": "0.25|0.00|0|0"}))
    with pytest.raises(InputError, match=r"graph\.json: links: expected edges of single actions"):
        import_savn(other)


def test_other_horizons_are_rejected_or_dropped(fixture_copy):
    def add_60(d):
        d["nodes"].append({"id": "0.00|0.00|0|60"})
        d["links"].append({"source": "0.00|0.00|0|30", "target": "0.00|0.00|0|60"})

    _edit_json(fixture_copy / "graph.json", add_60)
    _edit_json(fixture_copy / "visible_object_map_1.5.json", lambda d: d[SINK].append("0.00|0.00|0|60"))
    with pytest.raises(InputError, match="--horizons drop"):
        import_savn(fixture_copy)
    scene = import_savn(fixture_copy, horizons="drop")
    assert scene.n_states == 48 and scene.extra["savn"]["dropped_horizon_states"] == 1


def test_bad_rotation_and_object_id(fixture_copy, tmp_path):
    other = Path(shutil.copytree(fixture_copy, tmp_path / "o" / "FloorPlan1"))
    _edit_json(fixture_copy / "graph.json", lambda d: d["nodes"].append({"id": "0.00|0.00|30|0"}))
    with pytest.raises(InputError, match="8 headings of 45 deg"):
        import_savn(fixture_copy)
    _edit_json(other / "visible_object_map_1.5.json", lambda d: d.__setitem__("Fridge", []))
    with pytest.raises(InputError, match=r"Fridge: expected an object id 'Type\|x\|y\|z'"):
        import_savn(other)


def test_precomputed_features_in_state_order():
    scene = import_savn(FIXTURE)
    feats = read_savn_features(FIXTURE, scene, shape=None)
    assert feats.shape == (48, 4, 7, 7) and feats.dtype == np.float16
    np.testing.assert_allclose(feats[:, 0, 0, 0], np.arange(48) / 10, rtol=1e-3)
    with pytest.raises(InputError, match=r"clip_featuremap\.hdf5: .*expected a feature map of shape \(1, 2048, 7, 7\)"):
        read_savn_features(FIXTURE, scene)


@pytest.fixture
def scene_cli(monkeypatch):
    monkeypatch.setattr(akgvp.cli, "COMMAND_MODULES", ("akgvp.scenes.cli",))
    monkeypatch.setattr(akgvp.scenes.cli, "SCENE_COMMAND_MODULES", ("akgvp.scenes.savn.commands",))
    return main


def test_cli_import_then_export(tmp_path, scene_cli):
    assert scene_cli(["scenes", "import", "--format", "savn", str(FIXTURE.parent), "--data-root", str(tmp_path),
                      "--profile", "tiny"]) == 0
    imported = tmp_path / "savn" / "tiny" / "scenes" / "FloorPlan1"
    assert load_scene(imported, verify=True).n_states == 48
    assert scene_cli(["scenes", "export", "--format", "savn", "--scene-dir", str(imported),
                      "--out", str(tmp_path / "out")]) == 0
    assert scene_differences(load_scene(imported), import_savn(tmp_path / "out" / "FloorPlan1")) == []


def test_cli_malformed_input_is_one_line_exit_2(fixture_copy, tmp_path, scene_cli, capsys):
    _edit_json(fixture_copy / "graph.json", lambda d: d.pop("nodes"))
    code = scene_cli(["scenes", "import", "--format", "savn", str(fixture_copy), "--data-root", str(tmp_path)])
    last = capsys.readouterr().err.strip().splitlines()[-1]  # above it: the progress bar
    assert code == 2 and last.startswith("akgvp: error: ") and "graph.json: nodes: expected a list" in last


def test_precomputed_features_become_the_feature_store(fixture_copy, tmp_path):
    import torch

    from akgvp.encoders import create_encoder
    from akgvp.encoders.store import FeatureStore
    from akgvp.scenes.savn.features import write_feature_store
    from akgvp.scenes.world import World

    torch.set_num_threads(1)
    encoder = create_encoder("clip-rn50", "random-init", scale="tiny")
    shape = tuple(encoder.image_shape)
    write_scene(tmp_path / "scenes" / "FloorPlan1", import_savn(fixture_copy))
    world = World.open(tmp_path / "scenes", ["FloorPlan1"])
    scene = world.scenes[0]
    feats = np.random.default_rng(0).standard_normal((scene.n_states, *shape)).astype(np.float32)
    with h5py.File(fixture_copy / "clip_featuremap.hdf5", "w") as f:
        for s in range(scene.n_states):
            f.create_dataset(scene.key(s), data=feats[s][None])
    status = write_feature_store(world, {"FloorPlan1": fixture_copy}, encoder, tmp_path / "store", progress=False)
    assert status == {"FloorPlan1": "written"}
    store = FeatureStore.open(tmp_path / "store", world, verify=True)
    np.testing.assert_array_equal(store.gather(np.array([3, 17, 40])), feats[[3, 17, 40]].astype(np.float16))
    assert store.object_features.shape == (22, encoder.object_dim)
    assert store.scene("FloorPlan1").manifest["compute"] == "precomputed:clip_featuremap.hdf5"
    assert write_feature_store(world, {"FloorPlan1": fixture_copy}, encoder, tmp_path / "store", progress=False) == {
        "FloorPlan1": "up-to-date"}
