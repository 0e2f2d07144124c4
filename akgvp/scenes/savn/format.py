"""The public SAVN / HOZ / L-sTDE offline data ("Scene_Data"): import to and export from the contract.

One folder per scene (format of ``datasets/offline_controller_with_small_rotation.py`` in
allenai/savn, sx-zhang/HOZ, sx-zhang/Layout-based-sTDE and nuoxu/AKGVP):

- ``grid.json``: list of reachable points ``{"x", "y", "z"}``;
- ``graph.json``: networkx node-link ``DiGraph``; nodes ``"x|z|rotation|horizon"`` (x, z with 2
  decimals), an edge ``s -> t`` for every action that succeeds (MoveAhead one grid step along the
  heading, 45 deg at diagonals; RotateLeft/Right 45 deg; LookDown 0 -> 30, LookUp 30 -> 0);
- ``visible_object_map_1.5.json`` (or ``visible_object_map.json``): ``{"Type|x|y|z": [state, ...]}``;
- ``images.hdf5``: one ``(H, W, 3)`` uint8 dataset per state key;
- optionally ``clip_featuremap.hdf5``: one ``(1, 2048, 7, 7)`` map per state key (see features.py).

What the public format cannot hold (object sizes, our seed, source, fov, ``extra``, object
positions when ids do not encode them) goes into a sidecar ``akgvp.json`` that other groups'
code ignores; with it, ``import_savn(export_savn(scene))`` gives back the same scene.
"""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np

from ...constants import (
    CATEGORIES,
    CATEGORY_INDEX,
    HORIZONS,
    ROOM_TYPES,
    ROTATIONS,
    is_ithor_name,
    room_type_of,
)
from ...errors import InputError
from ...io import expect_path, read_json
from ..contract import Scene, SceneObject
from ..grid import HEADING_STEPS, shortest_distances, split_state, state_index, state_key

GRID_FILE = "grid.json"
GRAPH_FILE = "graph.json"
VISIBLE_FILES = ("visible_object_map_1.5.json", "visible_object_map.json")
IMAGES_FILE = "images.hdf5"
SIDECAR_FILE = "akgvp.json"
SIDECAR_FORMAT = "akgvp-savn-sidecar"
#: fieldOfView the public frames were rendered with: the default of ``ExhaustiveBFSController``
#: (fov=90.0), which generated them; the training parsers' ``--fov 100`` only drives the optional
#: live viewer of ``OfflineControllerWithSmallRotation``.
PUBLIC_FOV = 90.0
#: Agent height (y) written to grid.json for scenes that do not record one.
DEFAULT_AGENT_Y = 0.9


def parse_state(key: object, file: Path, field: str) -> tuple[float, float, int, int]:
    """``"x|z|rotation|horizon" -> (x, z, rotation, horizon)``; anything else is an InputError."""
    parts = key.split("|") if isinstance(key, str) else []
    try:
        x, z, r, h = (float(t) for t in parts)
    except ValueError:
        raise InputError(file, field, "a state key 'x|z|rotation|horizon'", key) from None
    if round(r) % 360 not in ROTATIONS or abs(r - round(r)) > 1e-6:
        raise InputError(file, field, f"a rotation in {ROTATIONS} (8 headings of 45 deg)", key)
    return round(x, 2), round(z, 2), round(r) % 360, round(h)


def parse_object_id(oid: str, file: Path) -> tuple[str, tuple[float, float, float]]:
    """``"Type|x|y|z[|Part]" -> (Type, (x, y, z))`` as the public code reads ids (``split("|")[0]``)."""
    parts = oid.split("|")
    if len(parts) < 4 or not parts[0]:
        raise InputError(file, oid, "an object id 'Type|x|y|z'", oid)
    try:
        return parts[0], (float(parts[1]), float(parts[2]), float(parts[3]))
    except ValueError:
        raise InputError(file, oid, "an object id 'Type|x|y|z' with numeric x, y, z", oid) from None


