"""Pieces shared by the detector-based baselines (Zhu-style Baseline, HOZ, L-sTDE and the
released AKGVP code), all of which read a per-category detection table.

In the public HOZ / L-sTDE / AKGVP code each of the 22 goal categories has a row
``[appear (512), info (5: bbox + confidence), indicator (1: is the target)]`` from a DETR
detector. This world has no detector and no region features: a category's row is its
ground-truth visibility in the current view (``Obs.visible``, the contract's 1.5 m visibility)
and the target indicator. The released-code variant puts CLIP text there instead of the bare
indicator (``indicator * clip_object``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ...replay import ReplayLinear
from ..base import Obs
from ..common import GRID, weights_init


def indicator(obs: Obs, n_categories: int) -> Tensor:
    """``(B, 22)`` float one-hot of the target category."""
    return F.one_hot(obs.target, n_categories).float()


def detection_rows(obs: Obs, n_categories: int, text: bool = False) -> Tensor:
    """Per-category rows ``(B, 22, 2)`` = ``[visible_i, indicator_i]``; with ``text=True``
    ``(B, 22, 1 + D)`` = ``[visible_i, indicator_i * f_obj]`` (released AKGVP's
    ``target_clip_feat = indicator * clip_object``: only the target's row holds its text embedding)."""
    vis = obs.visible.float().unsqueeze(-1)
    ind = indicator(obs, n_categories).unsqueeze(-1)
    if text:
        return torch.cat([vis, ind * obs.f_obj.unsqueeze(1)], -1)
    return torch.cat([vis, ind], -1)


class RowMaps(nn.Module):
    """Per-category rows ``(B, 22, F)`` -> ``(B, 22, 7, 7)`` maps: ``Linear(F, 49)`` (Baseline's
    ``detection_feature``) or ``Linear(F, 128) + ReLU + Linear(128, 49)`` (L-sTDE's
    ``graph_detection_feature`` / ``graph_detection_indicator``), optional final ReLU.
    ``side`` x ``side`` maps in general (49 = 7 x 7 for RN50; smaller for the tiny encoders)."""

    def __init__(self, in_dim: int, mlp: bool, relu: bool = True, side: int = GRID):
        super().__init__()
        cells = side * side
        first = ReplayLinear(in_dim, 128 if mlp else cells)  # replayed in the learner's recompute (wide rows: akgvp-released)
        layers = [first, nn.ReLU(), nn.Linear(128, cells)] if mlp else [first]
        self.net = nn.Sequential(*layers)
        self.net.apply(weights_init)
        self.relu, self.side = relu, side

    def forward(self, rows: Tensor) -> Tensor:
        y = self.net(rows)
        y = F.relu(y) if self.relu else y
        return y.view(rows.shape[0], rows.shape[1], self.side, self.side)
