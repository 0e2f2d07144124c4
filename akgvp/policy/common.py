"""Shared building blocks of the LSTM navigators (AKGVP, the released variant, the baselines).

Sources (``nuoxu/AKGVP`` ``models/AKGVP.py``, which is L-sTDE's model; ``utils/model_util.py``
from ikostrikov's pytorch-a3c):

- image reducer: ``conv1 = Conv2d(2048, 64, 1)`` + ReLU on the 7x7 CLIP map, weights scaled by
  the ReLU gain, followed by dropout;
- previous action: the released code embeds a 6-d action vector by ``Linear(6, 10)`` + ReLU
  and tiles it over the 7x7 grid; the paper (III-C) says f_act is the one-hot previous action;
- fusion: all inputs as 7x7 maps, concatenated on channels, ``pointwise = Conv2d(., 64, 1)``
  + ReLU + dropout, flattened to 3136 and fed to ``nn.LSTM(3136, 512, 2)``;
- heads: ``actor_linear = Linear(512, 6)`` (norm-column init 0.01), critic
  ``Linear(512, 64) -> Linear(64, 1)`` (norm-column init 1.0), dropout ``0.25``
  (``--dropout-rate`` default of the released parser);
- total direct effect (L-sTDE): ``logits = (1 + s) fact - s counterfact``,
  ``s = clamp(kappa - tau, -0.001, 0.8)``; counterfactual inputs are zeros / ones / uniform
  random; in training they are zeroed with probability 0.5.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .. import kernels
from ..constants import DONE
from ..replay import Dropout, RandomKeep, Recorded  # noqa: F401  (Dropout, RandomKeep: the navigators' building blocks)
from .lstm import LSTMStack  # noqa: F401  (re-exported: the navigators' core)

#: Hidden size of the LSTM (released code ``--hidden-state-sz 512``).
HIDDEN: int = 512
#: Dropout of the released code (``--dropout-rate 0.25``).
DROPOUT: float = 0.25
#: Channels of the reduced image map (released ``conv1`` 2048 -> 64) and of the fused map.
IMG_REDUCED: int = 64
#: Width of the previous-action embedding (released ``embed_action = Linear(6, 10)``).
ACT_EMBED: int = 10
#: Side of the spatial feature maps.
GRID: int = 7

CounterfactualMode = Literal["zeros", "ones", "random"]

#: The released ``judge()`` of nuoxu/AKGVP and sx-zhang/Layout-based-sTDE
#: (``episodes/basic_episode.py``): +0.01 for a MoveAhead and 0.1 x the decrease of the distance to
#: the nearest target instance (:class:`akgvp.envs.config.RewardConfig`).
RELEASED_REWARD: dict[str, float] = {"move_bonus": 0.01, "progress": 0.1}
#: sx-zhang/HOZ's ``judge()`` (``episodes/basic_episode.py``): the MoveAhead bonus, no distance term.
HOZ_REWARD: dict[str, float] = {"move_bonus": 0.01}


def norm_col_init(weight: Tensor, std: float = 1.0) -> Tensor:
    """Columns of unit norm scaled by ``std`` (pytorch-a3c ``norm_col_init``), shape as ``weight``."""
    x = torch.randn_like(weight)
    return x * (std / torch.sqrt(x.pow(2).sum(1, keepdim=True)))


def weights_init(m: nn.Module) -> None:
    """Uniform Glorot-style init of Conv/Linear weights, zero biases (pytorch-a3c ``weights_init``)."""
    if isinstance(m, nn.Conv2d | nn.Linear):
        w = m.weight.data
        fan_in = w[0].numel()
        fan_out = w.shape[0] * (w[0, 0].numel() if w.dim() > 2 else 1)
        bound = math.sqrt(6.0 / (fan_in + fan_out))
        w.uniform_(-bound, bound)
        if m.bias is not None:
            m.bias.data.fill_(0)


#: A 1x1 conv over a map of at most this many positions runs as one matmul over the B*H*W rows:
#: there mkldnn's fixed cost per call, forward and backward, is most of its time (the demo's 2x2
#: maps); on 7x7 maps its blocking wins (docs/training.md, third profile).
MATMUL_MAX_POSITIONS: int = 4


def conv1x1(conv: nn.Conv2d, x: Tensor) -> Tensor:
    """``conv(x)`` for a 1x1 ``conv``: ``x (B, C, H, W) -> (B, O, H, W)``, as a matmul on small
    maps (the same function, sums in another order; a channels-last view of the result)."""
    b, c, h, w = x.shape
    if h * w > MATMUL_MAX_POSITIONS:
        return F.conv2d(x, conv.weight, conv.bias)
    y = kernels.linear(x.permute(0, 2, 3, 1).reshape(-1, c), conv.weight.view(conv.out_channels, c), conv.bias)
    return y.view(b, h, w, -1).permute(0, 3, 1, 2)


class Conv1x1(Recorded, nn.Conv2d):
    """A 1x1 ``nn.Conv2d`` (same parameters and state-dict keys) computed by :func:`conv1x1`; it
    records its output while acting and replays it in the learner's recompute
    (:mod:`akgvp.replay`), so its product is computed once per rollout step, not twice."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__(in_channels, out_channels, 1)

    def forward(self, x: Tensor) -> Tensor:
        if self.replaying:
            return self.replay([x])
        y = conv1x1(self, x)
        if self.acting:
            self.record(y)
        return y

    def replay(self, xs: list[Tensor]) -> Tensor:
        """The recorded outputs for the inputs ``xs`` (blocks of rows, e.g. one per rollout step,
        so that a rollout's inputs need not be concatenated), with the conv's gradients."""
        ys = [it[0] for it in self.take(sum(x.shape[0] for x in xs))]
        return _ReplayedConv1x1.apply(self.weight, self.bias, len(xs), *xs, *ys)


