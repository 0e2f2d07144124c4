"""``imagenet-rn50``: torchvision ResNet-50 with one-hot objects (paper Table III, "ImageNet").

f_img is the network without avgpool and fc: ``(B, 2048, 7, 7)`` for a 224x224 frame normalised
with the ImageNet mean/std (frames of another size are resized bicubically to 224 and centre
cropped; torchvision's own eval transform resizes to 232 first, which would crop the border of
an already-224 navigation frame). f_obj is the 22-d one-hot vector of the category: the
traditional navigator the paper reverts to when the language encoder is removed.

Scales: ``full`` = ``torchvision.models.resnet50``; ``tiny`` = the same ``ResNet`` and
``Bottleneck`` classes with one block per stage and a quarter of the bottleneck width, at 64x64:
f_img ``(B, 2048, 2, 2)``.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import torch
from torch import Tensor, nn

from ..constants import CATEGORIES, CATEGORY_INDEX
from ..errors import InputError
from .base import (
    INPUT_SIZE,
    Encoder,
    ImageTrunk,
    WeightsSource,
    load_error,
    pretrained_file,
    resolve_weights,
    seeded_init,
)

MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)
HOW_TO = (
    "torchvision downloads IMAGENET1K_V2 from download.pytorch.org, which fails offline; put "
    "resnet50-11ad3fa6.pth in $TORCH_HOME/hub/checkpoints/ or pass a state-dict file, "
    "--weights /path/to/resnet50.pth"
)


def _architecture(scale: str) -> nn.Module:
    from torchvision.models import resnet50
    from torchvision.models.resnet import Bottleneck, ResNet

    return resnet50(weights=None) if scale == "full" else ResNet(Bottleneck, [1, 1, 1, 1], width_per_group=16)


def _load(scale: str, source: WeightsSource) -> nn.Module:
    """The ResNet with ``source``'s weights loaded (random-init is seeded)."""
    with seeded_init():
        model = _architecture(scale)
    if source.kind == "random-init":
        return model
    weights = source.location
    try:
        if source.kind == "tag":
            from torchvision.models import ResNet50_Weights

            state = ResNet50_Weights[weights].get_state_dict(progress=False)
        else:
            state = torch.load(Path(weights), map_location="cpu", weights_only=True)
            state = state.get("state_dict", state) if isinstance(state, dict) else state
        model.load_state_dict(state)
    except Exception as e:  # any failure to fetch or read weights is a user-facing input problem
        where = None if source.kind == "tag" else weights
        raise InputError(where, "weights", f"loadable ResNet-50 weights '{weights}' ({HOW_TO})", load_error(e)) from None
    return model


class ImageNetRN50Encoder(Encoder):
    """torchvision ResNet-50 trunk (conv1 .. layer4); f_obj = one-hot category vectors."""

    name = "imagenet-rn50"
    tags = ("IMAGENET1K_V1", "IMAGENET1K_V2")

    def __init__(self, weights: str, scale: str = "full", pretrained_dir: Path | None = None):
        inworld = None if pretrained_dir is None else pretrained_file(pretrained_dir, self.name, scale)
        source = resolve_weights(weights, self.tags if scale == "full" else (), HOW_TO, inworld)
        model = _load(scale, source).eval()
        names = ("conv1", "bn1", "relu", "maxpool", "layer1", "layer2", "layer3", "layer4")
        body = nn.Sequential(OrderedDict([(n, getattr(model, n)) for n in names]))
        super().__init__(ImageTrunk(body, INPUT_SIZE[scale], MEAN, STD), scale, source, object_dim=len(CATEGORIES))

    def encode_categories(self, names: list[str] | tuple[str, ...] = CATEGORIES) -> Tensor:
        """``(n, 22)`` float32 one-hot rows in :data:`~akgvp.constants.CATEGORIES` order."""
        unknown = [n for n in names if n not in CATEGORY_INDEX]
        if unknown:
            raise InputError(None, "categories", "names among the 22 goal categories", unknown)
        return torch.eye(len(CATEGORIES))[[CATEGORY_INDEX[n] for n in names]]