def key_of(x: float, z: float, rotation: int, horizon: int) -> str:
    """The public state key, with ``-0.00`` written ``0.00`` (as our import normalises it)."""
    return state_key(round(float(x), 2) + 0.0, round(float(z), 2) + 0.0, rotation, horizon)


def _read_grid(folder: Path) -> tuple[list[tuple[float, float]], float]:
    """Distinct (x, z) of grid.json in file order, and the agent height y of the first point."""
    file = folder / GRID_FILE
    points = read_json(file, "a list of reachable points {x, y, z}", list)
    xz: dict[tuple[float, float], None] = {}
    for i, pt in enumerate(points):
        if not (isinstance(pt, dict) and all(isinstance(pt.get(k), int | float) for k in "xz")):
            raise InputError(file, f"[{i}]", "a point {x, y, z} with numeric x and z", pt)
        xz.setdefault((round(pt["x"], 2) + 0.0, round(pt["z"], 2) + 0.0))
    if not xz:
        raise InputError(file, "(top level)", "at least one reachable point", "[]")
    return list(xz), float(points[0].get("y", DEFAULT_AGENT_Y))


def _read_graph(folder: Path, horizons: str):
    """Nodes (parsed keys) and edges (pairs of parsed keys) of graph.json, other horizons handled."""
    file = folder / GRAPH_FILE
    data = read_json(file, "a networkx node-link graph {nodes, links}", dict)
    links_key = "edges" if "edges" in data and "links" not in data else "links"
    for k in ("nodes", links_key):
        if not isinstance(data.get(k), list):
            raise InputError(file, k, "a list (networkx node-link format)", data.get(k, "missing"))
    ids = []
    for i, node in enumerate(data["nodes"]):
        if not isinstance(node, dict) or "id" not in node:
            raise InputError(file, f"nodes[{i}]", "a node {id: 'x|z|rotation|horizon'}", node)
        ids.append(node["id"])
    parsed = {nid: parse_state(nid, file, f"nodes[{i}].id") for i, nid in enumerate(ids)}
    other = sorted({k[3] for k in parsed.values()} - set(HORIZONS))
    if other and horizons == "reject":
        raise InputError(file, "nodes", f"horizons {HORIZONS} only (a variant with horizons {other}: "
                         "pass --horizons drop to keep the 0 and 30 views)", other)
    nodes = {k for k in parsed.values() if k[3] in HORIZONS}
    edges = set()
    for j, link in enumerate(data[links_key]):
        ends = [link.get(e) if isinstance(link, dict) else None for e in ("source", "target")]
        ends = [ids[e] if isinstance(e, int) and 0 <= e < len(ids) else e for e in ends]  # networkx 1.x indices
        if not all(e in parsed for e in ends):
            raise InputError(file, f"{links_key}[{j}]", "source and target among the nodes", link)
        a, b = parsed[ends[0]], parsed[ends[1]]
        if a in nodes and b in nodes:
            edges.add((a, b))
    return nodes, edges, set(parsed.values())


def _grid_size(xz: list[tuple[float, float]], given: float | None, file: Path) -> float:
    """The grid step: ``given``, else the smallest spacing of the points (0.25 for a single point)."""
    a = np.array(xz, dtype=np.float64)
    if given is None:
        steps = [np.diff(np.unique(a[:, i])) for i in (0, 1)]
        steps = np.concatenate(steps)
        given = float(np.round(steps.min(), 2)) if len(steps) else 0.25
    off = np.abs(a / given - np.rint(a / given)).max(axis=1)
    if (off > 1e-3).any():
        bad = int(np.flatnonzero(off > 1e-3)[0])
        raise InputError(file, f"[{bad}]", f"points on a {given} m grid", list(xz[bad]))
    return given


