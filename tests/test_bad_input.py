"""Hostile or unlucky input, outside the harness: each is a clear exit 2 (or an InputError naming
the file, the field, what was expected in our words and what was given), never a traceback,
never a wrong number, nothing half-written."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from test_reliability import SAVN_FIXTURE, _cfg, _shadow, tiny_built  # noqa: F401  (tiny_built: a fixture)

from akgvp.cli import main
from akgvp.errors import InputError

os.environ.setdefault("HF_HUB_OFFLINE", "1")


def _exit(argv: list[str], capsys) -> tuple[int, str]:
    """``akgvp ARGV``'s exit status and stderr (argparse's usage errors included)."""
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


def _episode_file(tiny_built: Path, tmp_path: Path, split: str = "test") -> tuple[Path, Path, dict]:  # noqa: F811
    root = _shadow(tiny_built, tmp_path / "data", ("episodes",))
    file = root / "synthetic" / "tiny" / "episodes" / f"{split}.json"
    return root, file, json.loads(file.read_text())


# ------------------------------------------------------------------ silently wrong results


def test_an_impossible_public_episode_is_refused(tiny_built, tmp_path):  # noqa: F811
    """The public lists keep their own starts, but a target absent from the scene (``shortest:
    -1``) is no episode: it would score DTS = inf and L* = 0."""
    from akgvp.constants import CATEGORIES
    from akgvp.rl.context import open_episodes
    from akgvp.scenes.world import World

    root, file, data = _episode_file(tiny_built, tmp_path)
    data["header"]["source"] = "savn-pkl"
    ep = data["episodes"][0]
    scene = World.open(root / "synthetic" / "tiny" / "scenes", [ep["scene"]]).scenes[0]
    ep["target"] = next(c for i, c in enumerate(CATEGORIES) if not scene.categories_present[i])
    ep["shortest"] = -1
    file.write_text(json.dumps(data))
    with pytest.raises(InputError) as e:
        open_episodes(_cfg(root), "test")
    assert e.value.file == str(file) and e.value.field == "episodes[0].start" and "absent from the scene" in e.value.expected


@pytest.mark.parametrize("layer,value", [
    ({"train": {"lr": True}}, True), ({"train": {"total_steps": True}}, True), ({"eval": {"batch": True}}, True),
    ({"train": {"rewards": {"success": True}}}, True), ({"train": {"lr": "1e-4"}}, "1e-4"), ({"seed": 1.0}, 1.0),
])
def test_booleans_and_text_are_not_numbers(layer, value):
    from akgvp.rl.config import RunConfig

    with pytest.raises(Exception) as e:
        RunConfig.model_validate(layer)
    assert e.value.errors()[0]["input"] == value


def test_spec_check_refuses_a_boolean_learning_rate_and_navigator_option(tmp_path, capsys):
    head = "family: main\ntable: I\ntitle: t\nprofile: tiny\nweights: {clip-rn50: random-init}\n"
    (tmp_path / "a.yaml").write_text(head + "defaults: {train: {lr: true}}\nvariants: [{name: A}]\n")
    code, err = _exit(["spec", "check", str(tmp_path / "a.yaml")], capsys)
    assert code == 2 and "defaults.train.lr: expected a number (true/false is not a number), got True" in err
    (tmp_path / "b.yaml").write_text(head + "variants: [{name: A, overrides: {navigator: {name: akgvp-base, options: {hidden: true}}}}]\n")
    code, err = _exit(["spec", "check", str(tmp_path / "b.yaml")], capsys)
    assert code == 2 and "navigator.options.hidden: expected an integer (true/false is not a number)" in err


# ------------------------------------------------------------------ checkpoints


class _Payload:
    """Unpickling this runs ``open(marker, "w")``: what a malicious checkpoint would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.mark.parametrize("loader", ["akgvp.rl.checkpoint:load_checkpoint", "akgvp.pretrain.checkpoint:load_weights"])
def test_a_checkpoint_holding_code_is_refused_and_nothing_of_it_runs(tmp_path, loader):
    import importlib

    import torch

    marker = tmp_path / "ran"
    torch.save({"format": "akgvp-checkpoint", "model": _Payload(marker)}, tmp_path / "evil.pt")
    module, name = loader.split(":")
    with pytest.raises(InputError) as e:
        getattr(importlib.import_module(module), name)(tmp_path / "evil.pt")
    assert e.value.file == str(tmp_path / "evil.pt") and "holds pickled code" in e.value.got and "nothing in it was run" in e.value.got
    assert not marker.exists()
    (tmp_path / "text.pt").write_text("not a checkpoint")
    with pytest.raises(InputError, match="is not a torch checkpoint at all"):
        getattr(importlib.import_module(module), name)(tmp_path / "text.pt")


