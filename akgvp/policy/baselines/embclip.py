"""``embclip``: EmbCLIP (Khandelwal et al. 2022, "Simple but Effective: CLIP Embeddings for
Embodied AI", CVPR), the zero-shot comparison of Table II."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from ...fields import Int
from ..base import InputDims, Navigator, NavigatorOptions, NavOutput, Obs, State, register_navigator
from ..common import RELEASED_REWARD


class EmbCLIPOptions(NavigatorOptions):
    """AllenAct ``ResnetTensorGoalEncoder`` / ``ResnetTensorNavActorCritic`` sizes."""

    compressor: tuple[Int, Int] = Field((128, 32), description="Channels of the two 1x1 convs compressing the image map (AllenAct resnet_compressor_hidden_out_dims).")
    goal_dims: Int = Field(32, ge=1, description="Width of the learned goal embedding (AllenAct class_dims).")
    combiner: tuple[Int, Int] = Field((128, 32), description="Channels of the two 1x1 convs of the target-observation combiner (AllenAct combiner_hidden_out_dims).")
    hidden: Int = Field(512, ge=1, description="GRU hidden size (AllenAct hidden_size).")


@register_navigator
class EmbCLIPNavigator(Navigator):
    """EmbCLIP's ObjectNav agent as in AllenAct
    (``allenact_plugins/navigation_plugin/objectnav/models.py``: ``ResnetTensorGoalEncoder``,
    ``ResnetTensorNavActorCritic``; ``projects/objectnav_baselines`` CLIP RN50 configs).

    The frozen CLIP RN50 map f_img ``(B, 2048, 7, 7)`` is compressed by 1x1 convs 2048->128->32
    (ReLU after each); the goal is a learned ``nn.Embedding(22, 32)`` of the target index tiled
    over 7x7; the combiner (1x1 convs 64->128, ReLU, 128->32) gives ``(B, 32, 7, 7)``, flattened
    to ``(B, 1568)``; a one-layer GRU(512); linear actor ``(B, 6)`` and critic ``(B,)``
    (orthogonal init, gains 0.01 and 1, as AllenAct's heads). It uses the CLIP *image* encoder but
    not the text encoder: an unseen goal's embedding row is never trained (Table II).

    What differs: trained by this project's A3C (AllenAct uses DD-PPO) on the 6 discrete
    actions with the same rewards as every other row; the image map comes from the shared feature
    store (any encoder, e.g. random-init CLIP offline). No previous-action input (AllenAct's
    default ``add_prev_actions=False``). State: ``h (B, 1, hidden)``.

    Shapes are for the 7x7 RN50 map; an ``s x s`` map (``InputDims.img_size``) gives a
    ``32 s^2`` GRU input.
    """

    name = "embclip"
    released_reward = RELEASED_REWARD  # trained beside the family with its reward (AllenAct's differs, docs/navigators.md)
    Options = EmbCLIPOptions

    def __init__(self, dims: InputDims, opts: EmbCLIPOptions, **_context):
        super().__init__()
        self.opts = opts
        c1, c2 = opts.compressor
        self.compressor = nn.Sequential(nn.Conv2d(dims.img_channels, c1, 1), nn.ReLU(), nn.Conv2d(c1, c2, 1), nn.ReLU())
        self.goal = nn.Embedding(dims.n_categories, opts.goal_dims)
        k1, k2 = opts.combiner
        self.combiner = nn.Sequential(nn.Conv2d(c2 + opts.goal_dims, k1, 1), nn.ReLU(), nn.Conv2d(k1, k2, 1))
        self.gru = nn.GRU(k2 * dims.img_size**2, opts.hidden, 1)
        self.actor = nn.Linear(opts.hidden, dims.n_actions)
        self.critic = nn.Linear(opts.hidden, 1)
        self._init_like_allenact()

    def _init_like_allenact(self) -> None:
        for name, p in self.gru.named_parameters():
            if "weight" in name:
                nn.init.orthogonal_(p)
            else:
                nn.init.zeros_(p)
        for head, gain in ((self.actor, 0.01), (self.critic, 1.0)):
            nn.init.orthogonal_(head.weight, gain=gain)
            nn.init.zeros_(head.bias)

    def initial_state(self, obs: Obs) -> State:
        return {"h": torch.zeros(obs.batch_size, 1, self.opts.hidden, device=obs.target.device)}

    def encode(self, obs: Obs) -> Tensor:
        """``(B, C, 7, 7)`` image map + goal index -> ``(B, 1568)`` (AllenAct ``adapt_output``)."""
        img = self.compressor(obs.f_img)
        goal = self.goal(obs.target)[:, :, None, None].expand(-1, -1, *img.shape[-2:])
        return self.combiner(torch.cat([img, goal], 1)).flatten(1)

    def step(self, obs: Obs, state: State) -> NavOutput:
        x = self.encode(obs)
        out, h = self.gru(x.unsqueeze(0), state["h"].transpose(0, 1).contiguous())
        y = out[0]
        return NavOutput(self.actor(y), self.critic(y).squeeze(1), {"h": h.transpose(0, 1)})

    def sequence(self, steps: list[Obs], state: State | None) -> tuple[Tensor, Tensor]:
        """A rollout at once: the encoder, the GRU's input projections and the heads over all T*B
        rows, only ``h @ W_hh`` step by step (``nn.GRU``'s equations, gates r, z, n; rows whose
        episode starts get the zero state, as :meth:`initial_state`). ``nn.GRU`` over the sequence
        cannot reset rows in its middle."""
        obs, keep = self.rollout_rows(steps)
        gru = self.gru
        gi = F.linear(self.encode(obs), gru.weight_ih_l0, gru.bias_ih_l0).view(*keep.shape, -1)
        h = gi.new_zeros(keep.shape[1], self.opts.hidden) if state is None else state["h"][:, 0]
        ys = []
        for t in range(keep.shape[0]):
            h = h * keep[t, :, None]
            i_r, i_z, i_n = gi[t].chunk(3, 1)
            h_r, h_z, h_n = F.linear(h, gru.weight_hh_l0, gru.bias_hh_l0).chunk(3, 1)
            r, z = torch.sigmoid(i_r + h_r), torch.sigmoid(i_z + h_z)
            h = (1 - z) * torch.tanh(i_n + r * h_n) + z * h
            ys.append(h)
        y = torch.cat(ys)
        return self.actor(y).view(*keep.shape, -1), self.critic(y).view(keep.shape)