class _ReplayedConv1x1(torch.autograd.Function):
    """:class:`Conv1x1`'s recorded outputs ``ys`` (concatenated) with the conv's gradients for the
    input blocks ``xs``: on small maps as matmuls over all rows at once (what :func:`conv1x1`
    computes there), else by ``aten.convolution_backward`` per block (a big block of 7x7 maps
    is slower in one call than in blocks of one rollout step)."""

    @staticmethod
    def forward(ctx, weight: Tensor, bias: Tensor | None, n_x: int, *xs_ys: Tensor) -> Tensor:
        ctx.save_for_backward(weight, *xs_ys[:n_x])
        ctx.has_bias, ctx.n_x, ctx.n_ys = bias is not None, n_x, len(xs_ys) - n_x
        return torch.cat(xs_ys[n_x:])

    @staticmethod
    def backward(ctx, grad: Tensor):
        w, *xs = ctx.saved_tensors
        need_w, need_b = ctx.needs_input_grad[0], ctx.needs_input_grad[1] and ctx.has_bias
        need_x = ctx.needs_input_grad[3:3 + ctx.n_x]
        g = grad.to(w.dtype)
        o, c = w.shape[:2]
        if xs[0].shape[2] * xs[0].shape[3] <= MATMUL_MAX_POSITIONS:
            g2 = g.permute(0, 2, 3, 1).reshape(-1, o)
            x2 = torch.cat([x.permute(0, 2, 3, 1).reshape(-1, c) for x in xs]).to(w.dtype)
            gw = kernels.mm(g2.t(), x2).view_as(w) if need_w else None
            gx = kernels.mm(g2, w.view(o, c)) if any(need_x) else None
            gxs = [None] * len(xs) if gx is None else [
                p.view(x.shape[0], x.shape[2], x.shape[3], c).permute(0, 3, 1, 2).to(x.dtype)
                for p, x in zip(gx.split([x[:, 0].numel() for x in xs]), xs, strict=True)]
        else:
            gw, gxs = None, []
            for gi, x, nx in zip(g.split([x.shape[0] for x in xs]), xs, need_x, strict=True):
                dx, dw, _ = torch.ops.aten.convolution_backward(gi, x.to(w.dtype), w, None, [1, 1], [0, 0], [1, 1], False, [0, 0], 1,
                                                                [nx, need_w, False])
                gxs.append(dx.to(x.dtype) if nx else None)
                if need_w:
                    gw = dw if gw is None else gw.add_(dw)
        gb = g.sum((0, 2, 3)) if need_b else None
        return (gw, gb, None, *[gx if nx else None for gx, nx in zip(gxs, need_x, strict=True)], *([None] * ctx.n_ys))


