"""``hoz``: Hierarchical Object-to-Zone graph (Zhang et al. 2021, "Hierarchical Object-to-Zone
Graph for Object Navigation", ICCV)."""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor

from ...constants import ROOM_TYPES
from ...fields import Float, Int
from ...replay import is_replaying
from ..base import InputDims, Navigator, NavigatorOptions, NavOutput, Obs, State, register_navigator
from ..common import (
    ACT_EMBED,
    DROPOUT,
    HIDDEN,
    HOZ_REWARD,
    IMG_REDUCED,
    ActionEmbedding,
    ActionInput,
    Dropout,
    ImageReducer,
    LSTMActorCritic,
    PointwiseFusion,
    done_gate,
    tile,
)
from .detection import RowMaps, detection_rows, indicator

HL_PREFIX = "hl."


class HOZOptions(NavigatorOptions):
    """HOZ's settings (``sx-zhang/HOZ`` ``models/hoz.py``; graph sizes from DESIGN.md)."""

    hidden: Int = Field(HIDDEN, ge=1, description="LSTM hidden size (released: 512).")
    lstm_layers: Int = Field(2, ge=1, description="LSTM layers (released: 2).")
    dropout: Float = Field(DROPOUT, ge=0, lt=1, description="Dropout on the image map and fused map (released: 0.25).")
    lambda_init: Float = Field(0.005, description="Initial adaptation rate lambda (released fuse_scale 0.005).")
    zones: Int = Field(8, ge=2, description="Zones per room when the graph is built from the world context (HOZ: 8).")
    epsilon: Float = Field(0.5, gt=0, description="Eq.-3 adjacency distance (m) when built from the world context.")
    done_gate: bool = Field(True, description="Multiply Done's logit by 0.58 x target-visible (released action_at).")
    hard_done_mask: bool = Field(False, description="Departure from the released gate (off in the paper-size profile): Done's logit is -30 instead of 0 while the detector does not report the target.")
    prev_action: ActionInput = Field("probs", description="What f_act reads: 'probs', the previous step's action probabilities (released agents' last_action_probs, here detached), or 'one-hot' of the previous action.")


def _is_discrete(graphs) -> bool:
    first = next(iter(graphs.values()))
    return first.manifest.get("kind") == "discrete"


def _from_world(opts: HOZOptions, world, train_scenes, zero_shot: bool, seed: int, base_detector=None):
    """Discrete graphs built from the world's (training) scenes as ``base_detector`` (default ground
    truth; the run's learned detector when the context has one) reports them, the zero-shot
    categories hidden from it when ``zero_shot``."""
    from ...constants import ZERO_SHOT_HELD_OUT
    from ...graph.build import build_graphs
    from ...graph.observe import ground_truth_detector, masked_detector

    names = set(train_scenes) if train_scenes is not None else set(world.names)
    scenes = [s for s in world.scenes if s.name in names]
    base = base_detector or ground_truth_detector
    detector = masked_detector(ZERO_SHOT_HELD_OUT, base) if zero_shot else base
    return build_graphs(scenes, None, kind="discrete", zones=opts.zones, epsilon=opts.epsilon, seed=seed,
                        detector=detector).graphs


def build_controller(opts: HOZOptions, *, controller=None, discrete_graphs=None, graphs=None, graphs_dir=None,
                     world=None, train_scenes=None, zero_shot: bool = False, seed: int = 0, detector=None):
    """The discrete high-level controller from the context, first match wins: a ready
    ``controller=``; ``discrete_graphs=``; ``graphs=`` if its manifest says ``kind: discrete``;
    ``graphs_dir/discrete`` (``akgvp graph build`` output, the trainer's ``graphs_dir=``); the
    discrete graphs built from ``world`` (the trainer's ``train_world=``)."""
    from ...graph.artifact import load_graphs
    from ...graph.discrete import DiscreteHighLevelController

    if controller is not None:
        return controller
    if discrete_graphs is None and graphs is not None and _is_discrete(graphs):
        discrete_graphs = graphs
    if discrete_graphs is None and graphs_dir is not None and (Path(graphs_dir) / "discrete" / "manifest.json").is_file():
        discrete_graphs = load_graphs(graphs_dir, "discrete")
    if discrete_graphs is None and world is not None:
        discrete_graphs = _from_world(opts, world, train_scenes, zero_shot, seed, detector)
    if discrete_graphs is None:
        raise ValueError("hoz needs discrete zone graphs: pass discrete_graphs=, graphs_dir= or train_world=")
    return DiscreteHighLevelController(discrete_graphs, lambda_init=opts.lambda_init)


