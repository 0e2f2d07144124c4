"""From a run folder or checkpoint to traces and the contexts they are drawn on.

A run is what ``akgvp train CONFIG --run-dir D`` leaves: a checkpoint and the run's config.
:func:`run_traces` evaluates it on its fixed episode list (the same code path and sampling noise
as ``akgvp evaluate``, so a recorded episode is exactly the one counted in the metrics) and keeps
the traces of the chosen episodes. :func:`episode_contexts` opens their scenes, the top-down map
and the zones of the knowledge graph the navigator uses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..constants import CATEGORIES
from ..envs.trace import EpisodeTrace
from ..errors import InputError, from_validation
from ..io import read_json, read_yaml
from ..rl.checkpoint import pointer_path, resolve_checkpoint
from ..rl.config import RunConfig
from ..scenes.contract import Scene
from ..scenes.world import World
from .record import EpisodeContext
from .zones import ZoneLayout, position_zones, zone_layout

#: What ``akgvp train`` writes: ``config.json`` and ``checkpoints/{best,last}.pt`` (akgvp.rl.train);
#: a FINISHED run of ``akgvp run`` has ``checkpoints/best.pt.mlflow.json`` instead (akgvp.harness.artifacts).
CONFIG_NAMES = ("config.json", "config.yaml")
CHECKPOINT_PATTERNS = ("checkpoints/best.pt", "checkpoints/last.pt", "best*.pt", "*.pt", "checkpoints/*.pt")


@dataclass(frozen=True)
class Run:
    """A resolved run: its checkpoint, config and a display label."""

    checkpoint: Path
    cfg: RunConfig
    label: str


def _read_config(file: Path) -> RunConfig:
    data = read_json(file, "a run config (JSON)") if file.suffix == ".json" else read_yaml(file, "a run config (YAML)")
    if isinstance(data, dict) and isinstance(data.get("config"), dict):
        data = data["config"]
    try:
        return RunConfig.model_validate(data)
    except ValidationError as e:
        raise from_validation(file, e, model=RunConfig) from None


def _find_checkpoint(run_dir: Path) -> Path:
    for pattern in CHECKPOINT_PATTERNS:
        found = sorted(run_dir.glob(pattern), key=lambda p: p.stat().st_mtime)
        if found:
            return found[-1]
    for name in ("best.pt", "last.pt"):  # a FINISHED run's checkpoint lives in MLflow only
        if pointer_path(run_dir / "checkpoints" / name).is_file():
            return resolve_checkpoint(run_dir / "checkpoints" / name)
    raise InputError(run_dir, "checkpoint", "a run folder with a .pt checkpoint or its MLflow pointer (train first)", "none found")


def _find_config(start: Path) -> Path | None:
    for folder in (start, *start.parents[:2]):
        for name in CONFIG_NAMES:
            if (folder / name).is_file():
                return folder / name
    return None


def resolve_run(path: str | Path, config: str | Path | None = None, label: str | None = None) -> Run:
    """A run folder or a checkpoint file, with its config (``config`` or found beside it)."""
    path = Path(path)
    if not path.exists() and not pointer_path(path).is_file():
        raise InputError(path, "RUN_OR_CHECKPOINT", "a run folder or a checkpoint file", "missing")
    ckpt = _find_checkpoint(path) if path.is_dir() else resolve_checkpoint(path)
    cfg_file = Path(config) if config else _find_config(path if path.is_dir() else path.parent)
    if cfg_file is None or not cfg_file.is_file():
        raise InputError(path, "config", f"one of {CONFIG_NAMES} in the run folder, or --config", "none found")
    cfg = _read_config(cfg_file)
    return Run(ckpt, cfg, label or cfg.navigator.name)


def run_traces(run: Run, episodes: list[int], out_dir: Path, split: str | None = None,
               only: bool = False) -> dict[int, EpisodeTrace]:
    """Evaluate ``run`` on its fixed list (``split`` or its config's) and keep the chosen episodes'
    traces, keyed by episode index. Writes the evaluation's CSV and metrics under ``out_dir``.
    ``only``: evaluate just the chosen episodes (each with its own per-episode noise, as in the
    full list; check the actions against the run's ``episodes.csv`` where it matters)."""
    from ..envs.episodes import SPLIT_FILES, load_episodes
    from ..rl.context import run_paths
    from ..rl.evaluate import evaluate

    cfg = run.cfg if split is None else run.cfg.model_copy(update={"eval": run.cfg.eval.model_copy(update={"episodes": split})})
    n = len(load_episodes(run_paths(cfg).episodes / SPLIT_FILES[cfg.eval.episodes]))
    bad = sorted(e for e in episodes if not 0 <= e < n)
    if bad:
        raise InputError(None, "--episodes", f"indices in the {cfg.eval.episodes} list (0..{n - 1})", bad)
    result = evaluate(run.checkpoint, cfg, out_dir, record=list(episodes), only=list(episodes) if only else None)
    traces = {int(tr.extra["episode"]): tr for tr in result.traces}
    for tr in traces.values():
        tr.navigator = tr.navigator or cfg.navigator.name
    return traces


def _graph_kind(cfg: RunConfig) -> str:
    """The HOZ baseline plans on the discrete (one-hot, vote-count) graph, the others on the paper's."""
    return "discrete" if cfg.navigator.name == "hoz" else "continuous"


def _object_features(cfg: RunConfig, world: World, kind: str, store=None) -> np.ndarray | None:
    """The object features (22, D) zones are placed with; ``store``: the run's feature store when
    the caller has it open (an evaluation's), else it is opened here."""
    if kind == "discrete":
        return np.eye(len(CATEGORIES), dtype=np.float32)
    if store is not None:
        return np.asarray(store.object_features, dtype=np.float32)
    from ..encoders.store import FeatureStore
    from ..rl.context import encoder_tag, run_paths

    folder = run_paths(cfg).features(encoder_tag(cfg))
    return np.asarray(FeatureStore.open(folder, world, verify=False).object_features, dtype=np.float32) if folder.is_dir() else None


def _graphs(cfg: RunConfig) -> dict | None:
    """The run's knowledge graphs of its navigator's kind, by room type (None: none built)."""
    from ..graph.artifact import load_graphs
    from ..rl.context import graph_tag, run_paths

    gdir = run_paths(cfg).graphs(graph_tag(cfg))
    kind = _graph_kind(cfg)
    return load_graphs(gdir, kind) if (gdir / kind / "manifest.json").is_file() else None


def _zones(scene: Scene, smap, graphs: dict | None, feats: np.ndarray | None) -> ZoneLayout | None:
    graph = None if graphs is None else graphs.get(scene.room_type)
    if graph is None or feats is None or feats.shape[1] != graph.dim:
        return None
    return zone_layout(scene, smap, position_zones(scene, graph.nodes, feats), graph.edges)


def scene_zones(cfg: RunConfig, world: World, scene: Scene, smap) -> ZoneLayout | None:
    """Zones of ``scene`` from the run's knowledge graph, or None when the run has no graph built."""
    graphs = _graphs(cfg)
    return _zones(scene, smap, graphs, None if graphs is None else _object_features(cfg, world, _graph_kind(cfg)))


def episode_contexts(cfg: RunConfig, scenes: list[str], world: World | None = None, store=None) -> dict[str, EpisodeContext]:
    """Scene name -> context (scene, map, zones of ``cfg``'s graph) for the run's world. ``world``
    and ``store``: the world (holding ``scenes``) and feature store an evaluation has just
    stepped, drawn on as they are; else the scenes and the store are opened here. The graphs are
    read once for all scenes."""
    world = _open_world(cfg, scenes) if world is None else world
    graphs = _graphs(cfg)
    feats = None if graphs is None else _object_features(cfg, world, _graph_kind(cfg), store)
    out = {}
    for name in dict.fromkeys(scenes):
        scene = world.scenes[world.names.index(name)]
        ctx = EpisodeContext.of(scene)
        out[name] = EpisodeContext(scene, ctx.smap, _zones(scene, ctx.smap, graphs, feats))
    return out


def _open_world(cfg: RunConfig, scenes: list[str]) -> World:
    from ..rl.context import run_paths

    return World.open(run_paths(cfg).scenes, list(dict.fromkeys(scenes)))


def run_zones(runs: list[Run], contexts: dict[str, EpisodeContext]) -> dict[str, dict[str, ZoneLayout | None]]:
    """Scene -> label -> zones of that run's own graph (HOZ's discrete graph differs from the
    paper's), computed once per distinct graph."""
    world = _open_world(runs[0].cfg, list(contexts))
    cache: dict[tuple, ZoneLayout | None] = {}
    out: dict[str, dict[str, ZoneLayout | None]] = {}
    for name, ctx in contexts.items():
        scene = world.scenes[world.names.index(name)]
        for r in runs:
            key = (name, _graph_kind(r.cfg), r.cfg.encoder.name, r.cfg.encoder.weights, r.cfg.data_root, r.cfg.profile, r.cfg.world)
            if key not in cache:
                cache[key] = scene_zones(r.cfg, world, scene, ctx.smap)
            out.setdefault(name, {})[r.label] = cache[key]
    return out


def record_traces(cfg: RunConfig, traces: list[EpisodeTrace], path: str | Path, label: str | None = None,
                  jpeg_quality: int = 75, world: World | None = None, store=None):
    """Write an evaluation's recorded traces (``EvalResult.traces``) to one ``.rrd``; returns
    :class:`~akgvp.viz.record.RecordingStats`. What ``akgvp evaluate --record`` can call.
    ``world`` / ``store``: the evaluation's own (``EvalResult.world``, ``.store``), so the scenes
    and features it stepped are not opened a second time."""
    from .record import RecordItem, write_recording

    contexts = episode_contexts(cfg, [tr.scene for tr in traces], world, store)
    items = [RecordItem(int(tr.extra.get("episode", i)), label or tr.navigator or cfg.navigator.name, tr, contexts[tr.scene])
             for i, tr in enumerate(traces)]
    return write_recording(path, items, jpeg_quality=jpeg_quality)
