"""``lstde`` and ``akgvp-released``: L-sTDE (Zhang et al. 2023, "Layout-based Causal Inference for
Object Navigation", CVPR) and the model the public AKGVP code actually runs."""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field
from torch import Tensor

from ...fields import Float, Int
from ...replay import Recorded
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
    RandomKeep,
    counterfactual,
    done_gate,
    tde_logits,
    tde_scale,
    tile,
)
from ..priors import (
    MEMORY,
    UPDATE_SCALE,
    attention_weights,
    initial_prior_state,
    prior_step,
    resolve_priors,
)
from .detection import RowMaps, detection_rows

PRIOR_KEYS = ("prior_alpha", "prior_memory", "prior_kappa")


class LSTDEOptions(NavigatorOptions):
    """L-sTDE's settings (released ``utils/command_parser.py`` and README)."""

    hidden: Int = Field(HIDDEN, ge=1, description="LSTM hidden size (released: 512).")
    lstm_layers: Int = Field(2, ge=1, description="LSTM layers (released: 2).")
    dropout: Float = Field(DROPOUT, ge=0, lt=1, description="Dropout on the image map and fused map (released: 0.25).")
    tde: bool = Field(True, description="Total direct effect at evaluation (README --TDE_self True); False = the layout model alone.")
    counterfactual: Literal["zeros", "ones", "random"] = Field("zeros", description="Counterfactual image and indicator maps (README --TDE_mode zero).")
    tau: Float = Field(0.5, description="tau of s = clamp(kappa - tau, -0.001, 0.8) (README --TDE_threshold 0.5; parser default 2.0).")
    train_zero_p: Float = Field(0.5, ge=0, le=1, description="Training-time probability of zeroing the image and indicator maps (released rand_zero).")
    fixed_scale: Float | None = Field(None, description="Use this s instead of the kappa-derived one (tests, ablations).")
    update_scale: Float = Field(UPDATE_SCALE, gt=0, description="Dirichlet update coefficient on a new view (released update_co 5.0).")
    memory: Int = Field(MEMORY, ge=1, description="Views remembered for novelty (released stack_length 20; 1 reproduces its slot-0 overwrite).")
    done_gate: bool = Field(True, description="Multiply Done's logit by 0.58 x target-visible (released action_at).")
    hard_done_mask: bool = Field(False, description="Departure from the released gate (off in the paper-size profile): Done's logit is -30 instead of 0 while the detector does not report the target.")
    prev_action: ActionInput = Field("probs", description="What f_act reads: 'probs', the previous step's action probabilities (released agents' last_action_probs, here detached), or 'one-hot' of the previous action.")