@register_navigator
class HOZNavigator(Navigator):
    """HOZ: a discrete zone graph (one-hot presence vectors, vote counting, K-means zones,
    Kuhn-Munkres merge; :mod:`akgvp.graph.discrete`), online adaptation of the current zone,
    sub-goal zone by Dijkstra on normalised -log(edge), GCN feature of the sub-goal zone
    (paper Tables I/II "HOZ"; public code ``sx-zhang/HOZ`` ``models/hoz.py``).

    Maps: f_img -> 1x1 conv 64 (+ dropout); detection rows ``(B, 22, 2)`` -> ``Linear(2, 128)`` +
    ReLU + ``Linear(128, 49)`` + ReLU -> ``(B, 22, 7, 7)``; f_act -> 10; the room type one-hot
    ``(B, 4)`` tiled; f_gra = the GCN output at the sub-goal zone ``(B, 22)`` tiled. Concatenated
    (122 ch) -> ``pointwise`` 64 -> ``(B, 3136)`` -> ``LSTM(3136, 512, 2)`` -> logits ``(B, 6)``
    (Done gated as the released ``action_at``), value ``(B,)``. ``info`` has the zones.

    What differs: HOZ predicts the room type with a scene classifier from the image and
    detections; here the environment's room type is used (as for every navigator's graph
    choice). Detector rows are ground-truth visibility (``detection.py``). The zone graph is the
    graph engineer's discrete build of this world's training scenes (``graphs_dir/discrete``
    from ``akgvp graph build``, else built from the context's ``train_world=``; a checkpoint's
    buffers replace it on load).

    Shapes are for the 7x7 RN50 map; an ``s x s`` map (``InputDims.img_size``, 2 for the tiny
    encoders) gives ``s x s`` maps everywhere and ``64 s^2`` LSTM inputs.
    """

    name = "hoz"
    released_reward = HOZ_REWARD  # sx-zhang/HOZ episodes/basic_episode.py judge(): no distance term
    Options = HOZOptions

    def __init__(self, dims: InputDims, opts: HOZOptions, *, controller=None, discrete_graphs=None, graphs=None,
                 graphs_dir=None, train_world=None, world=None, train_scenes=None, zero_shot: bool = False,
                 seed: int = 0, detector=None, **_context):
        super().__init__()
        self.opts, self.dims = opts, dims
        self.controller = build_controller(
            opts, controller=controller, discrete_graphs=discrete_graphs, graphs=graphs, graphs_dir=graphs_dir,
            world=train_world if train_world is not None else world, train_scenes=train_scenes,
            zero_shot=zero_shot, seed=seed, detector=detector)
        gra = self.controller.dim
        self.img = ImageReducer(dims.img_channels, IMG_REDUCED)
        self.target = RowMaps(2, mlp=True, relu=True, side=dims.img_size)
        self.act = ActionEmbedding(dims.n_actions, ACT_EMBED, opts.prev_action)
        self.img_dropout = Dropout(opts.dropout)
        ch = IMG_REDUCED + dims.n_categories + ACT_EMBED + len(ROOM_TYPES) + gra
        self.fusion = PointwiseFusion(ch, IMG_REDUCED, opts.dropout, dims.img_size)
        self.core = LSTMActorCritic(self.fusion.out_dim, opts.hidden, opts.lstm_layers, dims.n_actions)

    def initial_state(self, obs: Obs) -> State:
        state = self.core.initial_state(obs.batch_size, obs.target.device)
        hl = self.controller.initial_state(obs.room_type, indicator(obs, self.dims.n_categories))
        state.update({HL_PREFIX + k: v for k, v in hl.items()})
        return state

    def _high_level(self, obs: Obs, state: State) -> tuple[Tensor, State, dict[str, Tensor]]:
        hl = {k[len(HL_PREFIX):]: v for k, v in state.items() if k.startswith(HL_PREFIX)}
        f_gra, hl2, info = self.controller.forward_visible(hl, obs.visible)
        return f_gra, {HL_PREFIX + k: v for k, v in hl2.items()}, dict(info)

    def _fuse(self, obs: Obs, f_gra: Tensor, img: Tensor | None = None) -> Tensor:
        """The fused input of the LSTM, ``(R, 64 side^2)`` for the R rows of ``obs`` (``img``: the
        image map, if computed already)."""
        scene, side = F.one_hot(obs.room_type, len(ROOM_TYPES)).float(), self.dims.img_size
        maps = [
            self.img_dropout(self.img(obs.f_img) if img is None else img),
            self.target(detection_rows(obs, self.dims.n_categories)),
            tile(self.act(obs), side),
            tile(scene, side),
            tile(f_gra.float(), side),
        ]
        return self.fusion(torch.cat(maps, 1))

    def _gate(self, logits: Tensor, obs: Obs) -> Tensor:
        return done_gate(logits, obs, hard=self.opts.hard_done_mask) if self.opts.done_gate else logits

    def step(self, obs: Obs, state: State) -> NavOutput:
        f_gra, hl_state, info = self._high_level(obs, state)
        logits, value, h, c = self.core(self._fuse(obs, f_gra), state["h"], state["c"])
        return NavOutput(self._gate(logits, obs), value, {"h": h, "c": c, **hl_state}, info)

    def sequence(self, steps: list[Obs], state: State | None) -> tuple[Tensor, Tensor]:
        """The rollout being replayed: the zone graph's f_gra of every step (eq. 4 a recurrence),
        maps and fusion over all T*B rows, the LSTM replayed."""
        if not is_replaying(self.core.lstm):
            return super().sequence(steps, state)
        obs, keep = self.rollout_rows(steps, skip=("f_img",))
        f_gra, img = self.controller.sequence(keep), self.img.sequence([o.f_img for o in steps])
        logits, value = self.core.sequence(self._fuse(obs, f_gra, img), keep)
        return self._gate(logits, obs).view(*keep.shape, -1), value.view(keep.shape)
