"""Everything a run opens from disk: worlds, feature stores, graphs, priors, the navigator.

One place resolves a :class:`~akgvp.rl.config.RunConfig` into artifacts, so the trainer, its
worker processes and the evaluator build identical navigators. Navigators receive the
artifacts as ``create_navigator`` context: ``graphs=`` (per-room knowledge graphs),
``graphs_dir=`` (the graph artifact folder, for navigators that read another variant of it),
``priors=`` (L-sTDE co-occurrence priors of the training scenes), ``train_world=`` and
``zero_shot=`` (the 6 held-out categories are removed from training; the zero-shot graphs of
``graphs/<tag>/zeroshot`` are used).
A navigator that needs none of them ignores them.

Zero-shot (``train.zero_shot``, Table II): the 6 held-out categories are absent from every
training-time input and from model selection — the training targets (the sampler), the graphs
(``zeroshot/``), the detector's report ``Obs.visible`` and the current view's eq.-1 feature
(both built with the held-out columns masked, :func:`held_out`), the co-occurrence priors, and
the validation episodes (``val-seen``: seen targets only, opened with the same masking). At
test time (``zeroshot-test``, ``test``) everything is available, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..constants import ZERO_SHOT_HELD_OUT
from ..envs.episodes import SPLIT_FILES, Episode, check_episodes, load_episodes
from ..errors import InputError
from ..io import read_json
from ..paths import WorldPaths, world_paths
from ..policy.akgvp import MissingArtifact
from ..policy.base import InputDims, Navigator, create_navigator
from ..policy.unfrozen import EncoderInTheLoop
from ..profiles import get_profile
from ..scenes.world import World
from .config import RunConfig
from .sensors import ObservationBuilder


def encoder_tag(cfg: RunConfig) -> str:
    """Tag of the feature store / graph folders, e.g. ``clip-rn50@random-init``
    (:func:`akgvp.encoders.encoder_tag`, without building the encoder)."""
    from ..encoders import encoder_tag as tag

    return tag(cfg.encoder.name, cfg.encoder.weights, cfg.encoder.resolved_scale(cfg.profile))


def run_paths(cfg: RunConfig) -> WorldPaths:
    return world_paths(cfg.world, cfg.profile, cfg.data_root)


def held_out(cfg: RunConfig) -> tuple[str, ...]:
    """Categories hidden from the run's training-time inputs: the 6 zero-shot ones, or none."""
    return ZERO_SHOT_HELD_OUT if cfg.train.zero_shot else ()


def validation_split(cfg: RunConfig) -> str:
    """The episode list that selects checkpoints: ``val-seen`` for zero-shot, else ``val``."""
    return "val-seen" if cfg.train.zero_shot else "val"


def learned_detector(cfg: RunConfig):
    """The run's :class:`~akgvp.pretrain.detector.LearnedDetector` (``detector: learned``), else None."""
    if cfg.detector != "learned":
        return None
    from ..pretrain.detector import LearnedDetector, default_detector_weights

    base = run_paths(cfg).base
    return LearnedDetector(cfg.detector_weights or default_detector_weights(base), base / "detections")


def graph_tag(cfg: RunConfig) -> str:
    """Folder of the run's graphs: the encoder tag, plus ``+det-learned`` with the learned detector."""
    from ..graph.artifact import LEARNED_GRAPHS

    return encoder_tag(cfg) + (LEARNED_GRAPHS if cfg.detector == "learned" else "")


def inworld_stamp(cfg: RunConfig) -> str | None:
    """``inworld:<corpus>:s<steps>:<sha12>`` of the file ``weights: inworld`` reads for this run
    (an :class:`InputError` when it is missing), else None."""
    from ..encoders.base import INWORLD, pretrained_file, resolve_weights

    e = cfg.encoder
    if e.weights != INWORLD:
        return None
    file = pretrained_file(run_paths(cfg).pretrained, e.name, e.resolved_scale(cfg.profile))
    return resolve_weights(INWORLD, (), "", file).stamp


def check_artifact_stamps(cfg: RunConfig, store, graphs_dir: Path, det) -> None:
    """The stable folders (``@inworld``, ``+det-learned``) hold what this run reads: the store's
    weights stamp is the in-world file's, the graphs' detector stamp is the run's detector's."""
    want = inworld_stamp(cfg)
    if want is not None and store.weights_stamp != want:
        raise InputError(store.path, "weights_stamp", f"features of the current in-world weights {want} (rerun `akgvp features build "
                         f"--weights inworld`, or `dvc repro`)", store.weights_stamp)
    manifest = graphs_dir / "continuous" / "manifest.json"
    if not manifest.is_file():
        return
    meta = read_json(manifest, "a graph manifest")
    if meta.get("weights_stamp", store.weights_stamp) != store.weights_stamp:
        raise InputError(manifest, "weights_stamp", f"graphs built from the run's features ({store.weights_stamp}; rerun `akgvp graph "
                         "build`, or `dvc repro`)", meta.get("weights_stamp"))
    want = "oracle" if det is None else det.stamp
    if cfg.detector in ("oracle", "learned") and meta.get("detector", "oracle") != want:
        raise InputError(manifest, "detector", f"graphs built from the run's detector ({want}; rerun `akgvp graph build "
                         f"--detector {cfg.detector}`, or `dvc repro`)", meta.get("detector"))


