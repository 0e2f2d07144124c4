"""``baseline``: the target-driven navigator of Zhu et al. 2017 ("Target-driven Visual Navigation
in Indoor Scenes using Deep Reinforcement Learning", ICRA), in the form the HOZ / L-sTDE repos
run it as Table I's "Baseline"."""

from __future__ import annotations

import torch
from pydantic import Field
from torch import Tensor

from ...fields import Float, Int
from ...replay import is_replaying
from ..base import InputDims, Navigator, NavigatorOptions, NavOutput, Obs, State, register_navigator
from ..common import (
    ACT_EMBED,
    DROPOUT,
    HIDDEN,
    IMG_REDUCED,
    RELEASED_REWARD,
    ActionEmbedding,
    ActionInput,
    Dropout,
    ImageReducer,
    LSTMActorCritic,
    PointwiseFusion,
    tile,
)
from .detection import RowMaps, detection_rows


class BaselineOptions(NavigatorOptions):
    """Sizes of the released ``BaseModel``."""

    hidden: Int = Field(HIDDEN, ge=1, description="LSTM hidden size (released: 512).")
    lstm_layers: Int = Field(2, ge=1, description="LSTM layers (released: 2).")
    dropout: Float = Field(DROPOUT, ge=0, lt=1, description="Dropout on the image map and fused map (released: 0.25).")
    prev_action: ActionInput = Field("probs", description="What f_act reads: 'probs', the previous step's action probabilities (released agents' last_action_probs, here detached), or 'one-hot' of the previous action.")


@register_navigator
class BaselineNavigator(Navigator):
    """Zhu-2017-style Baseline: image feature + target embedding + previous action into the same
    LSTM actor-critic, no graph (paper Table I/II "Baseline"; public code
    ``sx-zhang/HOZ`` and ``Layout-based-sTDE`` ``models/basemodel.py``).

    f_img ``(B, C, 7, 7)`` -> 1x1 conv to 64 + ReLU + dropout; the target embedding is the
    per-category detection table ``(B, 22, 2)`` -> ``Linear(2, 49)`` + ReLU -> ``(B, 22, 7, 7)``
    (``detection_feature``); f_act one-hot -> ``Linear(6, 10)`` tiled; concatenated (96 ch) ->
    ``pointwise`` 1x1 conv to 64 -> ``(B, 3136)`` -> ``LSTM(3136, 512, 2)`` -> logits ``(B, 6)``,
    value ``(B,)``. The target enters as a one-hot indicator, so an unseen goal has never been
    trained on (its zero-shot weakness in Table II).

    What differs: the detector's 512-d appearance and bounding box are replaced by ground-truth
    visibility (``detection.py``); Zhu et al.'s siamese target-image branch is the indicator row,
    as in the HOZ repo. State: ``h, c (B, 2, 512)``.

    Shapes are for the 7x7 RN50 map; an ``s x s`` map (``InputDims.img_size``, 2 for the tiny
    encoders) gives ``s x s`` maps everywhere and ``64 s^2`` LSTM inputs.
    """

    name = "baseline"
    released_reward = RELEASED_REWARD  # the AKGVP / L-sTDE repos train it with their judge()
    Options = BaselineOptions

    def __init__(self, dims: InputDims, opts: BaselineOptions, **_context):
        super().__init__()
        self.opts, self.dims = opts, dims
        self.img = ImageReducer(dims.img_channels, IMG_REDUCED)
        self.target = RowMaps(2, mlp=False, side=dims.img_size)
        self.act = ActionEmbedding(dims.n_actions, ACT_EMBED, opts.prev_action)
        self.img_dropout = Dropout(opts.dropout)
        self.fusion = PointwiseFusion(IMG_REDUCED + dims.n_categories + ACT_EMBED, IMG_REDUCED, opts.dropout, dims.img_size)
        self.core = LSTMActorCritic(self.fusion.out_dim, opts.hidden, opts.lstm_layers, dims.n_actions)

    def initial_state(self, obs: Obs) -> State:
        return self.core.initial_state(obs.batch_size, obs.target.device)

    def _fuse(self, obs: Obs, img: Tensor | None = None) -> Tensor:
        """The fused input of the LSTM, ``(R, 64 side^2)`` for the R rows of ``obs`` (``img``: the
        image map, if computed already)."""
        maps = [
            self.img_dropout(self.img(obs.f_img) if img is None else img),
            self.target(detection_rows(obs, self.dims.n_categories)),
            tile(self.act(obs), self.dims.img_size),
        ]
        return self.fusion(torch.cat(maps, 1))

    def step(self, obs: Obs, state: State) -> NavOutput:
        logits, value, h, c = self.core(self._fuse(obs), state["h"], state["c"])
        return NavOutput(logits, value, {"h": h, "c": c})

    def sequence(self, steps: list[Obs], state: State | None) -> tuple[Tensor, Tensor]:
        """The rollout being replayed: maps and fusion over all T*B rows, the LSTM replayed."""
        if not is_replaying(self.core.lstm):
            return super().sequence(steps, state)
        obs, keep = self.rollout_rows(steps, skip=("f_img",))
        logits, value = self.core.sequence(self._fuse(obs, self.img.sequence([o.f_img for o in steps])), keep)
        return logits.view(*keep.shape, -1), value.view(keep.shape)