def _states(xz: list, nodes: set, incomplete: str, file: Path) -> tuple[list, dict, list]:
    """Points kept (all 16 views in the graph), ``{(x, z, r, h): state}`` and the points dropped."""
    views = [[(x, z, r, h) for r in ROTATIONS for h in HORIZONS] for x, z in xz]
    complete = [all(v in nodes for v in vs) for vs in views]
    if incomplete == "reject" and not all(complete):
        first = next(v for vs in views for v in vs if v not in nodes)
        raise InputError(file, "nodes", "all 16 views (8 rotations x horizons 0, 30) of every grid.json point "
                         "(or --incomplete drop)", f"missing {key_of(*first)}")
    kept = [p for p, ok in zip(xz, complete, strict=True) if ok]
    if not kept:
        raise InputError(file, "nodes", "at least one grid.json point with all 16 views", "none")
    state_of = {v: i for i, v in enumerate(v for vs, ok in zip(views, complete, strict=True) if ok for v in vs)}
    stray = sorted(n for n in nodes - set(state_of) if (n[0], n[1]) not in xz)
    if stray and incomplete == "reject":
        raise InputError(file, "nodes", f"states at points of {GRID_FILE}", key_of(*stray[0]))
    return kept, state_of, [list(p) for p, ok in zip(xz, complete, strict=True) if not ok]


def _transitions(xz: list, grid: float, state_of: dict, edges: set, folder: Path) -> np.ndarray:
    """``(N, 5)`` int32 next states: MoveAhead along graph edges; rotations and looks by the rules."""
    file = folder / GRAPH_FILE
    cells = np.rint(np.array(xz) / grid).astype(np.int64)
    cell_of = {tuple(c): p for p, c in enumerate(cells)}
    n = len(state_of)
    p, r, h = split_state(np.arange(n))
    nxt = np.stack([np.arange(n), state_index(p, (r - 1) % 8, h), state_index(p, (r + 1) % 8, h),
                    state_index(p, r, np.minimum(h + 1, 1)), state_index(p, r, np.maximum(h - 1, 0))], 1)
    moves = {}
    for s in range(n):
        q = cell_of.get(tuple(cells[p[s]] + HEADING_STEPS[r[s]]))
        if q is not None:
            moves[s] = state_index(q, r[s], h[s])
    edge_idx = {(state_of[a], state_of[b]) for a, b in edges if a in state_of and b in state_of}
    allowed = {(s, int(t)) for s in range(n) for t in nxt[s, 1:]} | set(moves.items())
    wrong = sorted(edge_idx - allowed)
    if wrong:
        a, b = (key_of(*_inverse(state_of)[i]) for i in wrong[0])
        raise InputError(file, "links", "edges of single actions (MoveAhead one grid step along the heading, "
                         "Rotate 45 deg, Look 0 <-> 30)", f"{a} -> {b}")
    for s, t in moves.items():
        if (s, t) in edge_idx:
            nxt[s, 0] = t
    return nxt.astype(np.int32)


def _inverse(d: dict) -> dict:
    return {v: k for k, v in d.items()}


def find_visible_map(folder: Path, name: str | None = None) -> Path:
    """The visibility file: ``name``, else visible_object_map_1.5.json, else visible_object_map.json."""
    if name is not None:
        return folder / name
    for candidate in VISIBLE_FILES:
        if (folder / candidate).is_file():
            return folder / candidate
    found = sorted(folder.glob("visible_object_map*.json"))
    if len(found) == 1:
        return found[0]
    raise InputError(folder, "visible_object_map*.json", f"one of {VISIBLE_FILES} (or --visible-map NAME)",
                     [f.name for f in found] or "missing")


def _visibility(file: Path, state_of: dict, graph_nodes: set):
    """Goal-category objects (file order) and, per state, the indices of the objects it sees."""
    data = read_json(file, "a map {'Type|x|y|z': [state key, ...]}", dict)
    objects, visible, dropped = [], [[] for _ in state_of], 0
    for oid, states in data.items():
        if not isinstance(states, list):
            raise InputError(file, oid, "a list of state keys", type(states).__name__)
        category, position = parse_object_id(oid, file)
        keys = [parse_state(k, file, f"{oid}[{i}]") for i, k in enumerate(states)]
        for i, k in enumerate(keys):
            if k not in graph_nodes:
                raise InputError(file, f"{oid}[{i}]", f"a state of {GRAPH_FILE}", states[i])
        if category not in CATEGORY_INDEX:
            dropped += 1
            continue
        for k in keys:
            if k in state_of:
                visible[state_of[k]].append(len(objects))
        objects.append(SceneObject(oid, category, position, (0.0, 0.0, 0.0)))
    return objects, [sorted(set(v)) for v in visible], dropped


