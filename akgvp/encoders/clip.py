"""``clip-rn50``: open_clip's ResNet-50 CLIP, the paper's aligned encoder (III-A).

f_img is the visual trunk without its attention pool: ``(B, 2048, 7, 7)`` for a 224x224 frame
with CLIP's own preprocessing (OpenAI mean/std; frames of another size are resized bicubically
and centre-cropped like open_clip's eval transform). f_obj is the text tower's embedding of each
goal category, ``(22, 1024)``, L2-normalised as CLIP compares it with images.

Prompt template: ``"a photo of a {}."`` with the CamelCase name split into lower-case words
("CoffeeMachine" -> "a photo of a coffee machine."). It is the single default template of CLIP's
zero-shot evaluation, it keeps one deterministic vector per category (an 80-template ensemble
would blur the held-out categories of the zero-shot split into generic "photo" directions), and
the paper does not name another.

Scales: ``full`` = open_clip ``RN50-quickgelu`` (the OpenAI weights were trained with QuickGELU);
``tiny`` = ``RN50-akgvp-tiny``, a custom open_clip config (``model_configs/``) of the same
classes (ModifiedResNet layers [1, 1, 1, 1], width 16; 2-layer text transformer, width 64) at
64x64 input, with the same 1024-d text embedding: f_img ``(B, 512, 2, 2)``.
"""

from __future__ import annotations

import re
from collections import OrderedDict
from functools import cache
from pathlib import Path

import torch
from torch import Tensor, nn

from ..constants import CATEGORIES
from ..errors import InputError
from .base import (
    Encoder,
    ImageTrunk,
    WeightsSource,
    load_error,
    pretrained_file,
    resolve_weights,
    seeded_init,
)

MODEL_NAMES = {"full": "RN50-quickgelu", "tiny": "RN50-akgvp-tiny"}
PROMPT = "a photo of a {}."
HOW_TO = (
    "open_clip downloads 'openai' from the Hugging Face hub (timm/resnet50_clip.openai), which "
    "fails offline; fetch open_clip_pytorch_model.bin there on a machine with internet and pass "
    "its path, --weights /path/to/open_clip_pytorch_model.bin"
)
_STEM = ("conv1", "bn1", "act1", "conv2", "bn2", "act2", "conv3", "bn3", "act3", "avgpool")


def category_phrase(name: str) -> str:
    """``"CoffeeMachine" -> "coffee machine"``."""
    return " ".join(w.lower() for w in re.findall(r"[A-Z][a-z]*|[a-z]+|\d+", name))


@cache
def _register_tiny_config() -> None:
    import open_clip

    open_clip.add_model_config(Path(__file__).parent / "model_configs" / "RN50-akgvp-tiny.json")


def _create_model(scale: str, source: WeightsSource) -> nn.Module:
    """open_clip model for ``source`` (random-init seeded, a tag, or a local checkpoint)."""
    import open_clip

    _register_tiny_config()
    name = MODEL_NAMES[scale]
    if source.kind == "random-init":
        with seeded_init():
            return open_clip.create_model(name, pretrained=None)
    try:
        return open_clip.create_model(name, pretrained=source.location)
    except Exception as e:  # any failure to fetch or read weights is a user-facing input problem
        where = None if source.kind == "tag" else source.location
        raise InputError(where, "weights", f"loadable {name} weights '{source.location}' ({HOW_TO})", load_error(e)) from None


class ClipRN50Encoder(Encoder):
    """open_clip RN50: trunk = stem + layer1..4 (attnpool removed); f_obj = CLIP text embeddings."""

    name = "clip-rn50"
    tags = ("openai",)

    def __init__(self, weights: str, scale: str = "full", pretrained_dir: Path | None = None):
        inworld = None if pretrained_dir is None else pretrained_file(pretrained_dir, self.name, scale)
        source = resolve_weights(weights, self.tags if scale == "full" else (), HOW_TO, inworld)
        import open_clip

        model = _create_model(scale, source).eval()
        v = model.visual
        body = nn.Sequential(OrderedDict([(n, getattr(v, n)) for n in (*_STEM, "layer1", "layer2", "layer3", "layer4")]))
        trunk = ImageTrunk(body, v.image_size[0], open_clip.OPENAI_DATASET_MEAN, open_clip.OPENAI_DATASET_STD)
        super().__init__(trunk, scale, source, object_dim=model.text_projection.shape[1])
        model.visual = nn.Identity()  # the text tower is all that is left to use
        self.text_model = model.requires_grad_(False)

    @torch.inference_mode()
    def encode_categories(self, names: list[str] | tuple[str, ...] = CATEGORIES) -> Tensor:
        """``(n, 1024)`` float32 unit-norm text embeddings of ``PROMPT`` filled with each name."""
        import open_clip

        tokens = open_clip.tokenize([PROMPT.format(category_phrase(n)) for n in names])
        return self.text_model.encode_text(tokens, normalize=True).float()

    def description(self) -> dict:
        return {**super().description(), "open_clip_model": MODEL_NAMES[self.scale], "prompt": PROMPT}
