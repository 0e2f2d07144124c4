"""AKGVP-Base and AKGVP-CI (paper III-C; L-sTDE's causal inference for CI, docs/navigators.md).

The low-level controller takes the concatenation of f_img, f_obj, f_gra and f_act (paper III-C).
The exact fusion follows the released code (see :mod:`akgvp.policy.common`): every input becomes
a 7x7 map (f_img by the 1x1 conv 2048->64, the vectors by Linear + ReLU tiled over the grid),
the maps are concatenated on channels, fused by a 1x1 conv to 64, flattened (3136) and fed to
a 2-layer LSTM(512) with a linear actor and a two-layer critic.

Switching a component off (Table IV) drops its map from the concatenation and does not build
its embedding; nothing else changes (the fusion conv simply has fewer input channels).
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field
from torch import Tensor

from ..fields import Float, Int
from ..replay import is_replaying
from .base import InputDims, Navigator, NavigatorOptions, NavOutput, Obs, State, register_navigator
from .common import (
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
    VectorEmbedding,
    counterfactual,
    done_gate,
    tde_logits,
    tde_scale,
    tile,
)
from .priors import MEMORY, UPDATE_SCALE, initial_prior_state, prior_step, resolve_priors

PRIOR_KEYS = ("prior_alpha", "prior_memory", "prior_kappa")

HL_PREFIX = "hl."


class MissingArtifact(ValueError):
    """A navigator needs an artifact (e.g. knowledge graphs) that its context does not carry."""


class AKGVPOptions(NavigatorOptions):
    """Options of AKGVP-Base (and the base part of AKGVP-CI)."""

    use_img: bool = Field(True, description="Feed f_img (Table IV).")
    use_obj: bool = Field(True, description="Feed f_obj (Table IV).")
    use_gra: bool = Field(True, description="Feed f_gra from the high-level controller (Table IV).")
    use_act: bool = Field(True, description="Feed f_act, the previous action one-hot (Table IV).")
    hidden: Int = Field(HIDDEN, ge=1, description="LSTM hidden size (released code: 512).")
    lstm_layers: Int = Field(2, ge=1, description="LSTM layers (released code: nn.LSTM(3136, 512, 2)).")
    dropout: Float = Field(DROPOUT, ge=0, lt=1, description="Dropout on the image map and fused map (released: 0.25).")
    vector_embed: Int = Field(32, ge=1, description="Channels of the tiled f_obj and f_gra maps (our choice; the released code uses 22-channel maps).")
    done_gate: bool = Field(True, description="Multiply Done's logit by 0.58 x the detector's report of the target in view (released code's action_at_scale; the paper is silent). Reads Obs.visible, so RunConfig.detector decides what it sees.")
    hard_done_mask: bool = Field(False, description="Departure from the released gate (off in the paper-size profile): Done's logit is -30 instead of 0 while the detector does not report the target.")
    prev_action: ActionInput = Field("one-hot", description="What f_act reads: 'one-hot', the previous action as a 6-d one-hot (paper III-C), or 'probs', the previous step's action probabilities (the released code's last_action_probs).")


class AKGVPCIOptions(AKGVPOptions):
    """AKGVP-CI: Base + L-sTDE's total direct effect at inference (values of L-sTDE's README /
    parser; see docs/navigators.md, "AKGVP-CI")."""

    counterfactual: Literal["zeros", "ones", "random"] = Field("zeros", description="Counterfactual replacement of the observation (the f_img map): L-sTDE --TDE_mode (README: zero; parser default random).")
    tau: Float = Field(0.5, description="Threshold tau of s = clamp(kappa - tau, -0.001, 0.8): L-sTDE --TDE_threshold (README: 0.5; parser default 2.0, which never lets s > 0 since kappa < 1).")
    train_zero_p: Float = Field(0.5, ge=0, le=1, description="Training-time probability of zeroing the observation (f_img map) per row and step (L-sTDE rand_zero: 0.5).")
    fixed_scale: Float | None = Field(None, description="Use this s instead of the kappa-derived one (ablations, tests).")
    update_scale: Float = Field(UPDATE_SCALE, gt=0, description="Dirichlet update coefficient on a new view, the kappa of the TDE scale (L-sTDE update_co 5.0).")
    memory: Int = Field(MEMORY, ge=1, description="Views remembered for novelty (L-sTDE stack_length 20).")


def _build_controller(graphs, controller):
    if controller is not None:
        return controller
    if graphs is None:
        return None
    from ..graph.controller import HighLevelController

    return HighLevelController(graphs)


@register_navigator
class AKGVPBase(Navigator):
    """AKGVP-Base: zone-graph high-level controller + LSTM low-level controller (paper III).

    Context: ``graphs=`` the per-room knowledge graphs (``load_graphs``) or ``controller=`` a
    ready high-level controller module; needed only when f_gra is on. Other context is ignored.

    ``done_gate`` (default on): Done's logit times 0.58 x the detector's report of the target, as
    the released code's ``action_at_scale`` does (the paper does not mention it); with
    ``RunConfig.detector: none`` the gate sees nothing and only caps Done's logit at 0.
    """

    name = "akgvp-base"
    released_reward = RELEASED_REWARD  # nuoxu/AKGVP episodes/basic_episode.py judge()
    Options = AKGVPOptions

    def __init__(self, dims: InputDims, opts: AKGVPOptions, *, graphs=None, controller=None, **_context):
        super().__init__()
        self.opts, self.dims = opts, dims
        self.controller = _build_controller(graphs, controller) if opts.use_gra else None
        if opts.use_gra and self.controller is None:
            raise MissingArtifact("akgvp: f_gra needs knowledge graphs (graphs=...)")
        ch = 0
        if opts.use_img:
            self.img = ImageReducer(dims.img_channels, IMG_REDUCED)
            ch += IMG_REDUCED
        if opts.use_obj:
            self.obj = VectorEmbedding(dims.obj_dim, opts.vector_embed)
            ch += opts.vector_embed
        if opts.use_gra:
            self.gra = VectorEmbedding(dims.obj_dim, opts.vector_embed)
            ch += opts.vector_embed
        if opts.use_act:
            self.act = ActionEmbedding(dims.n_actions, ACT_EMBED, opts.prev_action)
            ch += ACT_EMBED
        if ch == 0:
            raise ValueError("akgvp: all four inputs are switched off")
        self.img_dropout = Dropout(opts.dropout)
        self.fusion = PointwiseFusion(ch, IMG_REDUCED, opts.dropout, dims.img_size)
        self.core = LSTMActorCritic(self.fusion.out_dim, opts.hidden, opts.lstm_layers, dims.n_actions)

    def initial_state(self, obs: Obs) -> State:
        state = self.core.initial_state(obs.batch_size, obs.target.device)
        if self.controller is not None:
            hl = self.controller.initial_state(obs.room_type, obs.f_obj)
            state.update({HL_PREFIX + k: v for k, v in hl.items()})
        return state

    def _high_level(self, obs: Obs, state: State) -> tuple[Tensor | None, State, dict[str, Tensor]]:
        """Run the high-level controller: ``f_gra (B, D)``, its next state and info."""
        if self.controller is None:
            return None, {}, {}
        hl = {k[len(HL_PREFIX):]: v for k, v in state.items() if k.startswith(HL_PREFIX)}
        f_gra, hl2, info = self.controller(hl, obs.view_feature, obs.view_has_object)
        return f_gra, {HL_PREFIX + k: v for k, v in hl2.items()}, dict(info)

    def _maps(self, obs: Obs, f_gra: Tensor | None, img: Tensor | None = None) -> dict[str, Tensor]:
        """The 7x7 input maps by component, before fusion (``img``: the image map, if computed
        already)."""
        maps: dict[str, Tensor] = {}
        side = self.dims.img_size
        if self.opts.use_img:
            maps["img"] = self.img(obs.f_img) if img is None else img
        if self.opts.use_obj:
            maps["obj"] = tile(self.obj(obs.f_obj), side)
        if self.opts.use_gra:
            maps["gra"] = tile(self.gra(f_gra), side)
        if self.opts.use_act:
            maps["act"] = tile(self.act(obs), side)
        return maps

    def _train_maps(self, maps: dict[str, Tensor], rows: int, device: torch.device) -> dict[str, Tensor]:
        """The maps as training feeds them to the fusion (Base: unchanged)."""
        return maps

    def _fuse(self, maps: dict[str, Tensor]) -> Tensor:
        """Dropout on the image map, concatenation, fusion: ``(R, 64 side^2)`` for R rows."""
        parts = [self.img_dropout(maps["img"]) if k == "img" else maps[k] for k in ("img", "obj", "gra", "act") if k in maps]
        return self.fusion(torch.cat(parts, 1))

    def _decide(self, maps: dict[str, Tensor], state: State) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Fusion + LSTM: ``(logits (B, 6), value (B,), h, c)``."""
        return self.core(self._fuse(maps), state["h"], state["c"])

    def step(self, obs: Obs, state: State) -> NavOutput:
        f_gra, hl_state, info = self._high_level(obs, state)
        logits, value, h, c = self._decide(self._train_maps(self._maps(obs, f_gra), obs.batch_size, obs.target.device), state)
        return NavOutput(self._gate(logits, obs), value, {"h": h, "c": c, **hl_state}, info or None)

    def sequence(self, steps: list[Obs], state: State | None) -> tuple[Tensor, Tensor]:
        """The rollout being replayed, batched: the high-level controller's f_gra of every step
        (eq. 4 stays a recurrence over the steps), the maps, the fusion and the heads over all
        T*B rows at once, the LSTM's recurrence replayed (:meth:`LSTMStack.sequence`)."""
        if not is_replaying(self.core.lstm):
            return super().sequence(steps, state)
        obs, keep = self.rollout_rows(steps, skip=("f_img",))
        f_gra = None if self.controller is None else self.controller.sequence(keep)
        img = self.img.sequence([o.f_img for o in steps]) if self.opts.use_img else None
        maps = self._train_maps(self._maps(obs, f_gra, img), obs.batch_size, obs.target.device)
        logits, value = self.core.sequence(self._fuse(maps), keep)
        return self._gate(logits, obs).view(*keep.shape, -1), value.view(keep.shape)

    def _gate(self, logits: Tensor, obs: Obs) -> Tensor:
        return done_gate(logits, obs, hard=self.opts.hard_done_mask) if self.opts.done_gate else logits