@contextlib.contextmanager
def read_hdf5(file: Path, what: str) -> Iterator[h5py.File]:
    """``h5py.File(file, "r")`` for the ``with`` block; a file h5py cannot open or read (truncated,
    not hdf5, a damaged dataset) is an :class:`InputError` naming it and ``what`` it should be."""
    try:
        with h5py.File(file, "r") as f:
            yield f
    except (OSError, KeyError, RuntimeError) as e:
        raise InputError(file, file.name, f"{what} readable by h5py (truncated or corrupt?)", str(e).split("(")[0].strip() or type(e).__name__) from None


def _frames(folder: Path, state_of: dict, scratch: Path | None) -> np.ndarray:
    """``(N, H, W, 3)`` uint8 frames of images.hdf5 in state order (a memory map under ``scratch``)."""
    file = folder / IMAGES_FILE
    expect_path(file, IMAGES_FILE, "file", "an hdf5 file of one (H, W, 3) uint8 frame per state")
    with read_hdf5(file, "an hdf5 file of one (H, W, 3) uint8 frame per state") as f:
        raw = {parse_state(k, file, k): k for k in f}
        order = sorted(state_of, key=state_of.get)
        shape = None
        for k in order:
            if k not in raw:
                raise InputError(file, key_of(*k), f"a frame for every state of {GRAPH_FILE}", "missing")
            ds = f[raw[k]]
            if shape is None:
                shape = ds.shape
                out = _alloc((len(order), *shape), scratch)
            if ds.dtype != np.uint8 or ds.shape != shape or len(shape) != 3 or shape[2] != 3:
                raise InputError(file, raw[k], f"a uint8 frame of shape {shape} (H, W, 3)", f"{ds.dtype} {ds.shape}")
            out[state_of[k]] = ds[()]
    return out


def _alloc(shape: tuple, scratch: Path | None) -> np.ndarray:
    if scratch is None:
        return np.empty(shape, dtype=np.uint8)
    scratch.mkdir(parents=True, exist_ok=True)
    return np.lib.format.open_memmap(scratch / "frames.npy", mode="w+", dtype=np.uint8, shape=shape)


def _read_sidecar(folder: Path) -> dict | None:
    file = folder / SIDECAR_FILE
    if not file.is_file():
        return None
    data = read_json(file, "the akgvp sidecar of an exported scene", dict)
    if data.get("format") != SIDECAR_FORMAT:
        raise InputError(file, "format", repr(SIDECAR_FORMAT), data.get("format"))
    return data


def _apply_sidecar(side: dict, objects: list[SceneObject], visible: list[list[int]], file: Path):
    """Objects of the sidecar (order, positions, sizes) with the visibility remapped onto them."""
    try:
        full = [SceneObject(o["id"], o["category"], tuple(map(float, o["position"])), tuple(map(float, o["size"]))) for o in side["objects"]]
    except (KeyError, TypeError):
        raise InputError(file, "objects", "a list of {id, category, position, size}") from None
    index = {o.id: i for i, o in enumerate(full)}
    lost = [o.id for o in objects if o.id not in index]
    if lost:
        raise InputError(file, "objects", "every object of the visible_object_map", f"missing {lost[0]}")
    remap = [index[o.id] for o in objects]
    return full, [sorted(remap[i] for i in v) for v in visible]


