"""Fixed evaluation episodes: (scene, target, start state), saved as files every evaluation reads.

The public protocol (identical lists in the AKGVP, HOZ and L-sTDE repos) uses 250 test episodes
per room type; the start is a state at horizon 0 from which the target is not yet visible and
can be reached. Targets are drawn uniformly among the categories present in the scene (the
zero-shot list: among the 6 held-out categories present).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..constants import CATEGORIES, CATEGORY_INDEX, ROOM_TYPES
from ..errors import InputError
from ..io import atomic_write_json, read_json
from ..scenes.contract import Scene
from ..scenes.grid import split_state
from ..seeding import rng

#: ``val-seen``: val episodes whose targets are the 16 seen categories only, the zero-shot
#: family's model selection (the 6 held-out categories must not steer which checkpoint is kept).
SPLIT_FILES = {"val": "val.json", "test": "test.json", "zeroshot-test": "zeroshot-test.json",
               "val-seen": "val-seen.json"}


@dataclass(frozen=True)
class Episode:
    """One fixed episode. ``start`` is a local state of ``scene``; ``shortest`` is L* in moves."""

    scene: str
    target: str
    start: int
    shortest: int


def start_candidates(scene: Scene, category: int) -> np.ndarray:
    """States at horizon 0 from which ``category`` is reachable but not yet visible."""
    d = np.asarray(scene.distances[:, category])
    _, _, h = split_state(np.arange(scene.n_states))
    return np.flatnonzero((h == 0) & (d > 0))


def allowed_targets(scene: Scene, categories: tuple[str, ...] = CATEGORIES) -> list[int]:
    """Category indices present in ``scene`` (among ``categories``) that have a start candidate."""
    out = []
    for c in categories:
        ci = CATEGORY_INDEX[c]
        if scene.categories_present[ci] and len(start_candidates(scene, ci)):
            out.append(ci)
    return out


def sample_episodes(scenes: list[Scene], n_per_type: int, seed: int, split: str,
                    categories: tuple[str, ...] = CATEGORIES) -> list[Episode]:
    """``n_per_type`` episodes for each room type that has scenes, deterministic in ``seed``."""
    episodes: list[Episode] = []
    for room_type in ROOM_TYPES:
        pool = [(s, allowed_targets(s, categories)) for s in scenes if s.room_type == room_type]
        pool = [(s, t) for s, t in pool if t]
        if not pool:
            continue
        g = rng(seed, "episodes", split, room_type)
        for _ in range(n_per_type):
            scene, targets = pool[g.integers(len(pool))]
            c = int(targets[g.integers(len(targets))])
            starts = start_candidates(scene, c)
            start = int(starts[g.integers(len(starts))])
            episodes.append(Episode(scene.name, CATEGORIES[c], start, int(scene.distances[start, c])))
    return episodes


def write_episodes(path: str | Path, episodes: list[Episode], header: dict) -> None:
    """Write an episode list (JSON: a header and the episodes) atomically."""
    atomic_write_json(path, {"header": header, "episodes": [asdict(e) for e in episodes]})


def _int_field(path: Path, i: int, e: dict, key: str) -> int:
    v = e[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise InputError(path, f"episodes[{i}].{key}", "an integer", v)
    return v


def load_episodes(path: str | Path, scenes: dict[str, Scene] | None = None) -> list[Episode]:
    """Read an episode list; with ``scenes`` (name -> scene of the world it is evaluated in),
    check each episode against its scene (:func:`check_episodes`)."""
    path = Path(path)
    data = read_json(path, "an episode list (run `akgvp episodes build`)")
    if not isinstance(data.get("episodes"), list):
        raise InputError(path, "episodes", "a list of episodes under key 'episodes'")
    if not data["episodes"]:
        raise InputError(path, "episodes", "at least one episode (rerun `akgvp episodes build` or import the lists again)", "an empty list")
    out = []
    for i, e in enumerate(data["episodes"]):
        if not isinstance(e, dict) or set(e) != {"scene", "target", "start", "shortest"}:
            raise InputError(path, f"episodes[{i}]", "keys scene, target, start, shortest", e)
        if e["target"] not in CATEGORY_INDEX:
            raise InputError(path, f"episodes[{i}].target", "one of the 22 goal categories", e["target"])
        if not isinstance(e["scene"], str):
            raise InputError(path, f"episodes[{i}].scene", "a scene name", e["scene"])
        out.append(Episode(e["scene"], e["target"], _int_field(path, i, e, "start"), _int_field(path, i, e, "shortest")))
    if scenes is not None:
        check_episodes(path, out, scenes, data.get("header"))
    return out


def check_episodes(path: Path, episodes: list[Episode], scenes: dict[str, Scene], header: dict | None = None) -> None:
    """Each episode against the world it runs in: its scene exists (with the digest the list was
    drawn from, when the header records it), its start is a horizon-0 state of that scene from
    which the target is reachable and not yet visible, and ``shortest`` is the scene's L*.
    Lists imported from the public pickles (``header.source == 'savn-pkl'``) keep the paper's
    starts as they are: only reachability and L* are checked there, not our sampler's rule."""
    header = header if isinstance(header, dict) else {}
    digests = header.get("scenes")
    ours = header.get("source") != "savn-pkl"
    for i, ep in enumerate(episodes):
        _check_episode(path, i, ep, scenes, ours)
        if isinstance(digests, dict):
            if ep.scene not in digests:
                raise InputError(path, f"episodes[{i}].scene", f"one of the scenes of header.scenes {sorted(digests)}", ep.scene)
            if digests[ep.scene] != scenes[ep.scene].digest:
                raise InputError(path, f"header.scenes.{ep.scene}", f"{scenes[ep.scene].digest}, the scene's current digest "
                                 "(the scene changed since the list was drawn: rerun `akgvp episodes build`)", digests[ep.scene])


def _check_episode(path: Path, i: int, ep: Episode, scenes: dict[str, Scene], ours: bool = True) -> None:
    if ep.scene not in scenes:
        raise InputError(path, f"episodes[{i}].scene", f"one of the world's scenes {sorted(scenes)}", ep.scene)
    scene = scenes[ep.scene]
    if not 0 <= ep.start < scene.n_states:
        raise InputError(path, f"episodes[{i}].start", f"a state index of {ep.scene} in [0, {scene.n_states})", ep.start)
    c = CATEGORY_INDEX[ep.target]
    d = int(scene.distances[ep.start, c])  # -1: the target is absent from the scene or unreachable from the start
    if d < 0:
        raise InputError(path, f"episodes[{i}].start", f"a state of {ep.scene} from which {ep.target} is reachable ({ep.target} "
                         f"{'is absent from the scene' if not scene.categories_present[c] else 'cannot be reached from this state'}: "
                         "an impossible episode; is it in the right scene?)", ep.start)
    if ours and not (d > 0 and split_state(np.array([ep.start]))[2][0] == 0):
        raise InputError(path, f"episodes[{i}].start", f"a horizon-0 state of {ep.scene} from which {ep.target} is reachable "
                         "and not yet visible (is the episode in the right scene?)", ep.start)
    if d != ep.shortest:
        raise InputError(path, f"episodes[{i}].shortest", f"{d}, the scene's shortest path to {ep.target} (stale episode list?)", ep.shortest)