# ------------------------------------------------------------------ tracebacks -> exit 2


def test_an_empty_episode_list_is_a_clear_error(tiny_built, tmp_path):  # noqa: F811
    from akgvp.rl.context import open_episodes

    root, file, data = _episode_file(tiny_built, tmp_path, "val")
    file.write_text(json.dumps({**data, "episodes": []}))
    with pytest.raises(InputError) as e:
        open_episodes(_cfg(root), "val")
    assert e.value.file == str(file) and e.value.field == "episodes" and "at least one episode" in e.value.expected


def test_a_full_disk_in_scenes_build_names_the_scene_and_this_commands_options(tmp_path, monkeypatch, capsys):
    import numpy as np

    import akgvp.scenes.contract as contract

    def short_write(*_a, **_k):  # numpy's tofile on a full disk: no errno
        raise OSError("1048576 requested and 4096 written")

    monkeypatch.setattr(contract.np, "save", short_write)
    code, err = _exit(["scenes", "build", "--profile", "tiny", "--data-root", str(tmp_path), "--scenes", "FloorPlan1"], capsys)
    assert code == 2 and "FloorPlan1: disk space: expected free space" in err and "--data-root" in err
    assert not list((tmp_path / "synthetic" / "tiny" / "scenes").iterdir())  # nothing half-written
    monkeypatch.setattr(contract.np, "save", np.save)


def test_a_full_disk_in_train_names_run_dir_not_data_root(tmp_path, monkeypatch, capsys):
    from akgvp.errors import disk_full

    def full(cfg, run_dir, **_k):
        raise disk_full(Path(run_dir) / "checkpoints" / "last.pt", 10_000)

    monkeypatch.setattr("akgvp.rl.train.train", full)
    (tmp_path / "run.yaml").write_text("profile: tiny\n")
    code, err = _exit(["train", str(tmp_path / "run.yaml"), "--run-dir", str(tmp_path / "r")], capsys)
    assert code == 2 and "or pass another --run-dir)" in err and "--data-root" not in err and "--runs-root" not in err


def _savn(tmp_path: Path, name: str) -> Path:
    return shutil.copytree(SAVN_FIXTURE, tmp_path / "in" / name)


def test_scenes_import_of_floorplan0_is_refused(tmp_path, capsys):
    code, err = _exit(["scenes", "import", "--format", "savn", str(_savn(tmp_path, "FloorPlan0")), "--data-root", str(tmp_path)], capsys)
    assert code == 2 and "FloorPlan0: room_type: expected an iTHOR FloorPlan number" in err


def test_a_stale_sidecar_in_a_renamed_folder_is_refused(tmp_path, capsys):
    from toys import toy_scene

    from akgvp.scenes.savn.format import SIDECAR_FILE, export_savn

    folder = export_savn(toy_scene("FloorPlan1"), tmp_path / "in" / "FloorPlan5")  # exported, then renamed
    code, err = _exit(["scenes", "import", "--format", "savn", str(folder), "--data-root", str(tmp_path)], capsys)
    assert code == 2 and f"{folder / SIDECAR_FILE}: name: expected 'FloorPlan5', the name of its folder" in err


def test_world_open_refuses_a_scene_whose_folder_was_renamed(tmp_path):
    from toys import toy_scene

    from akgvp.scenes.contract import write_scene
    from akgvp.scenes.world import World

    write_scene(tmp_path / "FloorPlan2", toy_scene("FloorPlan1"))
    with pytest.raises(InputError) as e:
        World.open(tmp_path, ["FloorPlan2"])
    assert e.value.field == "name" and e.value.got == "FloorPlan1" and "'FloorPlan2'" in e.value.expected


@pytest.mark.parametrize("argv,flag", [
    (["evaluate", "--run-dir", "r", "--seed", "-1"], "--seed"),
    (["episodes", "build", "--seed", "-1"], "--seed"),
    (["features", "build", "--weights", "random-init", "--threads", "-1"], "--threads"),
    (["graph", "build", "--epsilon", "-1"], "--epsilon"),
    (["scenes", "build", "--workers", "0"], "--workers"),
    (["scenes", "build", "--seed", "true"], "--seed"),
])
def test_nonsense_numbers_on_the_command_line_are_usage_errors(argv, flag, capsys):
    code, err = _exit(argv, capsys)
    assert code == 2 and f"argument {flag}: expected " in err