def _identity(folder: Path, side: dict | None, room_type: str | None) -> dict:
    """name, room_type, source, seed, fov and extra of the imported scene."""
    name = folder.name.removesuffix("_physics")
    if side is not None:
        if side.get("name") != name:  # a renamed folder keeps its old sidecar: the folder names the scene
            raise InputError(folder / SIDECAR_FILE, "name", f"{name!r}, the name of its folder (a stale sidecar of a "
                             f"renamed folder? delete {SIDECAR_FILE} or rename the folder back)", side.get("name"))
        return {k: side[k] for k in ("name", "room_type", "source", "seed", "fov", "extra")}
    if room_type is None:
        if not re.fullmatch(r"FloorPlan\d+", name):
            raise InputError(folder, "room_type", f"a FloorPlanN folder name or --room-type {ROOM_TYPES}", name)
        if not is_ithor_name(name):  # iTHOR has 30 rooms of each type: FloorPlan0 and FloorPlan999 are none
            raise InputError(folder, "room_type", f"an iTHOR FloorPlan number (1-30, 201-230, 301-330, 401-430) or --room-type {ROOM_TYPES}", name)
        room_type = room_type_of(name)
    if room_type not in ROOM_TYPES:
        raise InputError(folder, "room_type", f"one of {ROOM_TYPES}", room_type)
    return {"name": name, "room_type": room_type, "source": "savn", "seed": None, "fov": PUBLIC_FOV, "extra": {}}


def import_savn(path: str | Path, *, room_type: str | None = None, visible_map: str | None = None,
                horizons: str = "reject", incomplete: str = "reject", grid_size: float | None = None,
                scratch: Path | None = None) -> Scene:
    """Read one public scene folder into a :class:`Scene` (validated; errors name file and key).

    ``horizons``: "reject" a variant whose graph has views at horizons other than 0 and 30, or
    "drop" those views. ``incomplete``: "reject" a grid point lacking some of its 16 views, or "drop"
    the point. ``scratch``: folder for a memory-mapped frame array (large scenes).
    """
    folder = Path(path)
    expect_path(folder, "scene folder", "dir", "a folder with grid.json, graph.json, visible_object_map*.json, images.hdf5")
    for flag, value in (("horizons", horizons), ("incomplete", incomplete)):
        if value not in ("reject", "drop"):
            raise InputError(None, flag, "'reject' or 'drop'", value)
    side = _read_sidecar(folder)
    xz, agent_y = _read_grid(folder)
    grid = _grid_size(xz, grid_size or (side or {}).get("grid_size"), folder / GRID_FILE)
    nodes, edges, graph_nodes = _read_graph(folder, horizons)
    xz, state_of, dropped = _states(xz, nodes, incomplete, folder / GRAPH_FILE)
    transitions = _transitions(xz, grid, state_of, edges, folder)
    vis_file = find_visible_map(folder, visible_map)
    objects, visible, n_other = _visibility(vis_file, state_of, graph_nodes)
    if side is not None:
        objects, visible = _apply_sidecar(side, objects, visible, folder / SIDECAR_FILE)
    if not objects:
        raise InputError(vis_file, "(objects)", "at least one object of the 22 goal categories", "none")
    ident = _identity(folder, side, room_type)
    if side is None:
        ident["extra"] = {"savn": {"visible_map": vis_file.name, "agent_y": agent_y, "non_goal_objects": n_other,
                                   "dropped_horizon_states": len(graph_nodes) - len(nodes),
                                   "dropped_positions": dropped}}
    return Scene(
        grid_size=grid, objects=objects, positions=np.array(xz, dtype=np.float32), transitions=transitions,
        frames=_frames(folder, state_of, scratch), **_visibility_arrays(visible, objects, transitions), **ident,
    )


def _visibility_arrays(visible: list[list[int]], objects: list[SceneObject], transitions: np.ndarray) -> dict:
    """CSR ``visible_indptr (N+1,)`` / ``visible_objects (K,)`` and ``distances (N, 22)``."""
    indptr = np.concatenate([[0], np.cumsum([len(v) for v in visible])]).astype(np.int64)
    flat = np.array([o for v in visible for o in v], dtype=np.int32)
    mask = np.zeros((len(transitions), len(CATEGORIES)), dtype=bool)
    mask[np.repeat(np.arange(len(visible)), np.diff(indptr)), [CATEGORY_INDEX[objects[o].category] for o in flat]] = True
    return {"visible_indptr": indptr, "visible_objects": flat, "distances": shortest_distances(transitions, mask)}


