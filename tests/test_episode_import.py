"""``akgvp episodes import --format savn-pkl``: the public test_val_split pickles, read by a
restricted unpickler, mapped onto the world's scene states, checked, written as our lists."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
from test_zero_shot import bowl_scene

from akgvp.cli import main
from akgvp.constants import CATEGORY_INDEX
from akgvp.envs.episodes import SPLIT_FILES, Episode, load_episodes
from akgvp.paths import world_paths
from akgvp.scenes.contract import load_scene, write_scene

KITCHEN, LIVING = "FloorPlan22", "FloorPlan222"


@pytest.fixture
def world(tmp_path):
    """A savn world (paper-size names) of two Bowl/Fridge scenes written to disk."""
    paths = world_paths("savn", "paper-size", tmp_path / "data")
    scenes = {n: bowl_scene(n, 3 + i) for i, n in enumerate((KITCHEN, LIVING, "FloorPlan21"))}
    for n, sc in scenes.items():
        write_scene(paths.scene(n), sc)
    # as the world reads them (with their on-disk digests, which the lists' headers record)
    return tmp_path / "data", paths, {n: load_scene(paths.scene(n)) for n in scenes}


def entry(scene, goal, state):
    """One entry in the public layout (glove_embedding a numpy array, as in the repos)."""
    return {"scene": scene, "goal_object_type": goal, "state": state, "task_data": [f"{goal}|1|2|3"],
            "glove_embedding": np.random.default_rng(0).standard_normal(300).astype(np.float32)}


def write_pickles(folder, files: dict[str, list], protocol=2):
    (folder / "test_val_split").mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (folder / "test_val_split" / name).write_bytes(pickle.dumps(data, protocol=protocol))


def _import(root, folder, capsys=None):
    return main(["episodes", "import", "--format", "savn-pkl", str(folder), "--data-root", str(root)])


@pytest.mark.parametrize("protocol", [2, 4])
def test_public_pickles_become_our_episode_lists(world, tmp_path, protocol):
    root, paths, scenes = world
    k, lv = scenes[KITCHEN], scenes[LIVING]
    test = [entry(KITCHEN, "Fridge", "0.00|0.00|0|0"), entry(KITCHEN, "Bowl", "0.50|0.50|180|30")]
    write_pickles(tmp_path / "pub", {"kitchen_test_22.pkl": test, "living_room_test_22.pkl": [entry(LIVING, "Bowl", "1.00|0.00|90|0")],
                                     "kitchen_val_22.pkl": [entry("FloorPlan21", "Fridge", "0.5|0|45|0"), entry("FloorPlan21", "Bowl", "0|0|0|0")]},
                  protocol)
    assert _import(root, tmp_path / "pub") == 0
    got = load_episodes(paths.episodes / SPLIT_FILES["test"], scenes)
    s1 = next(s for s in range(k.n_states) if k.pose(s) == (0.5, 0.5, 180, 30))
    s2 = next(s for s in range(lv.n_states) if lv.pose(s) == (1.0, 0.0, 90, 0))
    bowl, fridge = CATEGORY_INDEX["Bowl"], CATEGORY_INDEX["Fridge"]
    assert got == [Episode(KITCHEN, "Fridge", 0, int(k.distances[0, fridge])), Episode(KITCHEN, "Bowl", s1, int(k.distances[s1, bowl])),
                   Episode(LIVING, "Bowl", s2, int(lv.distances[s2, bowl]))]  # room types in order: kitchen first
    zs = load_episodes(paths.episodes / SPLIT_FILES["zeroshot-test"], scenes)
    assert [e.target for e in zs] == ["Bowl", "Bowl"]
    assert [e.target for e in load_episodes(paths.episodes / SPLIT_FILES["val-seen"], scenes)] == ["Fridge"]
    assert len(load_episodes(paths.episodes / SPLIT_FILES["val"], scenes)) == 2


class Evil:
    """What a malicious episode file would carry: a call of os.system on load."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.mark.parametrize("payload", ["system", "eval", "class"])
def test_malicious_pickle_is_refused_and_nothing_runs(world, tmp_path, capsys, payload):
    root, paths, _ = world
    marker = tmp_path / "pwned"
    bad = {"system": Evil(marker), "eval": _EvalCall(marker), "class": Episode(KITCHEN, "Fridge", 0, 1)}[payload]
    write_pickles(tmp_path / "pub", {"kitchen_test_22.pkl": [entry(KITCHEN, "Fridge", "0|0|0|0")],
                                     "living_room_test_22.pkl": [entry(LIVING, "Bowl", "1|0|90|0"), {"scene": bad}]})
    assert _import(root, tmp_path / "pub") == 2
    err = capsys.readouterr().err
    want = {"system": "posix.system", "eval": "__builtin__.eval", "class": "akgvp.envs.episodes.Episode"}[payload]  # protocol 2 names builtins __builtin__
    assert "living_room_test_22.pkl" in err and want in err and "refused global" in err
    assert not marker.exists()
    assert not (paths.episodes / SPLIT_FILES["test"]).exists()  # the good file was not written either


class _EvalCall:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (eval, (f"open({str(self.marker)!r}, 'w')",))


@pytest.mark.parametrize(("bad", "field"), [
    (entry("FloorPlan9", "Fridge", "0|0|0|0"), "[1].scene"),
    (entry(KITCHEN, "Fridge", "7.25|0|0|0"), "[1].state"),
    (entry(KITCHEN, "Fridge", "0|0|0"), "[1].state"),
    (entry(KITCHEN, "Toaster", "0|0|0|0"), "[1].goal_object_type"),
    (entry(KITCHEN, "Unicorn", "0|0|0|0"), "[1].goal_object_type"),
    ({"scene": KITCHEN}, "[1]"),
])
def test_bad_entries_name_the_file_and_field(world, tmp_path, capsys, bad, field):
    root, paths, _ = world
    write_pickles(tmp_path / "pub", {"kitchen_test_22.pkl": [entry(KITCHEN, "Fridge", "0|0|0|0"), bad]})
    assert _import(root, tmp_path / "pub") == 2
    err = capsys.readouterr().err
    assert "kitchen_test_22.pkl" in err and field in err
    assert not (paths.episodes / SPLIT_FILES["test"]).exists()


def test_folder_without_public_files_is_an_input_error(world, tmp_path, capsys):
    root, _, _ = world
    (tmp_path / "empty").mkdir()
    assert _import(root, tmp_path / "empty") == 2
    assert "DIR" in capsys.readouterr().err
