"""Contract tests on synthetic scenes: moves vs geometry, BFS oracle, line of sight, determinism,
malformed folders."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from akgvp.constants import CATEGORIES, HORIZONS, ROTATIONS, VISIBILITY_DISTANCE
from akgvp.errors import InputError
from akgvp.paths import world_paths
from akgvp.profiles import get_profile
from akgvp.scenes.contract import load_scene
from akgvp.scenes.grid import HEADING_STEPS, split_state
from akgvp.scenes.synthetic.build import build_world
from akgvp.scenes.synthetic.geometry import AGENT_RADIUS, EYE_HEIGHT, Geometry
from akgvp.scenes.synthetic.visibility import sample_points

TINY = get_profile("tiny")


@pytest.fixture(scope="module")
def scenes(tiny_world_root):
    base = world_paths("synthetic", "tiny", tiny_world_root).scenes
    return [load_scene(base / n) for n in TINY.all_scenes()]


def _geom(scene) -> Geometry:
    return Geometry.from_json(scene.extra["geometry"])


# ------------------------------------------------------------------ transitions vs geometry
def _seg_dist(p, a, b) -> float:
    ab, ap = b - a, p - a
    t = min(1.0, max(0.0, float(ap @ ab) / max(float(ab @ ab), 1e-12)))
    return float(np.hypot(*(ap - t * ab)))


def _exact_clearance(geom: Geometry, p: np.ndarray) -> float:
    """Distance from ``p`` to the nearest wall segment or blocking footprint (plain geometry)."""
    d = min(_seg_dist(p, w[:2], w[2:]) for w in geom.walls)
    for (x0, z0, x1, z1), blocks in zip(geom.footprints(), geom.blocks, strict=True):
        if blocks:
            dx, dz = max(x0 - p[0], 0, p[0] - x1), max(z0 - p[1], 0, p[1] - z1)
            d = min(d, math.hypot(dx, dz))
    return d


def test_move_ahead_at_45_degrees_moves_x_and_z_and_respects_geometry(scenes):
    diagonal = failed_into_wall = 0
    for sc in scenes[::3]:
        geom, pos, g = _geom(sc), np.asarray(sc.positions, dtype=np.float64), sc.grid_size
        cells = {tuple(np.rint(p / g).astype(int)) for p in pos}
        for s in range(0, sc.n_states, 2):
            p, r, _ = split_state(s)
            nxt = int(sc.transitions[s, 0])
            step = HEADING_STEPS[r] * g
            target = pos[p] + step
            if nxt != s:
                moved = pos[split_state(nxt)[0]] - pos[p]
                np.testing.assert_allclose(moved, step, atol=1e-6)
                diagonal += int(ROTATIONS[r] % 90 == 45)
                path = [pos[p] + f * step for f in np.linspace(0, 1, 11)]
                assert min(_exact_clearance(geom, q) for q in path) >= AGENT_RADIUS - 0.06
            else:
                inside = geom.inside_floor(target[None])[0]
                if not inside:
                    failed_into_wall += 1
                    continue
                if tuple(np.rint(target / g).astype(int)) in cells:
                    path = [pos[p] + f * step for f in np.linspace(0, 1, 11)]
                    assert min(_exact_clearance(geom, q) for q in path) < AGENT_RADIUS + 0.06
    assert diagonal > 0 and failed_into_wall > 0


def test_move_ahead_into_a_wall_fails_and_is_reported_unchanged(scenes):
    sc = scenes[0]
    geom = _geom(sc)
    pos = np.asarray(sc.positions, dtype=np.float64)
    # the position nearest a wall, facing that wall
    for p in np.argsort([_exact_clearance(geom, q) for q in pos])[:3]:
        for r in range(len(ROTATIONS)):
            if not geom.inside_floor((pos[p] + HEADING_STEPS[r] * sc.grid_size)[None])[0]:
                s = p * 16 + r * 2
                assert sc.transitions[s, 0] == s
                return
    pytest.fail("no position faces a wall")


# ------------------------------------------------------------------ shortest paths vs BFS
@pytest.mark.parametrize("k", [0, 5, 10, 15])
def test_shortest_paths_match_a_networkx_bfs_oracle(scenes, k):
    sc = scenes[k]
    graph = nx.DiGraph()
    graph.add_nodes_from(range(sc.n_states))
    graph.add_edges_from((s, int(t)) for s in range(sc.n_states) for t in sc.transitions[s] if int(t) != s)
    rev = graph.reverse()
    vis = sc.category_visible
    for c in range(len(CATEGORIES)):
        goals = np.flatnonzero(vis[:, c])
        expect = np.full(sc.n_states, -1)
        if len(goals):
            rev.add_node("goal")
            rev.add_edges_from(("goal", int(gs)) for gs in goals)
            for node, d in nx.single_source_shortest_path_length(rev, "goal").items():
                if node != "goal":
                    expect[node] = d - 1
            rev.remove_node("goal")
        np.testing.assert_array_equal(np.asarray(sc.distances[:, c]), expect, err_msg=f"{sc.name} {CATEGORIES[c]}")


# ------------------------------------------------------------------ visibility vs brute force
def _ray_box(o, d, b):
    t0, t1 = -math.inf, math.inf
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if not b[k] <= o[k] <= b[k + 3]:
                return math.inf
            continue
        a, c = (b[k] - o[k]) / d[k], (b[k + 3] - o[k]) / d[k]
        t0, t1 = max(t0, min(a, c)), min(t1, max(a, c))
    return t0 if t0 <= t1 and t0 > 0 else math.inf


def _ray_cyl(o, d, c):
    cx, cz, r, y0, y1 = c
    best = math.inf
    ox, oz = o[0] - cx, o[2] - cz
    a = d[0] ** 2 + d[2] ** 2
    if a > 1e-12 and ox * ox + oz * oz > r * r:
        b, cc = 2 * (ox * d[0] + oz * d[2]), ox * ox + oz * oz - r * r
        disc = b * b - 4 * a * cc
        if disc >= 0:
            t = (-b - math.sqrt(disc)) / (2 * a)
            if t > 0 and y0 <= o[1] + t * d[1] <= y1:
                best = t
    for yc, outside in ((y1, o[1] > y1), (y0, o[1] < y0)):
        if outside and abs(d[1]) > 1e-12:
            t = (yc - o[1]) / d[1]
            if t > 0 and (ox + t * d[0]) ** 2 + (oz + t * d[2]) ** 2 <= r * r:
                best = min(best, t)
    return best


def _crosses(o2, d2, w):
    x0, z0, x1, z1 = w
    if x0 == x1:
        if abs(d2[0]) < 1e-12:
            return math.inf
        t = (x0 - o2[0]) / d2[0]
        z = o2[1] + t * d2[1]
        return t if t > 1e-9 and z0 - 1e-7 <= z <= z1 + 1e-7 else math.inf
    if abs(d2[1]) < 1e-12:
        return math.inf
    t = (z0 - o2[1]) / d2[1]
    x = o2[0] + t * d2[0]
    return t if t > 1e-9 and x0 - 1e-7 <= x <= x1 + 1e-7 else math.inf


def _brute_visible(geom, xz, rot, hor, pts, owner, n_obj):
    """Per object: (visible, borderline) by plain per-point line of sight."""
    eye = np.array([xz[0], EYE_HEIGHT, xz[1]])
    psi, th = math.radians(rot), math.radians(hor)
    fwd = np.array([math.sin(psi) * math.cos(th), -math.sin(th), math.cos(psi) * math.cos(th)])
    right = np.array([math.cos(psi), 0.0, -math.sin(psi)])
    up = np.cross(fwd, right)  # left-handed (Unity) frame: up = forward x right
    vis, border = np.zeros(n_obj, bool), np.zeros(n_obj, bool)
    for q, o in zip(pts, owner, strict=True):
        d = q - eye
        f, x, y = d @ fwd, d @ right, d @ up
        horiz = math.hypot(d[0], d[2])
        dist = math.hypot(horiz, max(q[1] - EYE_HEIGHT, 0.0))
        margins = [VISIBILITY_DISTANCE - dist, f, f - abs(x), f - abs(y)]
        if min(margins) < -1e-6:
            continue
        ts = [_ray_box(eye, d, b) for b in geom.boxes] + [_ray_cyl(eye, d, c) for c in geom.cylinders]
        ts += [_crosses(eye[[0, 2]], d[[0, 2]], w) for w in geom.walls]
        tmin = min(ts)
        if abs(tmin - (1 - 1e-4)) < 1e-5 or min(margins) < 1e-6:
            border[o] = True
        if tmin >= 1 - 1e-4:
            vis[o] = True
    return vis, border


@pytest.mark.parametrize("k", [0, 4, 9, 13])
def test_visibility_matches_a_brute_force_line_of_sight_check(scenes, k):
    sc = scenes[k]
    geom = _geom(sc)
    pts, owner = sample_points(geom)
    n_obj = len(sc.objects)
    checked = seen = 0
    rng = np.random.default_rng(k)
    for s in rng.choice(sc.n_states, size=min(40, sc.n_states), replace=False):
        p, r, h = split_state(int(s))
        vis, border = _brute_visible(geom, np.asarray(sc.positions[p], dtype=np.float64), ROTATIONS[r], HORIZONS[h], pts, owner, n_obj)
        got = np.zeros(n_obj, bool)
        got[np.asarray(sc.visible(int(s)))] = True
        bad = (vis != got) & ~border
        assert not bad.any(), f"{sc.name} state {s}: objects {np.flatnonzero(bad)}"
        checked += n_obj
        seen += int(got.sum())
    assert seen > 0 and checked > seen


# ------------------------------------------------------------------ determinism
def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_byte_identical_scene_files(tmp_path):
    names = ["FloorPlan401", "FloorPlan22"]
    build_world("tiny", tmp_path / "a", seed=3, names=names, progress=False)
    build_world("tiny", tmp_path / "b", seed=3, names=names, progress=False)
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a.keys() == b.keys() and len(a) == 2 * 7
    assert all(a[k] == b[k] for k in a)
    build_world("tiny", tmp_path / "c", seed=4, names=names[:1], progress=False)
    c = _files(tmp_path / "c")
    key = next(k for k in c if k.endswith("frames.npy"))
    assert c[key] != a[key]


# ------------------------------------------------------------------ malformed folders
@pytest.fixture()
def scene_copy(tiny_world_root, tmp_path):
    src = world_paths("synthetic", "tiny", tiny_world_root).scene("FloorPlan422")
    dst = tmp_path / "FloorPlan422"
    shutil.copytree(src, dst)
    return dst


def test_truncated_frames_are_rejected_naming_the_file(scene_copy):
    f = scene_copy / "frames.npy"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    with pytest.raises(InputError) as e:
        load_scene(scene_copy)
    assert "frames.npy" in str(e.value)


def test_a_bad_json_field_is_rejected_naming_file_and_field(scene_copy):
    meta = json.loads((scene_copy / "scene.json").read_text())
    meta["grid_size"] = "half a metre"
    (scene_copy / "scene.json").write_text(json.dumps(meta))
    with pytest.raises(InputError) as e:
        load_scene(scene_copy)
    assert "scene.json" in str(e.value) and "grid_size" in str(e.value)
    (scene_copy / "scene.json").write_text("{not json")
    with pytest.raises(InputError, match="scene.json"):
        load_scene(scene_copy)


def test_a_transition_into_another_heading_is_rejected(scene_copy):
    t = np.load(scene_copy / "transitions.npy")
    t[0, 0] = 2  # state 0 (heading 0) -> state 2 (heading 45) by MoveAhead
    np.save(scene_copy / "transitions.npy", t)
    with pytest.raises(InputError) as e:
        load_scene(scene_copy)
    assert "transitions.npy" in str(e.value) and "MoveAhead" in str(e.value)


def test_checksums_catch_silent_corruption_with_verify(scene_copy):
    d = np.load(scene_copy / "distances.npy")
    d[0, 0] += 1
    np.save(scene_copy / "distances.npy", d)
    load_scene(scene_copy)  # structure is still fine
    with pytest.raises(InputError, match="sha256"):
        load_scene(scene_copy, verify=True)