@register_navigator
class AKGVPCI(AKGVPBase):
    """AKGVP-CI: AKGVP-Base + L-sTDE's total direct effect (TDE) at test time (paper IV-B: "to
    eliminate the prediction bias brought by the experience, e.g. prior knowledge from the
    knowledge graph").

    As L-sTDE's ``LayoutModel`` / ``NavigationAgent.eval_at_state``: the counterfactual pass
    removes the *observation* and keeps the *experience*. Observation = the f_img map (what the
    agent sees now); experience = f_gra (the knowledge graph, adapted by what was seen), f_obj,
    f_act and the recurrent state ``h, c`` (both passes start from the same state; the factual
    pass's next state is kept). ``logits = (1 + s) fact - s counterfact``,
    ``s = clamp(kappa - tau, -0.001, 0.8)``; kappa is L-sTDE's: the per-room-type Dirichlet
    co-occurrence prior (context ``priors=``, counted on the training scenes) updated from the
    detector's report on a new view with >= 2 goal categories, ``kappa = tanh(|KL(post || prior)|)``,
    ``kappa <- 0.8 kappa`` otherwise (:func:`akgvp.policy.priors.prior_step`). In training the
    f_img map is zeroed with probability ``train_zero_p`` per row and step and kappa is not
    computed (L-sTDE computes the KL only in test mode). ``info["kappa"]`` and
    ``info["tde_scale"]`` report it at evaluation.
    """

    name = "akgvp-ci"
    Options = AKGVPCIOptions

    #: The observation, replaced in the counterfactual (L-sTDE: image and per-view detection maps).
    CF_KEYS = ("img",)

    def __init__(self, dims: InputDims, opts: AKGVPCIOptions, *, graphs=None, controller=None, priors=None,
                 train_world=None, world=None, train_scenes=None, **_context):
        super().__init__(dims, opts, graphs=graphs, controller=controller)
        alpha, self.prior_source = resolve_priors(priors, train_world if train_world is not None else world, train_scenes)
        self.register_buffer("priors", alpha)
        self.zero_obs = RandomKeep(opts.train_zero_p)

    def initial_state(self, obs: Obs) -> State:
        state = super().initial_state(obs)
        state.update(initial_prior_state(self.priors, obs.room_type, self.opts.memory))
        return state

    def _scale(self, kappa: Tensor) -> Tensor:
        if self.opts.fixed_scale is not None:
            return torch.full_like(kappa, float(self.opts.fixed_scale))
        return tde_scale(kappa, self.opts.tau)

    def _train_maps(self, maps: dict[str, Tensor], rows: int, device: torch.device) -> dict[str, Tensor]:
        """In training the observation maps are zeroed with probability ``train_zero_p`` per row."""
        if not self.training:
            return maps
        keep = self.zero_obs(rows, device)
        return {k: (v * keep if k in self.CF_KEYS else v) for k, v in maps.items()}

    def step(self, obs: Obs, state: State) -> NavOutput:
        f_gra, hl_state, info = self._high_level(obs, state)
        maps = self._maps(obs, f_gra)
        prior = {k: state[k] for k in PRIOR_KEYS}
        if self.training:
            logits, value, h, c = self._decide(self._train_maps(maps, obs.batch_size, obs.target.device), state)
            return NavOutput(self._gate(logits, obs), value, {"h": h, "c": c, **hl_state, **prior}, info or None)
        alpha, memory, kappa, _ = prior_step(prior["prior_alpha"], prior["prior_memory"], prior["prior_kappa"],
                                             obs.visible, self.opts.update_scale)
        fact, value, h, c = self._decide(maps, state)
        cf_maps = {k: (counterfactual(v, self.opts.counterfactual) if k in self.CF_KEYS else v) for k, v in maps.items()}
        cf = self._decide(cf_maps, state)[0]  # same h, c: the experience is kept
        s = self._scale(kappa.float())
        new_state = {"h": h, "c": c, **hl_state, "prior_alpha": alpha, "prior_memory": memory, "prior_kappa": kappa}
        info = {**info, "kappa": kappa, "tde_scale": s}
        return NavOutput(self._gate(tde_logits(fact, cf, s), obs), value, new_state, info)