def open_builder(cfg: RunConfig, world: World, hidden: tuple[str, ...] = ()) -> ObservationBuilder:
    """Feature store + current-view graph features of ``world``; the ``hidden`` categories are
    never reported by the detector (ground truth or learned) nor mixed into the eq.-1 view feature."""
    from ..encoders.store import FeatureStore
    from ..graph.observe import ground_truth_detector, masked_detector, view_features

    store = FeatureStore.open(run_paths(cfg).features(encoder_tag(cfg)), world)
    det = learned_detector(cfg)
    check_artifact_stamps(cfg, store, run_paths(cfg).graphs(graph_tag(cfg)), det)
    detections = None if det is None else np.concatenate([det(s) for s in world.scenes])
    seen = masked_detector(hidden, det or ground_truth_detector) if hidden else det
    return ObservationBuilder(world, store, view_features(world, store.object_features, seen), cfg.detector,
                              frames=not cfg.encoder.frozen, hidden=hidden, detections=detections)


@dataclass
class TrainingContext:
    """The training world, its observation builder and the navigator context."""

    cfg: RunConfig
    world: World
    builder: ObservationBuilder
    context: dict = field(default_factory=dict)

    @property
    def dims(self) -> InputDims:
        return self.builder.dims

    def make_navigator(self) -> Navigator:
        """A fresh navigator (weights from the torch RNG: seed first for reproducibility)."""
        return build_navigator(self.cfg, self.dims, self.context)


def build_navigator(cfg: RunConfig, dims: InputDims, context: dict) -> Navigator:
    """The run's navigator for inputs of ``dims`` with the artifacts ``context``
    (:func:`navigator_context`); weights from the torch RNG."""
    nc = cfg.navigator
    try:
        nav = create_navigator(nc.name, dims, nc.options, **context)
    except MissingArtifact as e:
        raise InputError(context["graphs_dir"], "graphs", f"{e} (run `akgvp graph build`)", "missing") from None
    return nav if cfg.encoder.frozen else EncoderInTheLoop(nav, trainable_trunk(cfg))


def trainable_trunk(cfg: RunConfig) -> torch.nn.Module:
    """The encoder's image trunk with gradients on (Table III "frozen: no"), same weights as the store."""
    from ..encoders import create_encoder

    e = cfg.encoder
    return create_encoder(e.name, e.weights, e.resolved_scale(cfg.profile), run_paths(cfg).pretrained).unfreeze()


def navigator_context(cfg: RunConfig, train_world: World) -> dict:
    """The artifacts navigators may use (see the module docstring)."""
    from ..policy.priors import build_priors

    ctx: dict = {"train_world": train_world, "priors": build_priors(train_world, hidden=held_out(cfg)),
                 "zero_shot": cfg.train.zero_shot}
    det = learned_detector(cfg)
    if det is not None:
        ctx["detector"] = det
    gdir = run_paths(cfg).graphs(graph_tag(cfg))
    if cfg.train.zero_shot:
        gdir = gdir / "zeroshot"
    ctx["graphs_dir"] = gdir
    if (gdir / "continuous").is_dir():
        from ..graph.artifact import load_graphs

        ctx["graphs"] = load_graphs(gdir)
    return ctx


def open_training(cfg: RunConfig) -> TrainingContext:
    """Open the training split of the run's world with everything a navigator needs."""
    world = open_train_world(cfg)
    return TrainingContext(cfg, world, open_builder(cfg, world, held_out(cfg)), navigator_context(cfg, world))


def open_train_world(cfg: RunConfig) -> World:
    """The training split of the run's world (its scenes only)."""
    return World.open(run_paths(cfg).scenes, get_profile(cfg.profile).scenes("train"))


def open_navigator(cfg: RunConfig, dims: InputDims) -> Navigator:
    """The run's navigator for an evaluation whose builder gives ``dims`` (the training split's
    are the same: one encoder): the training split's artifacts without its observation builder
    (its features, detections and eq.-1 view features), which a trained navigator does not need."""
    return build_navigator(cfg, dims, navigator_context(cfg, open_train_world(cfg)))


def open_episodes(cfg: RunConfig, split: str) -> tuple[list[Episode], World, ObservationBuilder]:
    """The fixed episode list ``split`` (val | val-seen | test | zeroshot-test), its world and
    builder. ``val-seen`` is model selection, so a zero-shot run's builder hides the held-out
    categories there too; every other list sees everything."""
    paths = run_paths(cfg)
    file = Path(paths.episodes) / SPLIT_FILES[split]
    episodes = load_episodes(file)
    names = list(dict.fromkeys(e.scene for e in episodes))
    world = World.open(paths.scenes, names)
    check_episodes(file, episodes, {s.name: s for s in world.scenes}, read_json(file, "an episode list").get("header"))
    return episodes, world, open_builder(cfg, world, held_out(cfg) if split == "val-seen" else ())


def count_parameters(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
