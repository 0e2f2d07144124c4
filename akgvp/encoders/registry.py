"""The encoder registry: one factory, encoders named by string in specs."""

from __future__ import annotations

from ..errors import InputError
from .base import SCALES, Encoder, format_tag, resolve_weights
from .clip import ClipRN50Encoder
from .imagenet import ImageNetRN50Encoder

ENCODERS: dict[str, type[Encoder]] = {c.name: c for c in (ClipRN50Encoder, ImageNetRN50Encoder)}



def encoder_names() -> list[str]:
    return sorted(ENCODERS)


def create_encoder(name: str, weights: str, scale: str = "full") -> Encoder:
    """The encoder ``name`` with ``weights`` (a tag, a local file, or ``"random-init"``).

    ``scale`` is "full" (RN50, the paper) or "tiny" (a narrow net of the same classes, tests).
    """
    if name not in ENCODERS:
        raise InputError(None, "encoder", f"one of {encoder_names()}", name)
    if scale not in SCALES:
        raise InputError(None, "encoder scale", f"one of {list(SCALES)}", scale)
    return ENCODERS[name](weights, scale)


def encoder_tag(name: str, weights: str, scale: str) -> str:
    """The folder tag that ``create_encoder(name, weights, scale).tag`` would have, without
    building the model (weights are resolved: a file becomes ``file-<sha12>``)."""
    if name not in ENCODERS:
        raise InputError(None, "encoder", f"one of {encoder_names()}", name)
    stamp = resolve_weights(weights, ENCODERS[name].tags, "see `akgvp features build --help`")[1]
    return format_tag(name, scale, stamp)
