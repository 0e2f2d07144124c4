"""The synthetic world: priors, layout regularities, renderer, CLI, top-down map."""

from __future__ import annotations

import argparse
import json
import re
from functools import cache

import numpy as np
import pytest
from PIL import Image

from akgvp.constants import CATEGORIES, ROOM_TYPES, room_type_of, scene_name
from akgvp.paths import world_paths
from akgvp.profiles import get_profile
from akgvp.scenes.contract import load_scene
from akgvp.scenes.synthetic import commands
from akgvp.scenes.synthetic.build import build_world, layout
from akgvp.scenes.synthetic.furnish import furnish
from akgvp.scenes.synthetic.render import render_position
from akgvp.scenes.topdown import render_topdown
from akgvp.seeding import rng

TINY = get_profile("tiny")
ID = re.compile(r"^[A-Za-z]+\|[+-]\d\d\.\d\d\|[+-]\d\d\.\d\d\|[+-]\d\d\.\d\d$")


@cache
def _room(room_type: str, i: int):
    for attempt in range(20):  # like the builder: a layout that does not fit is redrawn
        try:
            return furnish(room_type, rng(0, "test", room_type, i, attempt), 1.0)
        except ValueError:
            continue
    raise AssertionError(f"no {room_type} layout for key {i}")


def _rooms(room_type: str, n: int = 20):
    return [_room(room_type, i) for i in range(n)]


def _area(b) -> float:
    f = b.floor
    return float(((f[:, 2] - f[:, 0]) * (f[:, 3] - f[:, 1])).sum())


@pytest.fixture(scope="module")
def world(tiny_world_root):
    base = world_paths("synthetic", "tiny", tiny_world_root).scenes
    return [load_scene(base / n) for n in TINY.all_scenes()]


def test_every_tiny_scene_has_four_reachable_categories_and_thor_ids(world):
    assert [s.name for s in world] == TINY.all_scenes()
    for sc in world:
        assert sc.room_type == room_type_of(sc.name) and sc.source == "synthetic"
        assert int((np.asarray(sc.distances) >= 0).any(0).sum()) >= 4, sc.name
        assert all(ID.match(o.id) and o.id.startswith(o.category + "|") for o in sc.objects)
        assert sc.frames.shape[1:] == (64, 64, 3)
        assert sc.extra["generator_version"] >= 1 and sc.extra["seed"] == 0


def test_room_sizes_and_shapes_differ_by_type():
    areas = {rt: np.mean([_area(b) for b in _rooms(rt, 10)]) for rt in ROOM_TYPES}
    assert areas["bathroom"] < min(areas["kitchen"], areas["bedroom"]) < areas["living_room"]
    shapes = [b.shape for rt in ROOM_TYPES for b in _rooms(rt, 10)]
    assert {"rect", "L", "notch"} <= set(shapes)
    b = next(b for b in _rooms("living_room", 10) if b.shape == "L")
    x0, z0, x1, z1 = b.floor[:, 0].min(), b.floor[:, 1].min(), b.floor[:, 2].max(), b.floor[:, 3].max()
    assert _area(b) < (x1 - x0) * (z1 - z0) - 0.5 and len(b.walls) == 6


def test_category_priors_follow_the_room_types():
    freq = {rt: {c: np.mean([c in b.objects for b in _rooms(rt)]) for c in CATEGORIES} for rt in ROOM_TYPES}
    for c in ("StoveBurner", "Sink", "Fridge", "LightSwitch"):
        assert freq["kitchen"][c] == 1.0
    assert freq["bathroom"]["Sink"] == 1.0 and freq["bathroom"]["GarbageCan"] > 0.6
    assert freq["living_room"]["Television"] == 1.0 and freq["living_room"]["Chair"] > 0.6
    assert freq["bedroom"]["AlarmClock"] > 0.5 and freq["bedroom"]["CellPhone"] > 0.5
    for c in ("StoveBurner", "Fridge", "Microwave", "Toaster"):
        assert max(freq[rt][c] for rt in ROOM_TYPES if rt != "kitchen") == 0.0
    assert freq["kitchen"]["Television"] == freq["bathroom"]["Laptop"] == 0.0


def _prims_of(g, obj):
    return np.flatnonzero(g.owner == obj)


def _fp(g, i):
    return g.footprints()[i]


def _touch(a, b, tol=0.03) -> bool:
    return a[0] <= b[2] + tol and b[0] <= a[2] + tol and a[1] <= b[3] + tol and b[1] <= a[3] + tol