class ImageReducer(nn.Module):
    """f_img ``(B, C, 7, 7)`` -> ``(B, 64, 7, 7)`` by a trainable 1x1 conv + ReLU (released ``conv1``)."""

    def __init__(self, in_channels: int = 2048, out_channels: int = IMG_REDUCED):
        super().__init__()
        self.conv = Conv1x1(in_channels, out_channels)
        weights_init(self.conv)
        self.conv.weight.data.mul_(nn.init.calculate_gain("relu"))

    def forward(self, f_img: Tensor) -> Tensor:
        return F.relu(self.conv(f_img))

    def sequence(self, f_imgs: list[Tensor]) -> Tensor:
        """The image maps ``(T*B, 64, 7, 7)`` of a rollout being replayed, from each step's f_img
        (not concatenated: at the paper's shapes a rollout's f_img is ~200 MB)."""
        return F.relu(self.conv.replay(f_imgs))


def one_hot_action(prev_action: Tensor, n_actions: int = 6) -> Tensor:
    """``(B,)`` int64 previous action (-1 = none yet) -> ``(B, n_actions)`` float one-hot (zeros for -1)."""
    valid = prev_action >= 0
    oh = F.one_hot(prev_action.clamp(min=0), n_actions).float()
    return oh * valid.unsqueeze(1).float()


#: What f_act reads: the one-hot previous action (paper III-C) or the previous step's action
#: probabilities (the released agents feed ``last_action_probs`` to ``embed_action``).
ActionInput = Literal["one-hot", "probs"]


class ActionEmbedding(nn.Module):
    """f_act: the previous action as a 6-vector ``(B, 6)`` -> Linear(6, 10) + ReLU ``(B, 10)``.

    ``source="one-hot"``: the one-hot of ``Obs.prev_action`` (zeros before the first action);
    ``"probs"``: ``Obs.prev_probs``, the previous step's action probabilities (zeros at an
    episode's first step, and where the loop feeds none back)."""

    def __init__(self, n_actions: int = 6, dim: int = ACT_EMBED, source: ActionInput = "one-hot"):
        super().__init__()
        self.n_actions, self.source = n_actions, source
        self.linear = nn.Linear(n_actions, dim)
        weights_init(self.linear)

    def forward(self, obs) -> Tensor:
        """``obs``: an :class:`akgvp.policy.base.Obs` (reads ``prev_action`` or ``prev_probs``)."""
        if self.source == "one-hot":
            x = one_hot_action(obs.prev_action, self.n_actions)
        elif obs.prev_probs is None:
            x = torch.zeros(obs.prev_action.shape[0], self.n_actions, device=obs.prev_action.device)
        else:
            x = obs.prev_probs.float()
        return F.relu(self.linear(x))


class VectorEmbedding(nn.Module):
    """A ``(B, D)`` vector -> Linear(D, E) + ReLU ``(B, E)``, the way the released code embeds
    its non-image inputs before tiling them over the 7x7 grid."""

    def __init__(self, in_dim: int, dim: int):
        super().__init__()
        self.linear = nn.Linear(in_dim, dim)
        weights_init(self.linear)

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(self.linear(x))


def tile(x: Tensor, side: int = GRID) -> Tensor:
    """``(B, E)`` -> ``(B, E, side, side)`` by repetition (released ``view(1, 10, 1, 1).repeat``)."""
    return x[:, :, None, None].expand(-1, -1, side, side)


class PointwiseFusion(nn.Module):
    """Concatenated maps ``(B, K, 7, 7)`` -> 1x1 conv to 64 + ReLU + dropout -> ``(B, 3136)``
    (released ``pointwise``; its input dropout on the image map is applied by the caller).
    ``side`` x ``side`` maps in general, e.g. 2x2 for the tiny test encoders."""

    def __init__(self, in_channels: int, out_channels: int = IMG_REDUCED, dropout: float = DROPOUT, side: int = GRID):
        super().__init__()
        self.conv = Conv1x1(in_channels, out_channels)
        weights_init(self.conv)
        self.dropout = Dropout(dropout)
        self.out_dim = out_channels * side * side

    def forward(self, maps: Tensor) -> Tensor:
        return self.dropout(F.relu(self.conv(maps))).flatten(1)


