"""``akgvp episodes import --format savn-pkl DIR``: the paper's public episode lists.

The AKGVP, HOZ and L-sTDE repositories ship the same fixed val / test episodes as pickles,
``test_val_split/<room_type>_<val|test>_22.pkl`` (room types ``kitchen``, ``living_room``,
``bedroom``, ``bathroom``; 250 test episodes per room type, 1000 in all). Each file is a list of
dicts::

    {"scene": "FloorPlan22", "goal_object_type": "Fridge", "state": "x|z|rotation|horizon",
     "task_data": [...target object ids...], "glove_embedding": <numpy array>}

(``state`` is read as ``x|z|rotation|horizon``: the released ``TestValEpisode`` passes its third
and fourth fields to ``ThorAgentState(x, y, z, rotation, horizon)``.)

A foreign pickle can run any code when loaded with ``pickle.load``. These files are read by
:class:`RestrictedUnpickler`, whose ``find_class`` admits only the globals a list of plain
containers, strings, numbers and numpy arrays needs; any other global (``os.system``,
``builtins.eval``, ...) stops the import before it is called: exit 2 naming the file and the
refused global, nothing written.

Each entry is mapped onto the world's scene states and checked (the scene exists in the world,
the state is one of its states, the goal category is present in the scene and reachable from
the state), then written as our episode lists with :func:`akgvp.envs.episodes.write_episodes`:
``val.json`` and ``test.json`` from the val / test files, ``zeroshot-test.json`` = the test
entries whose goal is one of the 6 held-out categories, ``val-seen.json`` = the val entries
whose goal is seen. All files are checked before any is written.
"""

from __future__ import annotations

import hashlib
import io
import pickle
import re
from collections.abc import Mapping
from pathlib import Path

from ..constants import CATEGORY_INDEX, ROOM_TYPES, ZERO_SHOT_HELD_OUT
from ..errors import InputError
from ..scenes.contract import Scene
from .episodes import SPLIT_FILES, Episode, write_episodes

#: Globals a pickle of plain containers, strings, numbers and numpy arrays may name.
ALLOWED_GLOBALS: frozenset[tuple[str, str]] = frozenset({
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("builtins", "set"), ("builtins", "frozenset"), ("__builtin__", "set"), ("__builtin__", "frozenset"),
    ("collections", "OrderedDict"),
})
#: ``_codecs.encode`` is how Python 3 writes bytes (numpy buffers) in protocol-2 pickles; only
#: its latin-1 form is admitted (see :func:`_latin1_encode`).
CODECS_ENCODE = ("_codecs", "encode")
FILE_PATTERN = re.compile(r"^(?P<room>kitchen|living_room|bedroom|bathroom)_(?P<split>val|test)(_\d+)?\.pkl$")
ENTRY_KEYS = frozenset({"scene", "goal_object_type", "state"})


class RefusedGlobal(pickle.UnpicklingError):
    """The pickle names a global outside :data:`ALLOWED_GLOBALS`."""

    def __init__(self, module: str, name: str):
        super().__init__(f"{module}.{name}")
        self.qualname = f"{module}.{name}"


def _latin1_encode(text, encoding="utf-8", errors="strict"):
    if str(encoding).lower().replace("_", "-") not in ("latin1", "latin-1"):
        raise RefusedGlobal("_codecs", f"encode(..., {encoding!r})")
    import codecs

    return codecs.encode(text, "latin1", errors)


class RestrictedUnpickler(pickle.Unpickler):
    """``pickle.Unpickler`` that resolves only :data:`ALLOWED_GLOBALS` (and latin-1
    ``_codecs.encode``); anything else raises :class:`RefusedGlobal` before it can be called."""

    def find_class(self, module: str, name: str):
        if (module, name) == CODECS_ENCODE:
            return _latin1_encode
        if (module, name) in ALLOWED_GLOBALS:
            return super().find_class(module, name)
        raise RefusedGlobal(module, name)


def restricted_load(path: Path):
    """Unpickle ``path`` with :class:`RestrictedUnpickler` (``encoding="latin1"`` reads Python 2
    pickles of numpy arrays). Errors are :class:`InputError` naming the file."""
    data = path.read_bytes()
    try:
        return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except RefusedGlobal as e:
        raise InputError(path, "pickle", "only plain containers, strings, numbers and numpy arrays (refused global)", e.qualname) from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, ImportError) as e:
        raise InputError(path, "pickle", "a readable pickle of the public episode layout", f"{type(e).__name__}: {e}") from None


def episode_files(folder: Path) -> list[Path]:
    """The ``<room_type>_<split>[_22].pkl`` files of ``folder`` or of ``folder/test_val_split``."""
    folder = Path(folder)
    for d in (folder, folder / "test_val_split"):
        files = sorted(p for p in d.glob("*.pkl") if FILE_PATTERN.match(p.name)) if d.is_dir() else []
        if files:
            return files
    raise InputError(folder, "DIR", "a folder holding <room_type>_<val|test>_22.pkl (or test_val_split/ with them)", "none found")