def test_kitchen_regularities_stove_in_counter_run_pans_on_burners_fridge_at_run_end():
    for b in _rooms("kitchen", 12):
        g = b.geometry()
        tops = [i for i, m in enumerate(g.materials) if m == "counter_top"]
        stove_tops = [i for i, m in enumerate(g.materials) if m == "stove_body" and g.boxes[i, 4] == 0.9]
        assert len(stove_tops) == 1
        st = _fp(g, stove_tops[0])
        assert sum(_touch(st, _fp(g, t), 0.01) for t in tops) >= 2  # counters on both sides
        burners = [o for o, c in enumerate(b.objects) if c == "StoveBurner"]
        assert len(burners) == 4
        centres = np.array([g.cylinders[i - g.n_boxes, :2] for o in burners for i in _prims_of(g, o)])
        assert all(st[0] <= x <= st[2] and st[1] <= z <= st[3] for x, z in centres)
        for o, c in enumerate(b.objects):
            main = _prims_of(g, o)[0]
            if c in ("Pan", "Pot"):
                body = [i for i in _prims_of(g, o) if i >= g.n_boxes][0]
                cx, cz = g.cylinders[body - g.n_boxes, :2]
                assert np.hypot(*(centres - [cx, cz]).T).min() < 1e-6
            if c in ("Toaster", "CoffeeMachine", "Microwave"):
                assert g.boxes[main, 1] == pytest.approx(0.9)
            if c == "Fridge":
                assert any(_touch(_fp(g, main), _fp(g, t), 0.05) for t in tops)
            if c == "Sink":
                sx, sz = (_fp(g, main)[:2] + _fp(g, main)[2:]) / 2
                assert any(_fp(g, t)[0] <= sx <= _fp(g, t)[2] and _fp(g, t)[1] <= sz <= _fp(g, t)[3] for t in tops)


def _furniture(g, label):
    out = []
    for f in g.furniture:
        if f["label"] == label:
            fp = g.footprints()[f["prims"]]
            out.append(np.array([fp[:, 0].min(), fp[:, 1].min(), fp[:, 2].max(), fp[:, 3].max()]))
    return out


def _rect_dist(r, p) -> float:
    return float(np.hypot(max(r[0] - p[0], 0, p[0] - r[2]), max(r[1] - p[1], 0, p[1] - r[3])))


def test_living_room_tv_faces_the_sofa_and_the_remote_is_near_it():
    faced = remotes = 0
    for b in _rooms("living_room", 12):
        g = b.geometry()
        (sofa,) = _furniture(g, "Sofa")
        sc = (sofa[:2] + sofa[2:]) / 2
        for o, c in enumerate(b.objects):
            if c == "Television":
                screen = _prims_of(g, o)[0]
                fc = g.front[screen]
                n = {0: (1, 0), 1: (-1, 0), 2: (0, 1), 3: (0, -1)}[int(fc)]
                tv = (_fp(g, screen)[:2] + _fp(g, screen)[2:]) / 2
                faced += float(np.dot(sc - tv, n)) > 1.0
            if c == "RemoteControl":
                p = (_fp(g, _prims_of(g, o)[0])[:2] + _fp(g, _prims_of(g, o)[0])[2:]) / 2
                assert _rect_dist(sofa, p) < 1.2
                remotes += 1
    assert faced >= 9 and remotes >= 6


def test_bedroom_clock_and_lamp_stand_by_the_bed_light_switch_by_the_door():
    near = total = 0
    for rt in ROOM_TYPES:
        for b in _rooms(rt, 8):
            g = b.geometry()
            door = next(op for op in g.openings if op["kind"] == "door")
            sw = _prims_of(g, b.objects.index("LightSwitch"))[0]
            x0, z0, x1, z1 = g.walls[door["wall"]]
            t = np.array([x1 - x0, z1 - z0]) / np.hypot(x1 - x0, z1 - z0)
            mid = np.array([x0, z0]) + t * np.mean(door["u"])
            assert np.hypot(*((_fp(g, sw)[:2] + _fp(g, sw)[2:]) / 2 - mid)) < 1.0
            if rt != "bedroom":
                continue
            (bed,) = _furniture(g, "Bed")
            for o, c in enumerate(b.objects):
                if c in ("AlarmClock", "DeskLamp"):
                    p = (_fp(g, _prims_of(g, o)[0])[:2] + _fp(g, _prims_of(g, o)[0])[2:]) / 2
                    total += 1
                    near += _rect_dist(bed, p) < 0.6
    assert total >= 6 and near >= 0.6 * total