class LSTMActorCritic(nn.Module):
    """The low-level controller: ``x (B, I)`` + state ``h, c (B, L, 512)`` -> logits ``(B, 6)``,
    value ``(B,)``, next state (released ``a3clstm``: ``nn.LSTM(I, 512, 2)``, linear actor,
    two-layer critic)."""

    def __init__(self, in_dim: int, hidden: int = HIDDEN, layers: int = 2, n_actions: int = 6):
        super().__init__()
        self.hidden, self.layers = hidden, layers
        self.lstm = LSTMStack(in_dim, hidden, layers)
        self.actor = nn.Linear(hidden, n_actions)
        self.critic1 = nn.Linear(hidden, 64)
        self.critic2 = nn.Linear(64, 1)
        for lin, std in ((self.actor, 0.01), (self.critic1, 1.0), (self.critic2, 1.0)):
            lin.weight.data = norm_col_init(lin.weight.data, std)
            lin.bias.data.fill_(0)

    def initial_state(self, batch: int, device: torch.device | None = None) -> dict[str, Tensor]:
        """Zero ``h`` and ``c``, each ``(B, L, hidden)``."""
        z = torch.zeros(batch, self.layers, self.hidden, device=device)
        return {"h": z, "c": z.clone()}

    def forward(self, x: Tensor, h: Tensor, c: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Returns ``(logits (B, 6), value (B,), h', c')``."""
        y, h2, c2 = self.lstm(x, h, c)
        return self.actor(y), self.critic2(self.critic1(y)).squeeze(1), h2, c2

    def sequence(self, x: Tensor, keep: Tensor) -> tuple[Tensor, Tensor]:
        """The rollout being replayed (:meth:`LSTMStack.sequence`): ``x (T*B, I)``, ``keep (T, B)``
        -> ``logits (T*B, 6)``, ``value (T*B,)``."""
        y = self.lstm.sequence(x, keep)
        return self.actor(y), self.critic2(self.critic1(y)).squeeze(1)


def tde_scale(kappa: Tensor, tau: float) -> Tensor:
    """L-sTDE's scale ``s = clamp(kappa - tau, -0.001, 0.8)``, shape as ``kappa`` (B,)."""
    return (kappa - tau).clamp(-0.001, 0.8)


def tde_logits(fact: Tensor, counterfact: Tensor, s: Tensor | float) -> Tensor:
    """Total direct effect ``(1 + s) fact - s counterfact`` for logits ``(B, A)``, ``s`` (B,) or scalar."""
    if isinstance(s, Tensor) and s.dim() == 1:
        s = s.unsqueeze(1)
    return (1 + s) * fact - s * counterfact


def counterfactual(x: Tensor, mode: CounterfactualMode, generator: torch.Generator | None = None) -> Tensor:
    """The counterfactual replacement of an input: zeros, ones or uniform [0, 1) noise, shape as ``x``."""
    if mode == "zeros":
        return torch.zeros_like(x)
    if mode == "ones":
        return torch.ones_like(x)
    if mode == "random":
        return torch.rand(x.shape, generator=generator, dtype=x.dtype, device=x.device)
    raise ValueError(f"counterfactual mode must be zeros|ones|random, got {mode!r}")


#: Released ``action_at_scale``: Done's logit is multiplied by 0.58 x the target's detection
#: confidence (here 1 if the detector reports the target in view, else 0), the other logits by 1.
DONE_GATE_SCALE: float = 0.58


#: Done's logit where the hard mask closes it (``done_gate(hard=True)``): probability ~0.
MASKED_LOGIT: float = -30.0


def done_gate(logits: Tensor, obs, scale: float = DONE_GATE_SCALE, hard: bool = False) -> Tensor:
    """Released ``actor_out * action_at``: ``logits (B, 6)`` with Done's logit times
    ``scale * visible[target]`` (so 0 while the detector does not report the target), others
    unchanged. ``hard`` (a departure from the released code, ``hard_done_mask``): Done's logit is
    ``MASKED_LOGIT`` while the detector does not report the target, instead of 0, so a policy that
    has not yet learnt to keep Done's probability low cannot stop blind. ``obs``: an
    :class:`akgvp.policy.base.Obs` (reads ``visible`` and ``target``)."""
    seen = obs.visible.gather(1, obs.target.view(-1, 1)).float()
    gate = torch.ones_like(logits)
    gate[:, DONE] = scale * seen[:, 0]
    gated = logits * gate
    if not hard:
        return gated
    closed = torch.zeros_like(logits)
    closed[:, DONE] = MASKED_LOGIT * (1.0 - seen[:, 0])
    return gated + closed