def _check_exportable(scene: Scene) -> None:
    """The public format holds MoveAhead only as one grid step along the heading; ids must be unique."""
    where = scene.path or scene.name
    cells = np.rint(np.asarray(scene.positions, dtype=np.float64) / scene.grid_size).astype(np.int64)
    s = np.arange(scene.n_states)
    p, r, _ = split_state(s)
    t = np.asarray(scene.transitions[:, 0], dtype=np.int64)
    moved = t != s
    step = cells[split_state(t)[0]] - cells[p]
    bad = moved & (step != HEADING_STEPS[r]).any(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(where, f"transitions row {i}", "MoveAhead one grid step along the heading", scene.key(int(t[i])))
    ids = [o.id for o in scene.objects]
    if len(set(ids)) != len(ids):
        raise InputError(where, "objects", "unique object ids", sorted({i for i in ids if ids.count(i) > 1})[0])


def _graph_json(scene: Scene, keys: list[str]) -> dict:
    import networkx as nx
    from networkx.readwrite import json_graph

    g = nx.DiGraph()
    g.add_nodes_from(keys)
    t = np.asarray(scene.transitions)
    g.add_edges_from((keys[s], keys[n]) for s in range(len(keys)) for n in t[s] if n != s)
    return json_graph.node_link_data(g, edges="links")


def _sidecar(scene: Scene) -> dict:
    return {"format": SIDECAR_FORMAT, "version": 1, "name": scene.name, "room_type": scene.room_type,
            "grid_size": scene.grid_size, "source": scene.source, "seed": scene.seed, "fov": scene.fov,
            "objects": [o.to_json() for o in scene.objects], "extra": scene.extra}


def _dump(file: Path, obj: object) -> None:
    file.write_text(json.dumps(obj))  # key order kept: visible_object_map follows the object order


def export_savn(scene: Scene, path: str | Path) -> Path:
    """Write ``scene`` as a public scene folder at ``path`` (atomically) plus the ``akgvp.json`` sidecar.

    Files: grid.json, graph.json (node-link, "links"), visible_object_map_1.5.json, images.hdf5
    ``(H, W, 3)`` uint8 per state key.
    """
    from ...io import atomic_dir

    _check_exportable(scene)
    keys = [key_of(*scene.pose(s)) for s in range(scene.n_states)]
    y = float((scene.extra.get("savn") or {}).get("agent_y", DEFAULT_AGENT_Y))
    with atomic_dir(path) as tmp:
        _dump(tmp / GRID_FILE, [{"x": float(x), "y": y, "z": float(z)} for x, z in np.asarray(scene.positions)])
        _dump(tmp / GRAPH_FILE, _graph_json(scene, keys))
        _dump(tmp / VISIBLE_FILES[0], _visible_map(scene, keys))
        with h5py.File(tmp / IMAGES_FILE, "w") as f:
            for s, k in enumerate(keys):
                f.create_dataset(k, data=np.asarray(scene.frames[s]))
        _dump(tmp / SIDECAR_FILE, _sidecar(scene))
    return Path(path)


def _visible_map(scene: Scene, keys: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {o.id: [] for o in scene.objects}
    for s in range(scene.n_states):
        for o in scene.visible(s):
            out[scene.objects[int(o)].id].append(keys[s])
    return out


def scene_differences(a: Scene, b: Scene) -> list[str]:
    """Fields where two scenes differ (visible lists compared as sets per state); [] if equal."""
    diffs = [f for f in ("name", "room_type", "grid_size", "source", "objects", "fov", "seed", "extra")
             if getattr(a, f) != getattr(b, f)]
    for f in ("positions", "transitions", "distances", "frames"):
        x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        if x.shape != y.shape or x.dtype != y.dtype or not np.array_equal(x, y):
            diffs.append(f)
    if a.n_states == b.n_states and any(
        sorted(a.visible(s).tolist()) != sorted(b.visible(s).tolist()) for s in range(a.n_states)
    ):
        diffs.append("visible")
    return diffs