def test_rendered_frames_agree_with_visibility_and_categories_look_different():
    prof = get_profile("demo")
    geom, cats, positions, vis, _, _ = layout("FloorPlan3", prof, 0)
    vis = vis.reshape(len(positions), 16, -1)
    order = np.argsort(-vis.any(1).sum(1))[:3]
    shown = agree = 0
    colours: dict[str, list] = {}
    for p in order:
        frames, ids, dist = render_position(geom, positions[p], 128, with_ids=True)
        for v in range(16):
            for o in np.flatnonzero(vis[p, v]):
                shown += 1
                agree += (ids[v] == o).any()
            for o in np.unique(ids[v][ids[v] >= 0]):
                colours.setdefault(cats[o], []).append(frames[v][ids[v] == o].mean(0))
    assert shown > 10 and agree >= 0.9 * shown
    means = {c: np.mean(v, 0) for c, v in colours.items()}
    keys = sorted(means)
    pairs = [(a, b) for i, a in enumerate(keys) for b in keys[i + 1 :]]
    assert len(keys) >= 4
    assert sum(np.linalg.norm(means[a] - means[b]) > 20 for a, b in pairs) >= 0.8 * len(pairs)
    f = frames[1]  # heading 0, horizon 30
    assert len(np.unique(f.reshape(-1, 3), axis=0)) > 200


def test_layout_is_deterministic_from_seed_and_name():
    a, b = furnish("bedroom", rng(0, "synthetic", "FloorPlan301", 0), 1.0), furnish("bedroom", rng(0, "synthetic", "FloorPlan301", 0), 1.0)
    assert a.boxes == b.boxes and a.objects == b.objects
    c = furnish("bedroom", rng(0, "synthetic", "FloorPlan302", 0), 1.0)
    assert c.boxes != a.boxes


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    commands.register(parser.add_subparsers(dest="cmd", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_build_is_resumable_and_rebuilds_a_changed_seed(tmp_path, capsys):
    name = scene_name("bathroom", 21)
    assert _run(["build", "--profile", "tiny", "--data-root", str(tmp_path), "--scenes", name]) == 0
    path = world_paths("synthetic", "tiny", tmp_path).scene(name)
    stamp = (path / "frames.npy").stat().st_mtime_ns
    assert build_world("tiny", tmp_path, names=[name], progress=False)[0][1] == "skipped"
    assert (path / "frames.npy").stat().st_mtime_ns == stamp
    assert build_world("tiny", tmp_path, seed=5, names=[name], progress=False)[0][1] == "built"
    assert json.loads((path / "scene.json").read_text())["extra"]["seed"] == 5
    from akgvp.errors import InputError

    with pytest.raises(InputError, match="--scenes"):
        _run(["build", "--profile", "tiny", "--data-root", str(tmp_path), "--scenes", "FloorPlan999"])


def test_show_writes_views_beside_the_map_and_verify_passes(tiny_world_root, tmp_path, capsys):
    out = tmp_path / "sheet.png"
    assert _run(["show", "FloorPlan1", "--profile", "tiny", "--data-root", str(tiny_world_root), "--out", str(out)]) == 0
    img = Image.open(out)
    assert img.width > 4 * 160 and img.height > 2 * 160
    assert _run(["verify", "--profile", "tiny", "--data-root", str(tiny_world_root)]) == 0
    assert "16/16 scenes verified" in capsys.readouterr().out


def test_topdown_map_with_and_without_geometry(world):
    from toys import toy_scene

    for sc in (world[0], toy_scene()):
        img, tf = render_topdown(sc)
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        px = tf.to_pixel(np.array([[o.position[0], o.position[2]] for o in sc.objects]))
        assert (px >= 0).all() and (px[:, 0] < img.shape[1]).all() and (px[:, 1] < img.shape[0]).all()
        np.testing.assert_allclose(tf.to_metric(tf.to_pixel(np.asarray(sc.positions))), np.asarray(sc.positions), atol=1e-5)
        assert tf.to_pixel([[0.0, 1.0]])[0, 1] < tf.to_pixel([[0.0, 0.0]])[0, 1]


def test_frames_are_stored_at_the_profiles_frame_size_with_the_encoders_resampling():
    """The demo renders at 224 px and stores 64 px (``Profile.frame_size``): the stored frames are
    the render resized by ``resize_frames``, and the size is part of what makes a scene current."""
    from dataclasses import replace

    from akgvp.scenes.synthetic.build import generate_scene, params
    from akgvp.scenes.synthetic.render import resize_frames

    small = replace(TINY, frame_size=16)
    name = scene_name("bathroom", 21)
    scene = generate_scene(name, small)
    assert scene.frames.shape[1:] == (16, 16, 3)
    geom = layout(name, small, 0)[0]
    views = render_position(geom, scene.positions[0], TINY.image_size)
    assert np.array_equal(scene.frames[: len(views)], resize_frames(views, 16))
    assert params(small) != params(TINY) and "frame_size" not in params(TINY)
    assert get_profile("demo").stored_frame_size == 64 and get_profile("paper-size").stored_frame_size == 224
