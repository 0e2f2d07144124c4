"""Knowledge-graph artifacts: one ``.npz`` per room type and a ``manifest.json`` per kind.

Layout: ``<dir>/<kind>/manifest.json`` and ``<dir>/<kind>/<room_type>.npz`` (arrays ``nodes``
(M, D) float32, ``edges`` (M, M) float32), ``kind`` = ``continuous`` (paper) or ``discrete``
(HOZ). Each kind folder is written atomically; the manifest records each file's sha256, checked
on load (with ``allow_pickle=False``), so a truncated or altered file is a clear error.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..constants import ROOM_TYPES
from ..errors import InputError
from ..io import atomic_dir, atomic_write_bytes, atomic_write_json, read_json

FORMAT = "akgvp-graph"
VERSION = 2  # 2: sha256 of every .npz in the manifest
KINDS = ("continuous", "discrete")


@dataclass
class KnowledgeGraph:
    """The merged zone graph of one room type: ``nodes (M, D)`` float32 (eq. 2, aligned and
    averaged), ``edges (M, M)`` float32 (eq. 3), and its ``manifest`` (scenes, M, epsilon,
    encoder tag, weights stamp, ...)."""

    room_type: str
    nodes: np.ndarray
    edges: np.ndarray
    manifest: dict = field(default_factory=dict)

    @property
    def n_zones(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def dim(self) -> int:
        return int(self.nodes.shape[1])


#: Suffix of the graph folders built from the learned detector's reports (``akgvp graph build
#: --detector learned``): ``graphs/clip-rn50-tiny@inworld+det-learned``. The folder name stays
#: when the detector is retrained; the manifests name the detector file's stamp (its sha).
LEARNED_GRAPHS = "+det-learned"


def _npz_bytes(kg: KnowledgeGraph) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, nodes=np.asarray(kg.nodes, dtype=np.float32), edges=np.asarray(kg.edges, dtype=np.float32))
    return buf.getvalue()


def save_graphs(directory: str | Path, graphs: dict[str, KnowledgeGraph], kind: str = "continuous",
                common: dict | None = None) -> Path:
    """Write ``graphs`` (room type -> graph) to ``<directory>/<kind>/`` atomically; return it.

    ``common`` goes to the top of the manifest (encoder, weights stamp, M, epsilon, ...), each
    graph's own manifest under ``room_types.<room_type>``.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    out = Path(directory) / kind
    manifest = {"format": FORMAT, "version": VERSION, "kind": kind, **(common or {}), "room_types": {}}
    with atomic_dir(out) as tmp:
        for rt, kg in graphs.items():
            data = _npz_bytes(kg)
            atomic_write_bytes(tmp / f"{rt}.npz", data)
            manifest["room_types"][rt] = {**kg.manifest, "file": f"{rt}.npz", "zones": kg.n_zones, "dim": kg.dim,
                                          "sha256": hashlib.sha256(data).hexdigest()}
        atomic_write_json(tmp / "manifest.json", manifest)
    return out


def read_manifest(directory: str | Path, kind: str = "continuous") -> dict:
    """The manifest of ``<directory>/<kind>`` (validated header)."""
    file = Path(directory) / kind / "manifest.json"
    manifest = read_json(file, "a graph artifact (run `akgvp graph build`)")
    if manifest.get("format") != FORMAT:
        raise InputError(file, "format", repr(FORMAT), manifest.get("format"))
    if manifest.get("version") != VERSION:
        raise InputError(file, "version", f"{VERSION} (an older artifact: rerun `akgvp graph build`)", manifest.get("version"))
    if not isinstance(manifest.get("room_types"), dict):
        raise InputError(file, "room_types", "an object of room type -> entry", manifest.get("room_types"))
    return manifest


def _load_one(folder: Path, rt: str, entry: dict, common: dict) -> KnowledgeGraph:
    if rt not in ROOM_TYPES:
        raise InputError(folder / "manifest.json", f"room_types.{rt}", f"one of {ROOM_TYPES}", rt)
    file = folder / str(entry.get("file", f"{rt}.npz"))
    try:
        data = file.read_bytes()
    except OSError as e:
        raise InputError(file, "file", "the graph file the manifest lists (rerun `akgvp graph build`)", e.strerror) from None
    if hashlib.sha256(data).hexdigest() != entry.get("sha256"):
        raise InputError(file, "sha256", f"{entry.get('sha256')} from manifest.json (truncated or altered: rerun `akgvp graph build`)",
                         "a different content hash")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            nodes, edges = np.asarray(z["nodes"]), np.asarray(z["edges"])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(file, "nodes/edges", "an npz with float32 arrays nodes and edges", str(e)) from None
    m = nodes.shape[0] if nodes.ndim == 2 else -1
    if nodes.dtype != np.float32 or edges.dtype != np.float32 or m < 1 or edges.shape != (m, m):
        raise InputError(file, "nodes/edges", "float32 nodes (M, D) and edges (M, M)", f"{nodes.shape} {edges.shape}")
    if not (np.isfinite(nodes).all() and np.isfinite(edges).all()) or edges.min() < 0 or edges.max() > 1:
        raise InputError(file, "edges", "finite nodes and edge probabilities in [0, 1]")
    return KnowledgeGraph(rt, nodes, edges, {**common, **entry})


def load_graphs(directory: str | Path, kind: str = "continuous") -> dict[str, KnowledgeGraph]:
    """Room type -> :class:`KnowledgeGraph` from ``<directory>/<kind>/`` (in ROOM_TYPES order)."""
    if kind not in KINDS:
        raise InputError(directory, "kind", f"one of {KINDS}", kind)
    folder = Path(directory) / kind
    manifest = read_manifest(directory, kind)
    common = {k: v for k, v in manifest.items() if k != "room_types"}
    entries = manifest["room_types"]
    order = sorted(entries, key=lambda rt: ROOM_TYPES.index(rt) if rt in ROOM_TYPES else -1)
    return {rt: _load_one(folder, rt, entries[rt], common) for rt in order}