@pytest.mark.parametrize("argv,flag", [
    (["episodes", "build", "--profile", "tiny", "--data-root", "{file}"], "--data-root"),
    (["graph", "build", "--profile", "tiny", "--data-root", "{tmp}", "--out", "{file}/graphs"], "--out"),
    (["scenes", "export", "--format", "savn", "--profile", "tiny", "--data-root", "{tmp}", "--out", "{file}"], "--out"),
    (["scenes", "show", "FloorPlan1", "--data-root", "{tmp}", "--out", "{tmp}"], "--out"),
])
def test_a_file_where_a_folder_goes_and_back_is_refused_first(argv, flag, tmp_path, capsys):
    file = tmp_path / "a-file"
    file.write_text("")
    code, err = _exit([a.format(file=file, tmp=tmp_path) for a in argv], capsys)
    assert code == 2 and f": {flag}: expected " in err and ("a file, not a folder" in err or "a folder, not a file" in err
                                                            or "is a file, not a folder" in err), err


@pytest.fixture
def run_dir(tiny_built, tmp_path):  # noqa: F811
    """A run folder of the tiny world: config.json and a checkpoint file (never loaded into a model)."""
    import torch

    from akgvp.rl.checkpoint import save_checkpoint

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(_cfg(tiny_built).model_dump_json())
    save_checkpoint(run / "checkpoints" / "best.pt", model=torch.nn.Linear(1, 1), optimizer=None, counters={})
    return run


def test_evaluate_refuses_files_where_folders_go_and_episodes_out_of_range(run_dir, tmp_path, capsys):
    file = tmp_path / "a-file"
    file.write_text("")
    code, err = _exit(["evaluate", "--run-dir", str(file)], capsys)
    assert code == 2 and f"{file}: --run-dir: expected a trained run folder" in err and "got 'a file, not a folder'" in err
    code, err = _exit(["evaluate", "--run-dir", str(run_dir), "--out", str(file / "eval")], capsys)
    assert code == 2 and f"got '{file} is a file, not a folder'" in err
    code, err = _exit(["evaluate", "--run-dir", str(run_dir), "--record", "99999", "--out", str(tmp_path / "ev")], capsys)
    assert code == 2 and "--record: expected episode indices in [0, 32) of this list, got [99999]" in err
    assert not (tmp_path / "ev").exists()  # refused before anything ran or was written


def test_a_train_config_with_a_key_twice_is_refused(tmp_path, capsys):
    (tmp_path / "run.yaml").write_text("profile: tiny\ntrain: {lr: 1.0e-3}\ntrain: {lr: 1.0}\n")
    code, err = _exit(["train", str(tmp_path / "run.yaml"), "--run-dir", str(tmp_path / "r")], capsys)
    assert code == 2 and "line 3: expected each key once per mapping, got \"'train' again" in err


# ------------------------------------------------------------------ messages


def test_a_folder_where_a_file_is_expected_says_so(tmp_path):
    from akgvp.io import read_json

    (tmp_path / "episodes.json").mkdir()
    with pytest.raises(InputError) as e:
        read_json(tmp_path / "episodes.json", "an episode list")
    assert e.value.got == "a folder, not a file"


@pytest.mark.parametrize("text,field,expected", [
    ("train: {lr: 1.0e-3}\nvariants: [{name: A}]\n", "train", "RunConfig fields such as 'train' go under 'defaults:'"),
    ("profile: tinyy\nvariants: [{name: A}]\n", "profile", "one of ['demo', 'paper', 'paper-size', 'tiny']"),
    ("variants: [{name: A, overrides: {train: {lrr: 1}}}]\n", "variants[0].overrides.train.lrr", "a typo? fields here: ['bf16'"),
])
def test_spec_errors_say_what_is_expected_in_our_words(tmp_path, text, field, expected):
    from akgvp.spec import check

    (tmp_path / "s.yaml").write_text("family: main\ntable: I\ntitle: t\n" + text)
    with pytest.raises(InputError) as e:
        check(tmp_path / "s.yaml")
    assert e.value.field == field and expected in e.value.expected and "Input should" not in str(e.value)


def test_non_finite_public_features_are_refused_when_read(tmp_path):
    """A NaN in the authors' ``clip_featuremap.hdf5`` is refused while importing, naming the state
    key and the fix, not written and refused at the next load with "rebuild the features"."""
    import h5py
    import numpy as np

    from akgvp.scenes.savn.features import read_savn_features
    from akgvp.scenes.savn.format import import_savn

    folder = _savn(tmp_path, "FloorPlan1")
    with h5py.File(folder / "clip_featuremap.hdf5", "r+") as f:
        key = sorted(f)[0]
        f[key][0, 0, 0, 0] = np.nan
    with pytest.raises(InputError) as e:
        read_savn_features(folder, import_savn(folder), shape=None)
    assert e.value.field == key and "finite feature values" in e.value.expected and "drop --features" in e.value.expected