def _pose_index(scene: Scene) -> dict[tuple[int, int, int, int], int]:
    """``(x cm, z cm, rotation, horizon) -> state`` of ``scene``."""
    out = {}
    for s in range(scene.n_states):
        x, z, r, h = scene.pose(s)
        out[(round(x * 100), round(z * 100), int(r) % 360, int(h))] = s
    return out


def _parse_state(text) -> tuple[int, int, int, int] | None:
    parts = str(text).split("|")
    if len(parts) != 4:
        return None
    try:
        x, z, r, h = (float(p) for p in parts)
    except ValueError:
        return None
    return round(x * 100), round(z * 100), int(round(r)) % 360, int(round(h))


def map_entry(path: Path, i: int, entry, scenes: Mapping[str, Scene], poses: dict[str, dict]) -> Episode:
    """One public entry -> :class:`Episode` on the world's scene states (checked)."""
    if not isinstance(entry, dict) or not set(entry) >= ENTRY_KEYS:
        raise InputError(path, f"[{i}]", f"a dict with keys {sorted(ENTRY_KEYS)}", type(entry).__name__ if not isinstance(entry, dict) else sorted(entry))
    name, goal, state = entry["scene"], entry["goal_object_type"], entry["state"]
    if name not in scenes:
        raise InputError(path, f"[{i}].scene", "a scene of the world (run `akgvp scenes import` / `collect` first)", name)
    if goal not in CATEGORY_INDEX:
        raise InputError(path, f"[{i}].goal_object_type", "one of the 22 goal categories", goal)
    scene, c = scenes[name], CATEGORY_INDEX[goal]
    key = _parse_state(state)
    if key is None:
        raise InputError(path, f"[{i}].state", "'x|z|rotation|horizon'", state)
    if name not in poses:
        poses[name] = _pose_index(scene)
    if key not in poses[name]:
        raise InputError(path, f"[{i}].state", f"a state of {name}", state)
    start = poses[name][key]
    if not scene.categories_present[c]:
        raise InputError(path, f"[{i}].goal_object_type", f"a category present in {name}", goal)
    d = int(scene.distances[start, c])
    if d < 0:
        raise InputError(path, f"[{i}].state", f"a state of {name} from which {goal} is reachable", state)
    return Episode(name, goal, start, d)


def read_public_lists(folder: Path, scenes: Mapping[str, Scene]) -> tuple[dict[str, list[Episode]], dict[str, str]]:
    """All public files of ``folder`` mapped and checked: ``({"val": [...], "test": [...]},
    {file name: sha256})``, room types in ROOM_TYPES order within a split."""
    files = episode_files(folder)
    by_split: dict[str, list[tuple[int, list[Episode]]]] = {"val": [], "test": []}
    digests, poses = {}, {}
    for f in files:
        m = FILE_PATTERN.match(f.name)
        data = restricted_load(f)
        if not isinstance(data, list):
            raise InputError(f, "pickle", "a list of episode dicts", type(data).__name__)
        eps = [map_entry(f, i, e, scenes, poses) for i, e in enumerate(data)]
        by_split[m["split"]].append((ROOM_TYPES.index(m["room"]), eps))
        digests[f.name] = hashlib.sha256(f.read_bytes()).hexdigest()
    out = {split: [e for _, eps in sorted(parts, key=lambda p: p[0]) for e in eps] for split, parts in by_split.items()}
    return out, digests


def derived_lists(lists: dict[str, list[Episode]]) -> dict[str, list[Episode]]:
    """``val``, ``test`` and the zero-shot lists cut from them (see the module docstring)."""
    out = {k: v for k, v in lists.items() if v}
    if lists.get("test"):
        out["zeroshot-test"] = [e for e in lists["test"] if e.target in ZERO_SHOT_HELD_OUT]
    if lists.get("val"):
        out["val-seen"] = [e for e in lists["val"] if e.target not in ZERO_SHOT_HELD_OUT]
    return out


class SceneFolder(Mapping):
    """``name -> Scene`` over the scene folders of ``scenes_dir``, each opened when first used."""

    def __init__(self, scenes_dir: Path):
        self.dir = Path(scenes_dir)
        self.names = sorted(p.name for p in self.dir.iterdir() if p.is_dir()) if self.dir.is_dir() else []

    def __getitem__(self, name: str) -> Scene:
        if name not in self.names:
            raise KeyError(name)
        from ..scenes.world import open_scene

        return open_scene(self.dir / name)

    def __iter__(self):
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)


def import_savn_pkl(folder: Path, scenes: Mapping[str, Scene], out_dir: Path, header: dict) -> dict[str, int]:
    """Read, check, then write every list under ``out_dir``; returns episodes per split."""
    lists, digests = read_public_lists(folder, scenes)
    written = derived_lists(lists)
    for split, eps in written.items():
        h = {**header, "split": split, "source": "savn-pkl", "files": digests,
             "scenes": {n: scenes[n].digest for n in sorted({e.scene for e in eps})}}
        write_episodes(Path(out_dir) / SPLIT_FILES[split], eps, h)
    return {k: len(v) for k, v in written.items()}