@register_navigator
class LSTDENavigator(Recorded, Navigator):
    """L-sTDE: a per-room-type object co-occurrence prior weights the object features, and at
    test time the total direct effect removes the bias of the layout experience (paper Tables
    I/II "L-sTDE"; public code ``sx-zhang/Layout-based-sTDE`` ``models/LayoutModel.py``,
    ``models/object_distribution.py``, ``agents/navigation_agent.py``).

    Per step: the prior is updated from ``Obs.visible`` (:func:`akgvp.policy.priors.prior_step`);
    the detection rows ``(B, 22, F)`` weighted by ``P[:, g]`` go through ``Linear(F, 128)`` + ReLU
    + ``Linear(128, 49)`` + ReLU -> ``(B, 22, 7, 7)`` (``graph_detection_feature``); unweighted rows
    through a second MLP -> the indicator map ``(B, 22, 7, 7)`` (``graph_detection_indicator``);
    f_img -> 1x1 conv 64; f_act -> 10; concatenated (118 ch) -> ``pointwise`` 64 -> ``(B, 3136)``
    -> ``LSTM(3136, 512, 2)`` -> logits ``(B, 6)`` (Done gated, ``action_at``), value ``(B,)``.
    Training zeroes the image and indicator maps with p 0.5; evaluation adds a counterfactual pass
    with them replaced and returns ``(1 + s) fact - s counterfact``, ``s = clamp(kappa - tau,
    -0.001, 0.8)``; ``info["kappa"]``, ``info["tde_scale"]`` report it.

    What differs: no DETR appearance or boxes (rows = visibility + indicator, ``detection.py``),
    so the released appearance-mixing layers are absent; the prior is counted on this world's
    training scenes (context ``priors=``, else built from ``train_world=``); the
    prior is updated once per step (the released eval updates it again in the counterfactual
    pass, which decays kappa by 0.8 before it is used); batched with per-row zeroing.

    Shapes are for the 7x7 RN50 map; an ``s x s`` map (``InputDims.img_size``, 2 for the tiny
    encoders) gives ``s x s`` maps everywhere and ``64 s^2`` LSTM inputs.

    While acting (:mod:`akgvp.replay`) each step records the prior's attention weights, so the
    learner's recompute batches the maps over the whole rollout without stepping the prior again.
    """

    name = "lstde"
    released_reward = RELEASED_REWARD  # sx-zhang/Layout-based-sTDE episodes/basic_episode.py judge()
    Options = LSTDEOptions
    #: Whether each detection row carries the target's object feature (released AKGVP) or not.
    text_rows: bool = False

    def __init__(self, dims: InputDims, opts: LSTDEOptions, *, priors=None, train_world=None, world=None,
                 train_scenes=None, **_context):
        super().__init__()
        self.opts, self.dims = opts, dims
        alpha, self.prior_source = resolve_priors(priors, train_world if train_world is not None else world, train_scenes)
        self.register_buffer("priors", alpha)
        row = 1 + (dims.obj_dim if self.text_rows else 1)
        self.img = ImageReducer(dims.img_channels, IMG_REDUCED)
        self.exp_maps = RowMaps(row, mlp=True, relu=True, side=dims.img_size)
        self.ind_maps = RowMaps(row, mlp=True, relu=False, side=dims.img_size)
        self.act = ActionEmbedding(dims.n_actions, ACT_EMBED, opts.prev_action)
        self.img_dropout = Dropout(opts.dropout)
        self.zero_obs = RandomKeep(opts.train_zero_p)
        self.fusion = PointwiseFusion(IMG_REDUCED + 2 * dims.n_categories + ACT_EMBED, IMG_REDUCED, opts.dropout, dims.img_size)
        self.core = LSTMActorCritic(self.fusion.out_dim, opts.hidden, opts.lstm_layers, dims.n_actions)

    def initial_state(self, obs: Obs) -> State:
        state = self.core.initial_state(obs.batch_size, obs.target.device)
        state.update(initial_prior_state(self.priors, obs.room_type, self.opts.memory))
        return state

    def _maps(self, obs: Obs, w: Tensor, img: Tensor | None = None) -> dict[str, Tensor]:
        """Input maps from the prior's weights ``w (B, 22)``: img ``(B, 64, 7, 7)`` (``img``, if
        computed already), exp and ind ``(B, 22, 7, 7)``, act ``(B, 10, 7, 7)``."""
        rows = detection_rows(obs, self.dims.n_categories, self.text_rows)
        return {"img": self.img(obs.f_img) if img is None else img, "exp": self.exp_maps(rows * w.unsqueeze(-1)),
                "ind": self.ind_maps(rows), "act": tile(self.act(obs), self.dims.img_size)}

    def _train_maps(self, maps: dict[str, Tensor], rows: int, device: torch.device) -> dict[str, Tensor]:
        """Training zeroes the image and indicator maps with probability ``train_zero_p`` per row."""
        keep = self.zero_obs(rows, device)
        return {k: (v * keep if k in ("img", "ind") else v) for k, v in maps.items()}

    def _fuse(self, maps: dict[str, Tensor]) -> Tensor:
        return self.fusion(torch.cat([self.img_dropout(maps["img"]), maps["exp"], maps["ind"], maps["act"]], 1))

    def _decide(self, maps: dict[str, Tensor], state: State) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        return self.core(self._fuse(maps), state["h"], state["c"])

    def _scale(self, kappa: Tensor) -> Tensor:
        if self.opts.fixed_scale is not None:
            return torch.full_like(kappa, float(self.opts.fixed_scale))
        return tde_scale(kappa, self.opts.tau)

    def step(self, obs: Obs, state: State) -> NavOutput:
        alpha, memory, kappa, _ = prior_step(state["prior_alpha"], state["prior_memory"], state["prior_kappa"],
                                             obs.visible, self.opts.update_scale)
        w = attention_weights(alpha, obs.target)
        if self.replaying:  # a step-by-step recompute: computed here again
            self.take(obs.batch_size)
        elif self.acting:
            self.record(w)
        maps = self._maps(obs, w)
        info: dict[str, Tensor] = {"kappa": kappa}
        if self.training:
            maps = self._train_maps(maps, obs.batch_size, obs.target.device)
        logits, value, h, c = self._decide(maps, state)
        if not self.training and self.opts.tde:
            cf_maps = {k: (counterfactual(v, self.opts.counterfactual) if k in ("img", "ind") else v) for k, v in maps.items()}
            cf, _, _, _ = self._decide(cf_maps, state)
            s = self._scale(kappa)
            logits, info["tde_scale"] = tde_logits(logits, cf, s), s
        logits = self._gate(logits, obs)
        new_state = {"h": h, "c": c, "prior_alpha": alpha, "prior_memory": memory, "prior_kappa": kappa}
        return NavOutput(logits, value, new_state, info)

    def sequence(self, steps: list[Obs], state: State | None) -> tuple[Tensor, Tensor]:
        """The rollout being replayed (training): maps from the recorded prior weights, zeroing,
        fusion and heads over all T*B rows, the LSTM replayed."""
        if not (self.training and self.replaying):
            return super().sequence(steps, state)
        obs, keep = self.rollout_rows(steps, skip=("f_img",))
        (w,) = self.take_stacked(obs.batch_size)
        maps = self._train_maps(self._maps(obs, w, self.img.sequence([o.f_img for o in steps])), obs.batch_size, obs.target.device)
        logits, value = self.core.sequence(self._fuse(maps), keep)
        return self._gate(logits, obs).view(*keep.shape, -1), value.view(keep.shape)

    def _gate(self, logits: Tensor, obs: Obs) -> Tensor:
        return done_gate(logits, obs, hard=self.opts.hard_done_mask) if self.opts.done_gate else logits


@register_navigator
class ReleasedAKGVPNavigator(LSTDENavigator):
    """What the public AKGVP code runs (``nuoxu/AKGVP`` ``models/AKGVP.py``): L-sTDE's model with
    the CLIP RN50 image map and the target indicator multiplied by CLIP text embeddings
    (``target_clip_feat = indicator * clip_object``, 22 x 1024), so the detection rows are
    ``[visible_i, indicator_i * f_obj]`` ``(B, 22, 1 + D)``; everything else as ``lstde``,
    including the co-occurrence prior and the total direct effect. No zone graph (DESIGN.md).

    What differs: as ``lstde`` (no DETR rows, prior from this world). Which image encoder is a
    matter of the spec: the released code uses the CLIP RN50 map (``encoder: clip-rn50``).
    """

    name = "akgvp-released"
    Options = LSTDEOptions
    text_rows = True
